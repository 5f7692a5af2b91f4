//! What every process main shares: the command line of the process
//! contract (`docs/process-contract.md`), the launch file, the run-directory
//! files, exit codes, and [`run_stage`], the whole life of a downstream
//! stage process around its pure `step`.
//!
//! A downstream stage's main is then a few lines:
//!
//! ```ignore
//! fn main() -> std::process::ExitCode {
//!     runtime::main_support::process_main(ProcessKind::Sensor, |proc| {
//!         #[derive(serde::Deserialize)]
//!         struct Cfg { sensor: SensorConfig, sensors: SensorSpecs }
//!         let cfg: Cfg = proc.config()?;
//!         let mut stage = SensorStage::new(&cfg.sensor, &cfg.sensors, proc.epoch())
//!             .map_err(bad_config)?;
//!         run_stage(proc, HW_RAW, SENSE_SAMPLE, &mut stage,
//!                   |s, raw, now| s.step(raw, now),
//!                   |s| serde_json::json!({ "rejected_channels": s.rejected_channels().total() }))
//!     })
//! }
//! ```
//!
//! Files a process writes into `--run-dir` (each written whole to a
//! temporary name and renamed, so a reader never sees half a file):
//! - `NAME.rt.json`: the [`RtReport`] of the real-time settings in effect;
//! - `NAME.ready`: its pid, once every port exists;
//! - at the end: `NAME.<hist>.hgrm` per histogram, `NAME.hist.json`, and
//!   `NAME.counters.json`.
//!
//! Exit codes: [`EXIT_OK`], [`EXIT_FAILURE`], [`EXIT_USAGE`] (bad
//! arguments or a launch file that makes no sense: nothing was run),
//! [`EXIT_NOT_CONNECTED`] (sim-hardware: the chain did not connect in time).

use std::fmt::Debug;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use iceoryx2::prelude::ZeroCopySend;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use shared_types::{HasHeader, Ranges, Reject, SeqTracker, Validate, FLAG_LAST_CYCLE, PERIOD_NS};

use crate::clock::{age_ns, monotonic_ns};
use crate::cycle::{run_loop, Control, LoopSettings, WakeReason};
use crate::ipc::{InputCounters, IpcError, IpcNode, PREFIX_ENV};
use crate::process::{ProcessSettings, ProcessesConfig};
use crate::rt::RtReport;
use crate::stats::{Counters, ProcessKind, StatsPublisher};
use crate::timing::StageTimers;

/// Success.
pub const EXIT_OK: u8 = 0;
/// A failure while running (IPC, files).
pub const EXIT_FAILURE: u8 = 1;
/// Bad arguments or a launch file that makes no sense; nothing was run.
pub const EXIT_USAGE: u8 = 2;
/// sim-hardware: the chain did not connect within its bound.
pub const EXIT_NOT_CONNECTED: u8 = 3;

/// A downstream stage counts its input as silent after this many periods
/// without a sample.
pub const SILENCE_PERIODS: u64 = 5;
/// A sample older than this on receipt is rejected as stale (ns).
pub const STALE_AFTER_NS: u64 = SILENCE_PERIODS * PERIOD_NS;
/// At most one warning line per this interval for a repeated condition.
pub const WARN_INTERVAL_NS: u64 = 1_000_000_000;

/// The command line of every stillwater process (see the process contract).
#[derive(Debug, Clone, Parser)]
#[command(
    about = "A process of the stillwater stack; normally started by `stillwater run`.",
    long_about = "A process of the stillwater stack, normally started by `stillwater run` \
(see docs/process-contract.md).\n\n\
It reads the sections it needs from the effective launch file, applies its \
[processes.NAME] real-time settings (writing RUN_DIR/NAME.rt.json), creates its \
iceoryx2 ports under PREFIX, writes RUN_DIR/NAME.ready (its pid) and runs until \
SIGTERM/SIGINT (sim-hardware: until run.duration_s has elapsed), then writes \
RUN_DIR/NAME.<hist>.hgrm, NAME.hist.json and NAME.counters.json and exits 0.\n\n\
Exit codes: 0 ok, 1 failure, 2 bad arguments or launch file, 3 chain not connected \
(sim-hardware). Log level: STILLWATER_LOG (e.g. debug)."
)]
pub struct ProcessArgs {
    /// The effective launch file written by the supervisor (TOML, all keys present).
    #[arg(long, value_name = "RUN_DIR/launch.toml")]
    pub launch: PathBuf,
    /// The run directory: ready, RT report, histograms and counters go here.
    #[arg(long, value_name = "RUN_DIR")]
    pub run_dir: PathBuf,
    /// The iceoryx2 prefix of this run (every run and test has its own).
    #[arg(long, env = PREFIX_ENV, value_name = "PREFIX")]
    pub prefix: String,
    /// The publisher epoch of this start (a new one at every restart; 0 or
    /// absent: a fresh one is drawn).
    #[arg(long, value_name = "N")]
    pub epoch: Option<u32>,
    /// sim-hardware only: resume the plant from this snapshot (JSON written
    /// by the supervisor at a restart) and continue the clock at the cycle
    /// after it, without waiting for the chain (the others are running).
    #[arg(long, value_name = "FILE")]
    pub resume: Option<PathBuf>,
}

/// An error that ends the process with a given exit code.
#[derive(Debug)]
pub struct ExitError {
    /// The exit code.
    pub code: u8,
    /// What went wrong.
    pub error: anyhow::Error,
}

impl std::fmt::Display for ExitError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:#}", self.error)
    }
}

impl std::error::Error for ExitError {}

impl ExitError {
    /// An error with exit code `code`.
    pub fn new(code: u8, error: impl Into<anyhow::Error>) -> Self {
        ExitError {
            code,
            error: error.into(),
        }
    }
}

/// Wraps a configuration error (a stage's `new` refusing its parameters) so
/// that the process exits with [`EXIT_USAGE`].
pub fn bad_config<E>(e: E) -> anyhow::Error
where
    E: std::error::Error + Send + Sync + 'static,
{
    ExitError::new(
        EXIT_USAGE,
        anyhow::Error::new(e).context("invalid launch file"),
    )
    .into()
}

/// Runs a process main: parses the arguments (exit 2 on bad ones), starts
/// logging (`STILLWATER_LOG`, default `info`, on stderr), arms the death
/// signal on the supervisor's death ([`crate::parent::die_with_parent`]),
/// reads the launch file, then runs `body`. An error from `body` is logged
/// and mapped to its exit code ([`ExitError`], else [`EXIT_FAILURE`]).
pub fn process_main<F>(kind: ProcessKind, body: F) -> ExitCode
where
    F: FnOnce(&Process) -> anyhow::Result<()>,
{
    let args = ProcessArgs::parse();
    init_logging();
    let span = tracing::info_span!("proc", name = kind.name()).entered();
    let result = Process::new(kind, args).and_then(|p| body(&p));
    let code = match result {
        Ok(()) => EXIT_OK,
        Err(e) => {
            let code = e
                .downcast_ref::<ExitError>()
                .map_or(EXIT_FAILURE, |x| x.code);
            // Once, on stderr (the supervisor keeps it), whatever the log level.
            eprintln!("stillwater-{}: error: {e:#}", kind.name());
            code
        }
    };
    drop(span);
    ExitCode::from(code)
}

/// Starts `tracing` output on stderr, filtered by `STILLWATER_LOG`
/// (default `info`). Idempotent.
pub fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_env("STILLWATER_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_target(false)
        .try_init();
}

/// One started process: its arguments, its launch-file text and its
/// `[processes.NAME]` settings.
#[derive(Debug)]
pub struct Process {
    kind: ProcessKind,
    args: ProcessArgs,
    launch_text: String,
    settings: ProcessSettings,
    epoch: u32,
}

#[derive(Deserialize)]
struct ProcessesOnly {
    #[serde(default)]
    processes: ProcessesConfig,
}

impl Process {
    /// Checks the arguments, arms the death signal, reads the launch file
    /// and its `[processes]` section, creates the run directory.
    pub fn new(kind: ProcessKind, args: ProcessArgs) -> anyhow::Result<Self> {
        // sim-hardware brakes its drives before it dies with the supervisor.
        let death = if kind == ProcessKind::SimHardware {
            nix::sys::signal::Signal::SIGTERM
        } else {
            nix::sys::signal::Signal::SIGKILL
        };
        match crate::parent::die_with_parent_signal(death) {
            Ok(()) => {}
            Err(e @ crate::parent::ParentError::Orphaned { .. }) => {
                return Err(ExitError::new(EXIT_FAILURE, e).into())
            }
            Err(e) => tracing::warn!("{e}; this process will not die with its supervisor"),
        }
        let launch_text = std::fs::read_to_string(&args.launch).map_err(|e| {
            ExitError::new(
                EXIT_USAGE,
                anyhow::anyhow!("cannot read the launch file {}: {e}", args.launch.display()),
            )
        })?;
        let processes: ProcessesOnly = parse_toml(&launch_text, &args.launch)?;
        let settings = processes
            .processes
            .get(kind.name())
            .cloned()
            .unwrap_or_default();
        if let Err(e) = settings.validate(kind.name(), crate::process::cpu_count()) {
            return Err(ExitError::new(EXIT_USAGE, e).into());
        }
        std::fs::create_dir_all(&args.run_dir).map_err(|e| {
            ExitError::new(
                EXIT_FAILURE,
                anyhow::anyhow!(
                    "cannot create the run directory {}: {e}",
                    args.run_dir.display()
                ),
            )
        })?;
        let epoch = match args.epoch {
            Some(e) if e != 0 => e,
            _ => crate::ipc::new_epoch(),
        };
        Ok(Process {
            kind,
            args,
            launch_text,
            settings,
            epoch,
        })
    }

    /// The process kind.
    pub fn kind(&self) -> ProcessKind {
        self.kind
    }

    /// The process name ("sensor", ...), as in file and section names.
    pub fn name(&self) -> &'static str {
        self.kind.name()
    }

    /// The arguments.
    pub fn args(&self) -> &ProcessArgs {
        &self.args
    }

    /// The run directory.
    pub fn run_dir(&self) -> &Path {
        &self.args.run_dir
    }

    /// The iceoryx2 prefix.
    pub fn prefix(&self) -> &str {
        &self.args.prefix
    }

    /// The publisher epoch of this start (`--epoch`, or a fresh one).
    pub fn epoch(&self) -> u32 {
        self.epoch
    }

    /// `[processes.NAME]`.
    pub fn settings(&self) -> &ProcessSettings {
        &self.settings
    }

    /// `processes.NAME.deadline_us` in ns.
    pub fn deadline_ns(&self) -> u64 {
        u64::from(self.settings.deadline_us) * 1_000
    }

    /// The launch file deserialised into the caller's own struct of the
    /// sections it needs (unknown sections are ignored unless `T` denies
    /// them). An error exits with [`EXIT_USAGE`].
    pub fn config<T: DeserializeOwned>(&self) -> anyhow::Result<T> {
        parse_toml(&self.launch_text, &self.args.launch)
    }

    /// Applies `[processes.NAME]`'s real-time settings ([`crate::rt::apply`]:
    /// refused settings are warned about and skipped) and writes
    /// `NAME.rt.json`. Call before any thread is spawned.
    pub fn apply_rt(&self) -> anyhow::Result<RtReport> {
        let report = crate::rt::apply(&self.settings.rt());
        self.write_json("rt.json", &report)?;
        Ok(report)
    }

    /// The iceoryx2 node of this process (named after it) on the run's prefix.
    pub fn node(&self) -> anyhow::Result<IpcNode> {
        Ok(IpcNode::new(self.name(), Some(&self.args.prefix))?)
    }

    /// Writes `NAME.ready` (the pid): every port of this process exists.
    pub fn write_ready(&self) -> anyhow::Result<()> {
        self.write_file("ready", format!("{}\n", std::process::id()).as_bytes())
    }

    /// Writes `NAME.<hist>.hgrm` for every histogram and `NAME.hist.json`.
    pub fn write_histograms(&self, timers: &StageTimers) -> anyhow::Result<()> {
        // The loop is over: what follows allocates (see `alloc_count`).
        crate::alloc_count::freeze();
        timers.write_histograms(self.run_dir(), self.name())?;
        Ok(())
    }

    /// Writes `NAME.counters.json`.
    /// Adds `allocations_after_warmup` and its companions
    /// ([`crate::alloc_count::annotate`]) to an object.
    pub fn write_counters<C: Serialize>(&self, counters: &C) -> anyhow::Result<()> {
        let mut value = serde_json::to_value(counters)?;
        crate::alloc_count::annotate(&mut value);
        self.write_json("counters.json", &value)
    }

    /// Writes `RUN_DIR/NAME.<suffix>` as pretty JSON.
    pub fn write_json<C: Serialize>(&self, suffix: &str, value: &C) -> anyhow::Result<()> {
        let mut text = serde_json::to_string_pretty(value)?;
        text.push('\n');
        self.write_file(suffix, text.as_bytes())
    }

    /// Writes `RUN_DIR/NAME.<suffix>` whole: to a temporary name, then renamed.
    pub fn write_file(&self, suffix: &str, bytes: &[u8]) -> anyhow::Result<()> {
        let path = self.path(suffix);
        let tmp = self
            .run_dir()
            .join(format!(".{}.{suffix}.tmp", self.name()));
        std::fs::write(&tmp, bytes)
            .and_then(|()| std::fs::rename(&tmp, &path))
            .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))
    }

    /// `RUN_DIR/NAME.<suffix>`.
    pub fn path(&self, suffix: &str) -> PathBuf {
        self.run_dir().join(format!("{}.{suffix}", self.name()))
    }
}

fn parse_toml<T: DeserializeOwned>(text: &str, path: &Path) -> anyhow::Result<T> {
    toml::from_str(text).map_err(|e| {
        ExitError::new(
            EXIT_USAGE,
            anyhow::anyhow!("launch file {}: {e}", path.display()),
        )
        .into()
    })
}

/// A condition reported at most once per [`WARN_INTERVAL_NS`]: the first
/// occurrence is reported at once, later ones are counted and reported with
/// the next line that is due. Never allocates.
#[derive(Debug, Clone, Copy, Default)]
pub struct RateLimited {
    last_line_ns: Option<u64>,
    pending: u64,
}

impl RateLimited {
    /// Counts one occurrence at `now_ns`; returns `Some(n)` when a line is
    /// due, `n` being the occurrences since the last line (this one included).
    pub fn hit(&mut self, now_ns: u64) -> Option<u64> {
        self.pending += 1;
        let due = match self.last_line_ns {
            Some(t) => now_ns.saturating_sub(t) >= WARN_INTERVAL_NS,
            None => true,
        };
        if due {
            self.last_line_ns = Some(now_ns);
            let n = self.pending;
            self.pending = 0;
            Some(n)
        } else {
            None
        }
    }
}

/// Rejected input samples per [`Reject`] reason (`Serialize`s as an object
/// keyed by [`Reject::name`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RejectCounts {
    counts: [u64; 6],
}

const REJECT_NAMES: [&str; 6] = [
    "non-finite",
    "out-of-range",
    "stale",
    "out-of-order",
    "foreign-epoch",
    "bad-stamp",
];

impl RejectCounts {
    /// Counts one rejection.
    pub fn count(&mut self, r: &Reject) {
        let i = match r {
            Reject::NonFinite(_) => 0,
            Reject::OutOfRange(_) => 1,
            Reject::Stale => 2,
            Reject::OutOfOrder => 3,
            Reject::ForeignEpoch => 4,
            Reject::BadStamp => 5,
        };
        self.counts[i] += 1;
    }

    /// All rejections.
    pub fn total(&self) -> u64 {
        self.counts.iter().sum()
    }
}

impl Serialize for RejectCounts {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut m = s.serialize_map(Some(REJECT_NAMES.len()))?;
        for (name, n) in REJECT_NAMES.iter().zip(self.counts) {
            m.serialize_entry(name, &n)?;
        }
        m.end()
    }
}

/// `NAME.counters.json` of a downstream stage.
#[derive(Debug, Clone, Serialize)]
pub struct StageCounters {
    /// The process name.
    pub process: &'static str,
    /// The publisher epoch of this start.
    pub epoch: u32,
    /// Cycles computed (outputs published or attempted).
    pub cycles: u64,
    /// Input samples rejected by validation, all reasons.
    pub rejected: u64,
    /// The same per reason.
    pub rejected_by_reason: RejectCounts,
    /// Input samples published upstream that this stage did not act on
    /// (skipped in a drain plus overwritten in the buffer).
    pub lost: u64,
    /// The input port's own counters.
    pub input: InputCounters,
    /// Times the input went silent (no sample for [`SILENCE_PERIODS`]
    /// periods) after it had been live; silence before the first sample is
    /// not counted.
    pub input_silent: u64,
    /// Silence deadlines hit while the input was silent (one per
    /// [`SILENCE_PERIODS`] periods of silence, before the first sample too).
    pub input_silent_deadlines: u64,
    /// Outputs older than `processes.NAME.deadline_us` (from `origin_ns`) on publish.
    pub deadline_misses: u64,
    /// Cycles whose compute time exceeded one period.
    pub overruns: u64,
    /// Publications that failed (loan or send); the cycle's output is lost.
    pub publish_errors: u64,
    /// Notifications that failed (their samples were delivered).
    pub notify_failures: u64,
    /// Receive errors on the input.
    pub receive_errors: u64,
    /// `diag/stats` samples published.
    pub stats_published: u64,
    /// The stage's own counters.
    pub stage: serde_json::Value,
}

/// The whole life of a downstream stage process around `step`:
///
/// 1. real-time settings and `NAME.rt.json`;
/// 2. the node, the input on `input_service` (control-path buffer), the
///    output on `output_service` (with this start's epoch), `diag/stats`,
///    then `NAME.ready`;
/// 3. [`run_loop`] woken by the input, with a silence deadline of
///    [`SILENCE_PERIODS`] periods and the 10 Hz stats tick; per wake:
///    validate every queued sample (payload: [`Validate`]; header: a
///    [`SeqTracker`] for order, epoch and freshness, [`STALE_AFTER_NS`]),
///    `step(stage, &newest_valid, now)`, publish it stamped, record input age,
///    compute time, output age and period, count deadline misses
///    (output age > `processes.NAME.deadline_us`);
/// 4. on SIGTERM/SIGINT: the histograms and `NAME.counters.json` (with
///    `own_counters(stage)` under `"stage"`).
///
/// Rejected samples are counted per reason, with at most one warning line
/// per second. Nothing in the per-cycle path allocates (the warning line
/// formats, at most once per second).
pub fn run_stage<S, In, Out, F, C>(
    proc: &Process,
    input_service: &'static str,
    output_service: &'static str,
    stage: &mut S,
    mut step: F,
    own_counters: C,
) -> anyhow::Result<()>
where
    In: Debug + Copy + ZeroCopySend + HasHeader + Validate + 'static,
    Out: Debug + Copy + ZeroCopySend + HasHeader + 'static,
    F: FnMut(&mut S, &In, u64) -> Out,
    C: FnOnce(&S) -> serde_json::Value,
{
    proc.apply_rt()?;

    let node = proc.node()?;
    let input = node.input::<In>(input_service)?;
    let mut output = node.output::<Out>(output_service)?;
    output.set_epoch(proc.epoch());
    let mut stats = StatsPublisher::new(&node, proc.kind())?;
    let mut timers = StageTimers::new()?;
    proc.write_ready()?;
    tracing::info!(
        input = input_service,
        output = output_service,
        epoch = proc.epoch(),
        "ready"
    );

    let ranges = Ranges::default();
    let deadline_ns = proc.deadline_ns();
    let mut tracker = SeqTracker::default();
    let mut c = StageCounters {
        process: proc.name(),
        epoch: proc.epoch(),
        cycles: 0,
        rejected: 0,
        rejected_by_reason: RejectCounts::default(),
        lost: 0,
        input: InputCounters::default(),
        input_silent: 0,
        input_silent_deadlines: 0,
        deadline_misses: 0,
        overruns: 0,
        publish_errors: 0,
        notify_failures: 0,
        receive_errors: 0,
        stats_published: 0,
        stage: serde_json::Value::Null,
    };
    let mut live = false;
    let mut ended = false;
    let mut reject_warn = RateLimited::default();
    let mut silent_warn = RateLimited::default();
    let mut io_warn = RateLimited::default();

    let settings = LoopSettings::new(Duration::from_nanos(SILENCE_PERIODS * PERIOD_NS));
    let exit = run_loop(&[&input], settings, |reason| {
        match reason {
            WakeReason::Input(_) => {
                let t_wake = monotonic_ns();
                // Every queued sample is validated, oldest first; the newest
                // valid one is stepped on (a bad sample, e.g. a foreign
                // publisher's, never hides a good one queued before it).
                let drained = input.drain_valid(|sample| {
                    let h = *sample.header();
                    let checked = sample
                        .validate(&ranges)
                        .and_then(|()| tracker.check(&h, t_wake, STALE_AFTER_NS));
                    let Err(r) = checked else { return true };
                    c.rejected_by_reason.count(&r);
                    c.rejected += 1;
                    if let Some(n) = reject_warn.hit(t_wake) {
                        tracing::warn!(
                            service = input_service,
                            reason = r.name(),
                            field = r.field(),
                            count = n,
                            total = c.rejected,
                            "input samples rejected (at most one line per second)"
                        );
                    }
                    false
                });
                let sample = match drained {
                    Ok(Some(s)) => s,
                    Ok(None) => return Control::Continue,
                    Err(e) => {
                        c.receive_errors += 1;
                        if let Some(n) = io_warn.hit(monotonic_ns()) {
                            tracing::warn!(count = n, "receive failed: {e}");
                        }
                        return Control::Continue;
                    }
                };
                let now = monotonic_ns();
                live = true;
                ended |= sample.header().flags & FLAG_LAST_CYCLE != 0;
                timers.record_arrival(now);
                timers.record(
                    StageTimers::INPUT_AGE,
                    age_ns(now, sample.header().origin_ns),
                );
                let out = step(stage, &sample, now);
                let t_out = monotonic_ns();
                let compute = t_out.saturating_sub(now);
                timers.record(StageTimers::COMPUTE, compute);
                if compute > PERIOD_NS {
                    c.overruns += 1;
                }
                c.cycles += 1;
                match output.publish_stamped(out, t_out) {
                    Ok(()) | Err(IpcError::Notify { .. }) => {}
                    Err(e) => {
                        c.publish_errors += 1;
                        if let Some(n) = io_warn.hit(t_out) {
                            tracing::warn!(count = n, "publish failed: {e}");
                        }
                    }
                }
                let out_age = age_ns(t_out, out.header().origin_ns);
                timers.record(StageTimers::OUTPUT_AGE, out_age);
                if out_age > deadline_ns {
                    c.deadline_misses += 1;
                }
            }
            WakeReason::Deadline(_) if ended => {
                // The scenario's last cycle went by: the silence is the end
                // of the run (the supervisor stops this process next).
                if live {
                    live = false;
                    tracing::info!(service = input_service, "input ended after the last cycle");
                }
            }
            WakeReason::Deadline(_) => {
                c.input_silent_deadlines += 1;
                if live {
                    live = false;
                    c.input_silent += 1;
                    if let Some(n) = silent_warn.hit(monotonic_ns()) {
                        tracing::warn!(
                            service = input_service,
                            count = n,
                            "input silent for {SILENCE_PERIODS} periods"
                        );
                    }
                }
            }
            WakeReason::Tick => {
                let counters = Counters {
                    cycles: c.cycles,
                    rejected: c.rejected,
                    lost: input.counters().lost(),
                    deadline_misses: c.deadline_misses,
                };
                match stats.publish(&counters, &timers, monotonic_ns()) {
                    Ok(()) | Err(IpcError::Notify { .. }) => c.stats_published += 1,
                    Err(e) => {
                        if let Some(n) = io_warn.hit(monotonic_ns()) {
                            tracing::warn!(count = n, "stats publish failed: {e}");
                        }
                    }
                }
            }
        }
        Control::Continue
    });

    // Outputs first, even if the loop failed: they are what the run leaves.
    crate::alloc_count::freeze();
    c.input = input.counters();
    c.lost = c.input.lost();
    c.notify_failures = output.notify_failures();
    c.stage = own_counters(stage);
    let written = proc
        .write_histograms(&timers)
        .and_then(|()| proc.write_counters(&c));
    let exit = exit?;
    written?;
    tracing::info!(
        ?exit,
        cycles = c.cycles,
        rejected = c.rejected,
        lost = c.lost,
        deadline_misses = c.deadline_misses,
        "done"
    );
    drop(stats);
    drop(output);
    drop(input);
    drop(node);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rate_limit_reports_first_then_once_per_interval() {
        let mut r = RateLimited::default();
        assert_eq!(r.hit(10), Some(1));
        assert_eq!(r.hit(20), None);
        assert_eq!(r.hit(30), None);
        assert_eq!(r.hit(10 + WARN_INTERVAL_NS), Some(3));
        assert_eq!(r.hit(11 + WARN_INTERVAL_NS), None);
    }

    #[test]
    fn reject_counts_serialise_by_name() {
        let mut c = RejectCounts::default();
        c.count(&Reject::Stale);
        c.count(&Reject::NonFinite("x"));
        c.count(&Reject::Stale);
        assert_eq!(c.total(), 3);
        let v = serde_json::to_value(c).unwrap();
        assert_eq!(v["stale"], 2);
        assert_eq!(v["non-finite"], 1);
        assert_eq!(v["bad-stamp"], 0);
    }

    #[test]
    fn args_parse_and_bad_args_are_usage_errors() {
        let a = ProcessArgs::try_parse_from([
            "x",
            "--launch",
            "l.toml",
            "--run-dir",
            "d",
            "--prefix",
            "p_",
            "--epoch",
            "7",
        ])
        .unwrap();
        assert_eq!(a.epoch, Some(7));
        assert_eq!(a.prefix, "p_");
        let e = ProcessArgs::try_parse_from(["x", "--launch", "l.toml", "--epoch", "minus"])
            .unwrap_err();
        assert_eq!(e.exit_code(), 2);
    }
}
