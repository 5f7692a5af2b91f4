//! The recorder's MCAP recording (`recorder::recording`): every sample of
//! every service as it was published, the run's context as metadata, and
//! its events on `/log`: the processes' log lines (the supervisor's too:
//! faults injected, hangs, restarts), and what the recorder sees in the
//! samples themselves (the drives braked and released, a publisher that
//! restarted, a sensor left out and back).
//!
//! Samples are collected as they are drained, every poll, and written in
//! the order of their publish stamps; each is logged at its publish
//! instant (see `docs/recording.md`). A write error (a full disk) ends the
//! recording with one error line; the trace goes on.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use recorder::recording::log::parse_line;
use recorder::recording::{Clock, LogLevel, RecordConfig, Recorded, RunWriter};
use runtime::clock::monotonic_ns;
use runtime::ipc::{Input, IpcNode};
use shared_types::services::{
    DIAG_STATS, HW_HEADING, HW_RAW, HW_STATE, OP_COMMAND, RECORDER_SUBSCRIBER_BUFFER, SENSE_SAMPLE,
};
use shared_types::{
    EstState, HasHeader, HeadingSample, OpCommand, OpStatus, PlantSnapshot, RawHw, SenseSample,
    Stats, TorqueCmd, Truth, WinchCmd, FLAG_BRAKED, SENSOR_FAULT_NAMES,
};

/// One received sample of any service.
#[derive(Clone, Copy)]
pub enum Any {
    Raw(RawHw),
    Heading(HeadingSample),
    Truth(Truth),
    Sense(SenseSample),
    Est(EstState),
    Torque(TorqueCmd),
    Cmd(WinchCmd),
    State(PlantSnapshot),
    OpCommand(OpCommand),
    OpStatus(OpStatus),
    Stats(Stats),
    /// The standby chain's samples (`b/...`).
    EstB(EstState),
    TorqueB(TorqueCmd),
    CmdB(WinchCmd),
}

macro_rules! any_from {
    ($($t:ty => $v:ident),*) => {$(
        impl From<$t> for Any {
            fn from(s: $t) -> Any { Any::$v(s) }
        }
    )*};
}
any_from!(RawHw => Raw, HeadingSample => Heading, Truth => Truth, SenseSample => Sense,
    EstState => Est, TorqueCmd => Torque, WinchCmd => Cmd, PlantSnapshot => State,
    OpCommand => OpCommand, OpStatus => OpStatus, Stats => Stats);

impl Any {
    fn stamp_ns(&self) -> u64 {
        self.header().stamp_ns
    }

    fn header(&self) -> &shared_types::Header {
        match self {
            Any::Raw(s) => s.header(),
            Any::Heading(s) => s.header(),
            Any::Truth(s) => s.header(),
            Any::Sense(s) => s.header(),
            Any::Est(s) | Any::EstB(s) => s.header(),
            Any::Torque(s) | Any::TorqueB(s) => s.header(),
            Any::Cmd(s) | Any::CmdB(s) => s.header(),
            Any::State(s) => s.header(),
            Any::OpCommand(s) => &s.header,
            Any::OpStatus(s) => &s.header,
            Any::Stats(s) => s.header(),
        }
    }

    /// The process that publishes it, for the restart events (the stats
    /// and the operator's commands have many publishers: none).
    fn publisher(&self) -> Option<(usize, &'static str)> {
        Some(match self {
            Any::Raw(_) => (0, "sim-hardware"),
            Any::Sense(_) => (1, "sensor"),
            Any::Est(_) => (2, "estimator"),
            Any::Torque(_) => (3, "controller"),
            Any::Cmd(_) => (4, "allocator"),
            _ => return None,
        })
    }
}

/// The services only the recording needs (the join's four and `op/status`
/// are the recorder's own inputs).
struct Extra {
    raw: Input<RawHw>,
    heading: Input<HeadingSample>,
    sense: Input<SenseSample>,
    state: Input<PlantSnapshot>,
    op_command: Input<OpCommand>,
    stats: Input<Stats>,
}

/// What the recorder learns from the samples, for `/log`.
#[derive(Default)]
struct Events {
    braked: Option<(bool, u64)>,
    epochs: [Option<u32>; 5],
    sensor_faults: u32,
}

/// The log files of the run directory, read on from where they were.
#[derive(Default)]
struct LogTail {
    offsets: BTreeMap<PathBuf, u64>,
}

/// What `path` holds from `*off` on (from 0 again if the file is shorter
/// than that: it was started anew); `None` if it cannot be read.
fn read_from(path: &Path, off: &mut u64) -> Option<Vec<u8>> {
    use std::io::{Read, Seek, SeekFrom};
    let mut f = std::fs::File::open(path).ok()?;
    let len = f.metadata().ok()?.len();
    if len < *off {
        *off = 0;
    }
    f.seek(SeekFrom::Start(*off)).ok()?;
    let mut v = Vec::with_capacity((len - *off) as usize);
    f.read_to_end(&mut v).ok()?;
    Some(v)
}

/// Where the recording stands, for `recorder.counters.json`.
#[derive(Debug, Default, serde::Serialize)]
pub struct RecordingCounters {
    pub enabled: bool,
    pub messages: u64,
    pub logs: u64,
    pub files: u32,
    pub bytes: u64,
    pub failed: Option<String>,
}

/// The recording of the process stack.
pub struct McapRecorder {
    writer: Option<RunWriter>,
    clock: Clock,
    dir: PathBuf,
    extra: Extra,
    batch: Vec<Any>,
    events: Events,
    tail: LogTail,
    next_tail_ns: u64,
    rt_seen: BTreeMap<String, String>,
    failed: Option<String>,
}

/// The logs and RT reports are looked at this often (ns).
const TAIL_EVERY_NS: u64 = 200_000_000;

impl McapRecorder {
    /// The recording in `dir` (or none, `[record] mcap = false`), with the
    /// inputs only it needs on `node`.
    pub fn open(
        dir: &Path,
        node: &IpcNode,
        cfg: &RecordConfig,
        launch_toml: &str,
        prefix: &str,
    ) -> anyhow::Result<Self> {
        let b = RECORDER_SUBSCRIBER_BUFFER;
        let extra = Extra {
            raw: node.input_polled(HW_RAW, b)?,
            heading: node.input_polled(HW_HEADING, b)?,
            sense: node.input_polled(SENSE_SAMPLE, b)?,
            state: node.input_polled(HW_STATE, b)?,
            op_command: node.input_polled(OP_COMMAND, b)?,
            stats: node.input_polled(DIAG_STATS, b)?,
        };
        let unix = Clock::unix_now_ns();
        let mono = monotonic_ns();
        let clock = Clock {
            header_clock: "CLOCK_MONOTONIC",
            unix_minus_header_ns: i128::from(unix) - i128::from(mono),
        };
        let mut failed = None;
        let writer = if cfg.mcap {
            let ctx = recorder::recording::context(
                launch_toml,
                "run",
                prefix,
                runtime::machine::machine().pairs(),
                &clock,
            );
            // no recording is no reason to stop the trace, nor the stack
            match RunWriter::create(dir, cfg.settings(), ctx) {
                Ok(w) => Some(w),
                Err(e) => {
                    tracing::error!("no recording (the trace goes on): {e}");
                    failed = Some(e.to_string());
                    None
                }
            }
        } else {
            None
        };
        Ok(McapRecorder {
            writer,
            clock,
            dir: dir.to_path_buf(),
            extra,
            batch: Vec::with_capacity(1024),
            events: Events::default(),
            tail: LogTail::default(),
            next_tail_ns: 0,
            rt_seen: BTreeMap::new(),
            failed,
        })
    }

    /// A sample drained from one of the recorder's own inputs.
    pub fn note(&mut self, s: impl Into<Any>) {
        if self.writer.is_some() {
            self.batch.push(s.into());
        }
    }

    /// Drains the inputs only the recording has; the samples received.
    pub fn drain_extra(&mut self) -> usize {
        if self.writer.is_none() {
            return 0;
        }
        let batch = &mut self.batch;
        let e = &self.extra;
        let mut n = 0;
        let mut take = |r: Result<usize, runtime::ipc::IpcError>| {
            if let Ok(k) = r {
                n += k;
            }
        };
        take(e.raw.drain_each(|s| {
            batch.push(s.into());
            true
        }));
        take(e.heading.drain_each(|s| {
            batch.push(s.into());
            true
        }));
        take(e.sense.drain_each(|s| {
            batch.push(s.into());
            true
        }));
        take(e.state.drain_each(|s| {
            batch.push(s.into());
            true
        }));
        take(e.op_command.drain_each(|s| {
            batch.push(s.into());
            true
        }));
        take(e.stats.drain_each(|s| {
            batch.push(s.into());
            true
        }));
        n
    }

    /// Writes the samples collected since the last call, in stamp order,
    /// with the events they show; every [`TAIL_EVERY_NS`] the new lines
    /// of the logs and the RT reports too.
    pub fn write_batch(&mut self) {
        let mut batch = std::mem::take(&mut self.batch);
        batch.sort_by_key(Any::stamp_ns);
        let r = (|| -> Result<(), recorder::recording::write::WriteError> {
            for s in &batch {
                self.events_of(s)?;
                self.push_any(s)?;
            }
            let now = monotonic_ns();
            if now >= self.next_tail_ns {
                self.next_tail_ns = now + TAIL_EVERY_NS;
                self.tail_logs()?;
                self.rt_reports()?;
            }
            Ok(())
        })();
        batch.clear();
        self.batch = batch;
        if let Err(e) = r {
            self.fail(e.to_string());
        }
    }

    fn fail(&mut self, e: String) {
        tracing::error!("the recording stops here (the trace goes on): {e}");
        self.failed = Some(e);
        // what is written stays readable: the writer closes its file
        self.writer = None;
    }

    fn push_any(&mut self, s: &Any) -> Result<(), recorder::recording::write::WriteError> {
        let Some(w) = self.writer.as_mut() else {
            return Ok(());
        };
        let t = self.clock.unix_ns(s.stamp_ns());
        fn one<T: Recorded>(
            w: &mut RunWriter,
            x: &T,
            t: u64,
        ) -> Result<(), recorder::recording::write::WriteError> {
            w.push(x, t, t)
        }
        match s {
            Any::Raw(x) => one(w, x, t),
            Any::Heading(x) => one(w, x, t),
            Any::Truth(x) => one(w, x, t),
            Any::Sense(x) => one(w, x, t),
            Any::Est(x) => one(w, x, t),
            Any::Torque(x) => one(w, x, t),
            Any::Cmd(x) => one(w, x, t),
            Any::State(x) => one(w, x, t),
            Any::OpCommand(x) => one(w, x, t),
            Any::OpStatus(x) => one(w, x, t),
            Any::Stats(x) => one(w, x, t),
            Any::EstB(x) => w.push_standby(x, t, t),
            Any::TorqueB(x) => w.push_standby(x, t, t),
            Any::CmdB(x) => w.push_standby(x, t, t),
        }
    }

    fn log(
        &mut self,
        level: LogLevel,
        name: &str,
        msg: &str,
        t: u64,
    ) -> Result<(), recorder::recording::write::WriteError> {
        match self.writer.as_mut() {
            Some(w) => w.log(level, name, msg, t),
            None => Ok(()),
        }
    }

    /// The brake, restart and sensor events `s` shows, on `/log`.
    fn events_of(&mut self, s: &Any) -> Result<(), recorder::recording::write::WriteError> {
        let h = *s.header();
        let t = self.clock.unix_ns(h.stamp_ns);
        let secs = h.cycle as f64 * 1e-3;
        if let Some((i, name)) = s.publisher() {
            let before = self.events.epochs[i].replace(h.epoch);
            if let Some(e) = before.filter(|&e| e != h.epoch) {
                let msg = format!(
                    "{name} publishes under a new epoch ({e} -> {}) from cycle {} ({secs:.3} s): it restarted",
                    h.epoch, h.cycle
                );
                self.log(LogLevel::Warning, name, &msg, t)?;
            }
        }
        match s {
            Any::Raw(r) => {
                let braked = r.header.flags & FLAG_BRAKED != 0;
                let was = self.events.braked;
                self.events.braked = Some((
                    braked,
                    if was.map(|w| w.0) == Some(braked) {
                        was.map_or(h.cycle, |w| w.1)
                    } else {
                        h.cycle
                    },
                ));
                match was {
                    Some((false, _)) if braked => {
                        let msg = format!("the drives braked at cycle {} ({secs:.3} s)", h.cycle);
                        self.log(LogLevel::Warning, "sim-hardware", &msg, t)?;
                    }
                    Some((true, since)) if !braked => {
                        let msg = format!(
                            "the drives released the brake at cycle {} ({secs:.3} s), after {} ms",
                            h.cycle,
                            h.cycle.saturating_sub(since)
                        );
                        self.log(LogLevel::Info, "sim-hardware", &msg, t)?;
                    }
                    _ => {}
                }
            }
            Any::Est(e) => {
                let (old, new) = (self.events.sensor_faults, e.sensor_faults);
                self.events.sensor_faults = new;
                for (bit, name) in SENSOR_FAULT_NAMES.iter().enumerate() {
                    let m = 1u32 << bit;
                    if new & m != 0 && old & m == 0 {
                        let msg = format!(
                            "sensor {name} left out from cycle {} ({secs:.3} s)",
                            h.cycle
                        );
                        self.log(LogLevel::Warning, "estimator", &msg, t)?;
                    } else if old & m != 0 && new & m == 0 {
                        let msg = format!(
                            "sensor {name} back in use from cycle {} ({secs:.3} s)",
                            h.cycle
                        );
                        self.log(LogLevel::Info, "estimator", &msg, t)?;
                    }
                }
            }
            _ => {}
        }
        Ok(())
    }

    /// The new complete lines of every `*.log` of the run directory.
    fn tail_logs(&mut self) -> Result<(), recorder::recording::write::WriteError> {
        let Ok(rd) = std::fs::read_dir(&self.dir) else {
            return Ok(());
        };
        let mut logs: Vec<PathBuf> = rd
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "log"))
            .collect();
        logs.sort();
        for p in logs {
            let name = p
                .file_stem()
                .map_or_else(String::new, |s| s.to_string_lossy().into_owned());
            let off = self.tail.offsets.entry(p.clone()).or_insert(0);
            let Some(new) = read_from(&p, off) else {
                continue;
            };
            let Some(end) = new.iter().rposition(|&b| b == b'\n') else {
                continue;
            };
            *off += end as u64 + 1;
            let text = String::from_utf8_lossy(&new[..end]).into_owned();
            let now = self.clock.unix_ns(monotonic_ns());
            for line in text.lines().filter(|l| !l.trim().is_empty()) {
                let (t, level, msg) = parse_line(line);
                self.log(level, &name, &msg, t.unwrap_or(now))?;
            }
        }
        Ok(())
    }

    /// Each process's `NAME.rt.json` (the real-time settings in effect)
    /// as metadata `rt`, when it appears or changes (a restart).
    fn rt_reports(&mut self) -> Result<(), recorder::recording::write::WriteError> {
        for name in shared_types::topology::names() {
            let p = self.dir.join(format!("{name}.rt.json"));
            let Ok(text) = std::fs::read_to_string(&p) else {
                continue;
            };
            if self.rt_seen.get(name) == Some(&text) {
                continue;
            }
            self.rt_seen.insert(name.to_string(), text.clone());
            let mut m = BTreeMap::new();
            m.insert("process".to_string(), name.to_string());
            m.insert("json".to_string(), text);
            if let Some(w) = self.writer.as_mut() {
                w.add_metadata(&format!("rt.{name}"), m)?;
            }
        }
        Ok(())
    }

    /// Writes what is left, closes the file; the counters.
    pub fn finish(mut self) -> RecordingCounters {
        self.drain_extra();
        self.write_batch();
        // the last lines of the logs (the supervisor's stop comes after)
        self.next_tail_ns = 0;
        self.write_batch();
        let mut c = RecordingCounters {
            enabled: self.writer.is_some() || self.failed.is_some(),
            failed: self.failed.take(),
            ..RecordingCounters::default()
        };
        if let Some(w) = self.writer.take() {
            match w.finish() {
                Ok(k) => {
                    c.messages = k.messages.iter().sum();
                    c.logs = k.logs;
                    c.files = k.rotations + 1;
                    c.bytes = k.bytes;
                }
                Err(e) => {
                    tracing::error!("closing the recording: {e}");
                    c.failed = Some(e.to_string());
                }
            }
        }
        c
    }
}
