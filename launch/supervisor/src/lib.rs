//! `stillwater run`: start the process stack, let it run the scenario, stop
//! it, merge what the processes left into `report.json`, and clean up.
//!
//! The order (see `docs/process-contract.md`):
//! 1. the launch configuration is loaded and validated completely by the
//!    caller before anything starts (a refused key: exit 2, nothing run);
//! 2. the run directory, its `launch.toml` (the effective config), a fresh
//!    iceoryx2 prefix `sw<pid>_<hex>_`; leftovers of that prefix, and of
//!    older `sw…` prefixes whose supervisor is dead, are removed;
//! 3. recorder, sensor, estimator, controller, allocator are started one
//!    after the other, each waited for until it writes `NAME.ready`
//!    ([`READY_TIMEOUT`]); then sim-hardware, which ends by itself after
//!    `run.duration_s` (bounded by [`HW_EXTRA_TIMEOUT`] more);
//! 4. [`DRAIN_GRACE`] later the others get SIGTERM (by pid), each is waited
//!    for [`TERM_TIMEOUT`], then SIGKILLed; SIGINT/SIGTERM to the supervisor
//!    stops everything the same way, and the report is still written;
//! 5. report, table, plots, removal of the prefix's iceoryx2 resources and
//!    a check that `/dev/shm` holds nothing of it any more.
//!
//! The children run in a process group of their own (a Ctrl-C reaches the
//! supervisor only, which then stops them in order) and die with the
//! supervisor (`runtime::parent::die_with_parent`, armed by every process
//! main; the supervisor passes its pid in `STILLWATER_SUPERVISOR_PID` and
//! spawns from its main thread). Their stdout and stderr go to
//! `DIR/NAME.log`.

use std::collections::BTreeMap;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::Context;
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use runtime::clock::monotonic_ns;
use runtime::ipc::{remove_dead_nodes, remove_run_leftovers, Input, IpcError, IpcNode, PREFIX_ENV};
use runtime::parent::SUPERVISOR_PID_ENV;
use shared_types::services::{DIAG_STATS, HW_STATE, HW_WINCH_CMD};
use shared_types::topology::{self, binary_name};
use shared_types::{PlantSnapshot, Stats, WinchCmd};

use launch_config::faults::{self, FaultKind, PlannedFault};
use launch_config::{LaunchConfig, SupervisorConfig};
use launch_report::faults::FaultRecord;
use launch_report::report::{self, ProcessExit, Report, RECORDER};

/// How long a process may take to write its `.ready`.
pub const READY_TIMEOUT: Duration = Duration::from_secs(10);
/// sim-hardware may run this much longer than `run.duration_s` (it waits
/// up to 5 s for the chain to connect, then ticks the scenario).
pub const HW_EXTRA_TIMEOUT: Duration = Duration::from_secs(30);
/// After sim-hardware ended: time for the others to drain before SIGTERM.
pub const DRAIN_GRACE: Duration = Duration::from_millis(200);
/// How long each process may take to exit after SIGTERM before SIGKILL.
pub const TERM_TIMEOUT: Duration = Duration::from_secs(5);
/// The environment variable naming the directory of the process binaries.
pub const BIN_DIR_ENV: &str = "STILLWATER_BIN_DIR";
/// Every prefix of this supervisor starts with this.
pub const PREFIX_STEM: &str = "sw";

const POLL: Duration = Duration::from_millis(10);
/// Where a running supervisor registers its run (`<pid>.json`: its pid and
/// run directory), for `stillwater inject` without `--run`.
pub const RUNS_REGISTRY: &str = "/tmp/stillwater-runs";
/// A pause between two winch commands this long is an outage.
const OUTAGE_GAP_NS: u64 = 10_000_000;
/// A fault after which the commands flowed this long without such a gap
/// caused no outage.
const NO_OUTAGE_AFTER_NS: u64 = 2_000_000_000;
/// A (re)started process that has published no heartbeat at all this long
/// after its `.ready` counts as hung (sim-hardware publishes none while it
/// waits for the chain to connect).
const FIRST_HEARTBEAT_GRACE_NS: u64 = 2_000_000_000;

/// Options of one run.
#[derive(Debug, Clone)]
pub struct RunOpts {
    /// The run directory (created).
    pub out: PathBuf,
    /// Where the process binaries are; `None`: [`bin_dir`].
    pub bin_dir: Option<PathBuf>,
    /// Render the SVG plots at the end.
    pub plots: bool,
}

/// The result of a run.
#[derive(Debug)]
pub struct RunOutcome {
    /// The merged report (also in `DIR/report.json`).
    pub report: Report,
    /// The exit code for `stillwater run`: 0 all well, 1 a process failed
    /// or did not get ready or finish in time, 130 interrupted.
    pub exit_code: i32,
    /// Lines `WARN`/`ERROR` found in the processes' logs, `[NAME] line`.
    pub log_warnings: Vec<String>,
    /// Plot files written.
    pub plots: Vec<PathBuf>,
}

/// The directory of the process binaries: `$STILLWATER_BIN_DIR`, else the
/// directory of the running executable.
pub fn bin_dir() -> anyhow::Result<PathBuf> {
    if let Some(d) = std::env::var_os(BIN_DIR_ENV) {
        return Ok(PathBuf::from(d));
    }
    let exe = std::env::current_exe().context("cannot find the running executable")?;
    exe.parent()
        .map(Path::to_path_buf)
        .context("the running executable has no directory")
}

/// A fresh iceoryx2 prefix for a run of this process: `sw<pid>_<hex>_`,
/// short (iceoryx2 limits the lengths of the names it builds from it).
pub fn new_prefix() -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0);
    let mix = (nanos ^ (nanos >> 29)) as u32;
    format!("{PREFIX_STEM}{}_{mix:x}_", std::process::id())
}

/// The prefix and the supervisor pid of a file name that starts with a
/// prefix of [`new_prefix`]'s form, e.g. `sw123_ab12_xyz.global_mgmt` →
/// (`sw123_ab12_`, 123).
pub fn parse_prefix(file_name: &str) -> Option<(String, u32)> {
    let rest = file_name.strip_prefix(PREFIX_STEM)?;
    let (pid, rest) = rest.split_once('_')?;
    let (hex, _) = rest.split_once('_')?;
    if pid.is_empty()
        || !pid.bytes().all(|b| b.is_ascii_digit())
        || hex.is_empty()
        || !hex.bytes().all(|b| b.is_ascii_hexdigit())
    {
        return None;
    }
    let pid: u32 = pid.parse().ok()?;
    Some((format!("{PREFIX_STEM}{pid}_{hex}_"), pid))
}

/// Names in `/dev/shm` that start with `prefix`.
pub fn shm_files_with_prefix(prefix: &str) -> Vec<String> {
    let Ok(rd) = std::fs::read_dir("/dev/shm") else {
        return Vec::new();
    };
    let mut v: Vec<String> = rd
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(prefix))
        .collect();
    v.sort();
    v
}

/// Best-effort removal of what runs of dead supervisors left behind: every
/// `sw<pid>_<hex>_` prefix in `/dev/shm` whose supervisor pid does not
/// exist any more (its children died with it) is cleaned with
/// [`remove_run_leftovers`], which itself refuses a prefix with a live
/// node. Prefixes of live supervisors (a concurrent test) are never
/// touched. Returns the prefixes cleaned.
pub fn cleanup_orphaned_prefixes(own: &str) -> Vec<String> {
    let Ok(rd) = std::fs::read_dir("/dev/shm") else {
        return Vec::new();
    };
    let mut prefixes: BTreeMap<String, u32> = BTreeMap::new();
    for e in rd.flatten() {
        if let Some((p, pid)) = parse_prefix(&e.file_name().to_string_lossy()) {
            prefixes.insert(p, pid);
        }
    }
    let mut cleaned = Vec::new();
    for (p, pid) in prefixes {
        if p == own || Path::new(&format!("/proc/{pid}")).exists() {
            continue;
        }
        // iceoryx2's cleanup may panic on a torn resource (cf. #1880):
        // never let a stranger's leftovers take this run down.
        let r = std::panic::catch_unwind(|| remove_run_leftovers(&p));
        match r {
            Ok(Ok(_)) => cleaned.push(p),
            Ok(Err(IpcError::PrefixInUse { .. })) => {}
            Ok(Err(e)) => tracing::debug!("cleanup of {p} failed: {e}"),
            Err(_) => tracing::debug!("cleanup of {p} panicked"),
        }
    }
    cleaned
}

/// Files of an earlier run in `dir` that would be mistaken for this run's.
fn clear_run_files(dir: &Path) -> anyhow::Result<()> {
    let names = report::all_processes();
    for e in std::fs::read_dir(dir)?.flatten() {
        let n = e.file_name().to_string_lossy().into_owned();
        let stale = n == "trace.csv"
            || n == "report.json"
            || n == "supervisor.json"
            || n == "sim-hardware.resume.json"
            || names.iter().any(|p| {
                n.strip_prefix(p).is_some_and(|rest| {
                    rest == ".ready"
                        || rest == ".log"
                        || rest == ".rt.json"
                        || rest == ".counters.json"
                        || rest == ".hist.json"
                        || (rest.starts_with('.') && rest.ends_with(".hgrm"))
                })
            });
        if stale {
            std::fs::remove_file(e.path())
                .with_context(|| format!("cannot remove {}", e.path().display()))?;
        }
    }
    Ok(())
}

/// One child process.
struct Proc {
    name: &'static str,
    child: Child,
    pid: u32,
    log: PathBuf,
    status: Option<ExitStatus>,
    stopped: &'static str,
    epoch: u32,
}

impl Proc {
    fn poll(&mut self) -> Option<ExitStatus> {
        if self.status.is_none() {
            if let Ok(Some(st)) = self.child.try_wait() {
                self.status = Some(st);
            }
        }
        self.status
    }

    fn signal(&self, sig: Signal) {
        if self.status.is_none() {
            // By pid, our own child only (not yet reaped, so the pid is still ours).
            let _ = kill(Pid::from_raw(self.pid as i32), sig);
        }
    }

    /// Waits up to `timeout` for the exit; true if it exited.
    fn wait_for(&mut self, timeout: Duration) -> bool {
        let t0 = Instant::now();
        loop {
            if self.poll().is_some() {
                return true;
            }
            if t0.elapsed() >= timeout {
                return false;
            }
            std::thread::sleep(POLL);
        }
    }

    /// SIGTERM, wait, SIGKILL if needed.
    fn stop(&mut self) {
        if self.poll().is_some() {
            return;
        }
        self.signal(Signal::SIGTERM);
        // A stopped process (a fault plan's SIGSTOP) must run to exit.
        self.signal(Signal::SIGCONT);
        self.stopped = "SIGTERM";
        if !self.wait_for(TERM_TIMEOUT) {
            tracing::warn!(
                "{} did not exit within {:?} of SIGTERM: SIGKILL",
                self.name,
                TERM_TIMEOUT
            );
            self.signal(Signal::SIGKILL);
            self.stopped = "SIGKILL after timeout";
            let _ = self.child.wait().map(|st| self.status = Some(st));
        }
    }

    fn exit(&self) -> ProcessExit {
        match self.status {
            Some(st) => ProcessExit {
                pid: self.pid,
                exit: describe(st),
                code: st.code(),
                signal: st.signal(),
                stopped: self.stopped.to_string(),
            },
            None => ProcessExit {
                pid: self.pid,
                exit: "unknown".into(),
                code: None,
                signal: None,
                stopped: self.stopped.to_string(),
            },
        }
    }
}

fn describe(st: ExitStatus) -> String {
    match (st.code(), st.signal()) {
        (Some(c), _) => format!("exit {c}"),
        (None, Some(s)) => {
            let name = Signal::try_from(s).map(|x| x.as_str()).unwrap_or("?");
            format!("signal {s} ({name})")
        }
        _ => "unknown".into(),
    }
}

/// Why the start-up or the run stopped early.
enum Stop {
    Interrupted,
    Failed(String),
}

struct Stack<'a> {
    dir: &'a Path,
    bins: PathBuf,
    prefix: String,
    launch: PathBuf,
    procs: Vec<Proc>,
    starts: u32,
}

impl Stack<'_> {
    fn spawn(&mut self, name: &'static str) -> Result<(), Stop> {
        let p = self.start(name, None, false)?;
        self.procs.push(p);
        self.write_supervisor_json();
        Ok(())
    }

    /// Starts process `name` (a new epoch); `resume`: sim-hardware's
    /// `--resume FILE`; `append`: keep the log of the earlier instance.
    fn start(
        &mut self,
        name: &'static str,
        resume: Option<&Path>,
        append: bool,
    ) -> Result<Proc, Stop> {
        let bin = self.bins.join(binary_name(name));
        let log = self.dir.join(format!("{name}.log"));
        let out = std::fs::OpenOptions::new()
            .create(true)
            .write(true)
            .append(append)
            .truncate(!append)
            .open(&log)
            .map_err(|e| Stop::Failed(format!("cannot create {}: {e}", log.display())))?;
        let err = out
            .try_clone()
            .map_err(|e| Stop::Failed(format!("cannot open {}: {e}", log.display())))?;
        self.starts += 1;
        let epoch = runtime::ipc::new_epoch()
            .wrapping_add(self.starts.wrapping_mul(7919))
            .max(1);
        let mut cmd = Command::new(&bin);
        if let Some(r) = resume {
            cmd.arg("--resume").arg(r);
        }
        let child = cmd
            .arg("--launch")
            .arg(&self.launch)
            .arg("--run-dir")
            .arg(self.dir)
            .arg("--prefix")
            .arg(&self.prefix)
            .arg("--epoch")
            .arg(epoch.to_string())
            .env(PREFIX_ENV, &self.prefix)
            .env(SUPERVISOR_PID_ENV, std::process::id().to_string())
            .env("NO_COLOR", "1")
            .stdin(Stdio::null())
            .stdout(out)
            .stderr(err)
            .process_group(0)
            .spawn()
            .map_err(|e| Stop::Failed(format!("cannot start {}: {e}", bin.display())))?;
        let pid = child.id();
        tracing::debug!(name, pid, epoch, "started");
        Ok(Proc {
            name,
            child,
            pid,
            log,
            status: None,
            stopped: "by itself",
            epoch,
        })
    }

    /// `DIR/supervisor.json`: the supervisor's pid, the prefix and each
    /// child's pid and epoch (rewritten at every (re)start), for
    /// `stillwater inject` and tests.
    fn write_supervisor_json(&self) {
        let children: serde_json::Map<String, serde_json::Value> = self
            .procs
            .iter()
            .map(|p| {
                (
                    p.name.to_string(),
                    serde_json::json!({ "pid": p.pid, "epoch": p.epoch }),
                )
            })
            .collect();
        let v = serde_json::json!({
            "pid": std::process::id(),
            "prefix": self.prefix,
            "run_dir": self.dir,
            "children": children,
        });
        let path = self.dir.join("supervisor.json");
        let tmp = self.dir.join(".supervisor.json.tmp");
        let text = serde_json::to_string_pretty(&v).unwrap_or_default() + "\n";
        if let Err(e) = std::fs::write(&tmp, text).and_then(|()| std::fs::rename(&tmp, &path)) {
            tracing::warn!("cannot write {}: {e}", path.display());
        }
    }

    fn index(&self, name: &str) -> Option<usize> {
        self.procs.iter().position(|p| p.name == name)
    }

    fn wait_ready(&mut self) -> Result<(), Stop> {
        let p = self.procs.last_mut().expect("a process was started");
        let ready = self.dir.join(format!("{}.ready", p.name));
        let t0 = Instant::now();
        loop {
            if std::fs::metadata(&ready).is_ok_and(|m| m.len() > 0) {
                return Ok(());
            }
            if let Some(st) = p.poll() {
                return Err(Stop::Failed(format!(
                    "{} exited ({}) before it was ready: see {}",
                    p.name,
                    describe(st),
                    p.log.display()
                )));
            }
            if runtime::shutdown::shutdown_requested() {
                return Err(Stop::Interrupted);
            }
            if t0.elapsed() >= READY_TIMEOUT {
                return Err(Stop::Failed(format!(
                    "{} did not get ready within {:?} (no {}): see {}",
                    p.name,
                    READY_TIMEOUT,
                    ready.display(),
                    p.log.display()
                )));
            }
            std::thread::sleep(POLL);
        }
    }

    /// Stops everything still running: sim-hardware first (if it runs),
    /// then the rest at once, each with SIGTERM then SIGKILL.
    fn stop_all(&mut self, grace: bool) {
        if let Some(hw) = self.procs.iter_mut().find(|p| p.name == "sim-hardware") {
            hw.stop();
        }
        if grace {
            std::thread::sleep(DRAIN_GRACE);
        }
        for p in self.procs.iter_mut() {
            if p.poll().is_none() {
                p.signal(Signal::SIGTERM);
                p.signal(Signal::SIGCONT);
                p.stopped = "SIGTERM";
            }
        }
        for p in self.procs.iter_mut() {
            // `stop` sends SIGTERM again only if it is still running: harmless.
            if !p.wait_for(TERM_TIMEOUT) {
                p.stop();
            }
        }
    }
}

/// The supervisor's own iceoryx2 ports: the heartbeats, the plant's state
/// and the winch commands (for the outage figures).
struct Ipc {
    stats: Input<Stats>,
    state: Input<PlantSnapshot>,
    cmds: Input<WinchCmd>,
    // Dropped last: the ports above belong to it.
    _node: IpcNode,
}

impl Ipc {
    fn new(prefix: &str) -> Result<Self, IpcError> {
        let node = IpcNode::new("supervisor", Some(prefix))?;
        Ok(Ipc {
            stats: node.input_polled(DIAG_STATS, 64)?,
            state: node.input_polled(HW_STATE, 16)?,
            cmds: node.input_polled(HW_WINCH_CMD, 256)?,
            _node: node,
        })
    }
}

/// Where a supervised process is in its life.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    /// Ready and watched.
    Running,
    /// Dead; restarted at `until_ns`.
    Backoff { until_ns: u64, fault: usize },
    /// Restarted; waiting for its `.ready`.
    Starting { since_ns: u64, fault: usize },
}

/// The supervision state of one process.
#[derive(Debug)]
struct Watch {
    phase: Phase,
    restarts: u32,
    /// (heartbeat, when it last progressed) of the present instance.
    heartbeat: Option<(u64, u64)>,
    running_since_ns: u64,
}

/// A planned fault done to a process, waiting to be seen by the detector.
#[derive(Debug, Clone)]
struct Injection {
    process: &'static str,
    pid: u32,
    t_ns: u64,
    cycle: Option<u64>,
    text: String,
}

/// A fault whose outage (gap in the winch commands) is still open.
#[derive(Debug, Clone, Copy)]
struct OpenOutage {
    fault: usize,
    t_ns: u64,
}

/// How the supervision loop ended.
enum Ended {
    /// sim-hardware finished the scenario.
    Finished,
    Stopped(Stop),
}

struct Supervisor<'c> {
    cfg: &'c SupervisorConfig,
    duration_s: f64,
    ipc: Option<Ipc>,
    watch: Vec<Watch>,
    plan: Vec<PlannedFault>,
    next_planned: usize,
    injections: Vec<Injection>,
    conts: Vec<(u64, &'static str, u32)>,
    faults: Vec<FaultRecord>,
    fault_t_ns: Vec<u64>,
    outages: Vec<OpenOutage>,
    last_cmd_stamp: Option<u64>,
    snapshot: Option<PlantSnapshot>,
    t0_ns: u64,
    hw_down_ns: u64,
}

fn ms(ns: u64) -> f64 {
    ns as f64 / 1e6
}

impl<'c> Supervisor<'c> {
    fn wall_s(&self, t_ns: u64) -> f64 {
        t_ns.saturating_sub(self.t0_ns) as f64 / 1e9
    }

    fn cycle(&self) -> Option<u64> {
        self.snapshot.map(|s| s.header.cycle)
    }

    /// Takes everything the supervisor's inputs hold.
    fn drain(&mut self, stack: &Stack<'_>) {
        let Some(ipc) = &self.ipc else { return };
        let now = monotonic_ns();
        let mut stats: Vec<Stats> = Vec::new();
        let _ = ipc.stats.drain_each(|s| {
            stats.push(s);
            true
        });
        for s in stats {
            let Some(spec) = topology::by_code(s.process) else {
                continue;
            };
            let Some(i) = stack.index(spec.name) else {
                continue;
            };
            let w = &mut self.watch[i];
            if stack.procs[i].pid != s.pid || w.phase != Phase::Running {
                continue;
            }
            match w.heartbeat {
                Some((hb, _)) if s.heartbeat <= hb => {}
                _ => w.heartbeat = Some((s.heartbeat, now)),
            }
        }
        // The plant snapshot to resume from: only sim-hardware's own (its
        // present epoch), and only numbers.
        let hw_epoch = stack.index("sim-hardware").map(|i| stack.procs[i].epoch);
        let ours = |s: &PlantSnapshot| Some(s.header.epoch) == hw_epoch && s.is_finite();
        while let Ok(Some(s)) = ipc.state.drain_valid(ours) {
            self.snapshot = Some(s);
        }
        let mut stamps: Vec<u64> = Vec::new();
        let _ = ipc.cmds.drain_each(|c| {
            stamps.push(c.header.stamp_ns);
            true
        });
        for st in stamps {
            let prev = self.last_cmd_stamp;
            self.last_cmd_stamp = Some(prev.map_or(st, |p| p.max(st)));
            let faults = &mut self.faults;
            self.outages.retain(|o| {
                if st <= o.t_ns {
                    return true;
                }
                let gap = prev.is_some_and(|p| st.saturating_sub(p) >= OUTAGE_GAP_NS);
                if gap {
                    faults[o.fault].outage_ms = Some(ms(st - o.t_ns));
                    false
                } else if st - o.t_ns >= NO_OUTAGE_AFTER_NS {
                    faults[o.fault].outage_ms = Some(0.0);
                    false
                } else {
                    true
                }
            });
        }
    }

    /// Does the planned faults that are due (scenario time) and the
    /// SIGCONTs of the stops.
    fn inject(&mut self, stack: &mut Stack<'_>) {
        let now = monotonic_ns();
        let conts = std::mem::take(&mut self.conts);
        for (at, name, pid) in conts {
            if now < at {
                self.conts.push((at, name, pid));
                continue;
            }
            if let Some(i) = stack.index(name) {
                let p = &mut stack.procs[i];
                if p.pid == pid && p.poll().is_none() {
                    p.signal(Signal::SIGCONT);
                    tracing::info!(
                        t = self.wall_s(now),
                        process = name,
                        "fault plan: SIGCONT (the stop was not detected as a hang)"
                    );
                }
            }
            // Resumed in time (or already handled): nothing to attribute any more.
            self.injections
                .retain(|j| !(j.process == name && j.pid == pid));
        }
        let Some(cycle) = self.cycle() else { return };
        while let Some(f) = self.plan.get(self.next_planned).cloned() {
            if (cycle as f64) < (f.at_s * 1000.0).round() {
                break;
            }
            self.next_planned += 1;
            let t = self.wall_s(now);
            match (f.kind, f.process) {
                (FaultKind::KillSupervisor, _) => {
                    tracing::info!(t, cycle, "fault plan: {}: SIGKILL to myself", f.text);
                    eprintln!(
                        "stillwater: fault plan: {}: the supervisor kills itself",
                        f.text
                    );
                    let _ = kill(Pid::from_raw(std::process::id() as i32), Signal::SIGKILL);
                    std::thread::sleep(Duration::from_secs(1));
                }
                (kind, Some(name)) => {
                    let Some(i) = stack.index(name) else { continue };
                    let p = &mut stack.procs[i];
                    if p.poll().is_some() {
                        tracing::warn!(t, "fault plan: {}: {name} is not running", f.text);
                        continue;
                    }
                    let sig = if kind == FaultKind::Stop {
                        Signal::SIGSTOP
                    } else {
                        Signal::SIGKILL
                    };
                    p.signal(sig);
                    tracing::info!(t, cycle, pid = p.pid, "fault plan: {}: {sig}", f.text);
                    self.injections.push(Injection {
                        process: name,
                        pid: p.pid,
                        t_ns: now,
                        cycle: Some(cycle),
                        text: f.text.clone(),
                    });
                    if kind == FaultKind::Stop {
                        self.conts.push((now + f.for_ms * 1_000_000, name, p.pid));
                    }
                }
                (_, None) => {}
            }
        }
    }

    /// Records the fault of process `i` (exited with `st`; `hung`: killed
    /// by the hang detector, whose heartbeat last progressed at `since`),
    /// and schedules its restart, or stops the run when its budget is spent.
    fn on_fault(
        &mut self,
        stack: &mut Stack<'_>,
        i: usize,
        st: ExitStatus,
        hung: Option<u64>,
    ) -> Result<(), Stop> {
        let now = monotonic_ns();
        let p = &stack.procs[i];
        let name = p.name;
        let inj = self
            .injections
            .iter()
            .position(|j| j.process == name && j.pid == p.pid)
            .map(|k| self.injections.remove(k));
        let kind = if hung.is_some() {
            "hung"
        } else if st.signal() == Some(Signal::SIGKILL as i32) {
            "killed"
        } else {
            "died"
        };
        let t_fault = inj
            .as_ref()
            .map(|j| j.t_ns)
            .or(hung)
            .unwrap_or(now)
            .min(now);
        let cycle = inj.as_ref().and_then(|j| j.cycle).or_else(|| {
            // The clock went on since the fault unless sim-hardware is the one.
            self.cycle().map(|c| {
                if name == "sim-hardware" {
                    c
                } else {
                    c.saturating_sub((now - t_fault) / 1_000_000)
                }
            })
        });
        let wall_s = self.wall_s(t_fault);
        let w = &mut self.watch[i];
        let budget_spent = w.restarts >= self.cfg.restart_budget;
        if !budget_spent {
            w.restarts += 1;
        }
        let rec = FaultRecord {
            time_s: cycle.map_or(0.0, |c| c as f64 / 1000.0),
            wall_s,
            process: name.to_string(),
            kind: kind.to_string(),
            injected: inj.map(|j| j.text),
            exit: describe(st),
            detected_after_ms: ms(now - t_fault),
            restart: w.restarts,
            ..FaultRecord::default()
        };
        tracing::info!(
            t = self.wall_s(now),
            scenario_s = rec.time_s,
            process = name,
            kind,
            exit = %rec.exit,
            detected_after_ms = rec.detected_after_ms,
            "fault detected"
        );
        self.faults.push(rec);
        self.fault_t_ns.push(t_fault);
        let fault = self.faults.len() - 1;
        self.outages.push(OpenOutage {
            fault,
            t_ns: t_fault,
        });
        if budget_spent {
            let msg = format!(
                "{name} failed again ({kind}, {}) after {} restart(s): its restart budget \
                 (supervisor.restart_budget = {}) is spent; stopping the stack (the winches \
                 brake by themselves)",
                describe(st),
                self.watch[i].restarts,
                self.cfg.restart_budget
            );
            tracing::error!(t = self.wall_s(now), "{msg}");
            return Err(Stop::Failed(msg));
        }
        let n = self.watch[i].restarts;
        let backoff_ms = self
            .cfg
            .backoff_initial_ms
            .saturating_mul(1u64 << (n - 1).min(30))
            .min(self.cfg.backoff_max_ms);
        self.watch[i].phase = Phase::Backoff {
            until_ns: now + backoff_ms * 1_000_000,
            fault,
        };
        tracing::info!(
            t = self.wall_s(now),
            process = name,
            restart = n,
            backoff_ms,
            "restart scheduled"
        );
        Ok(())
    }

    /// Cleans the dead node and starts process `i` again.
    fn restart(&mut self, stack: &mut Stack<'_>, i: usize, fault: usize) -> Result<(), Stop> {
        let name = stack.procs[i].name;
        match remove_dead_nodes(&stack.prefix, Some(name)) {
            Ok(n) => tracing::debug!(process = name, dead_nodes = n, "cleaned"),
            Err(e) => tracing::warn!(process = name, "cleaning its dead node: {e}"),
        }
        let _ = std::fs::remove_file(stack.dir.join(format!("{name}.ready")));
        let mut resume = None;
        if name == "sim-hardware" {
            // The newest state it published.
            self.drain(stack);
            let Some(snap) = self.snapshot else {
                return Err(Stop::Failed(
                    "sim-hardware died before it published its state: cannot resume it".into(),
                ));
            };
            let file = stack.dir.join("sim-hardware.resume.json");
            let text = serde_json::to_string_pretty(&snap).unwrap_or_default() + "\n";
            std::fs::write(&file, text)
                .map_err(|e| Stop::Failed(format!("cannot write {}: {e}", file.display())))?;
            resume = Some(file);
        }
        let p = stack.start(name, resume.as_deref(), true)?;
        let now = monotonic_ns();
        tracing::info!(
            t = self.wall_s(now),
            process = name,
            pid = p.pid,
            epoch = p.epoch,
            resume_after_cycle = resume.as_ref().and(self.cycle()),
            "restarted"
        );
        stack.procs[i] = p;
        stack.write_supervisor_json();
        self.watch[i].phase = Phase::Starting {
            since_ns: now,
            fault,
        };
        Ok(())
    }

    /// One pass over every process: deaths, hangs, back-offs, start-ups.
    /// `Ok(true)`: sim-hardware finished the scenario.
    fn check(&mut self, stack: &mut Stack<'_>) -> Result<bool, Stop> {
        let hang_ns = self.cfg.hang_timeout_ms * 1_000_000;
        for i in 0..stack.procs.len() {
            let now = monotonic_ns();
            match self.watch[i].phase {
                Phase::Running => {
                    if let Some(st) = stack.procs[i].poll() {
                        let p = &stack.procs[i];
                        if p.name == "sim-hardware" && st.code() == Some(0) {
                            return Ok(true);
                        }
                        tracing::warn!(
                            "{} exited during the run ({}): see {}",
                            p.name,
                            describe(st),
                            p.log.display()
                        );
                        self.on_fault(stack, i, st, None)?;
                        continue;
                    }
                    if stack.procs[i].name == RECORDER {
                        continue; // no diag/stats: death detection only
                    }
                    let w = &self.watch[i];
                    let (since, limit) = match w.heartbeat {
                        Some((_, t)) => (t, hang_ns),
                        None => (w.running_since_ns, hang_ns.max(FIRST_HEARTBEAT_GRACE_NS)),
                    };
                    if now.saturating_sub(since) > limit {
                        let p = &mut stack.procs[i];
                        tracing::warn!(
                            "{} hung: no heartbeat for {:.0} ms: SIGKILL",
                            p.name,
                            ms(now - since)
                        );
                        p.signal(Signal::SIGKILL);
                        p.stopped = "SIGKILL (hung)";
                        let st = match p.child.wait() {
                            Ok(st) => st,
                            Err(e) => {
                                return Err(Stop::Failed(format!("cannot reap {}: {e}", p.name)))
                            }
                        };
                        p.status = Some(st);
                        self.on_fault(stack, i, st, Some(since))?;
                    }
                }
                Phase::Backoff { until_ns, fault } => {
                    if now >= until_ns {
                        self.restart(stack, i, fault)?;
                    }
                }
                Phase::Starting { since_ns, fault } => {
                    let p = &mut stack.procs[i];
                    if let Some(st) = p.poll() {
                        tracing::warn!("{} exited while starting ({})", p.name, describe(st));
                        self.on_fault(stack, i, st, None)?;
                        continue;
                    }
                    let ready =
                        std::fs::read_to_string(stack.dir.join(format!("{}.ready", p.name)))
                            .ok()
                            .and_then(|t| t.trim().parse::<u32>().ok());
                    if ready == Some(p.pid) {
                        let t_fault = self.fault_t_ns[fault];
                        self.faults[fault].restarted_after_ms = Some(ms(now - t_fault));
                        tracing::info!(
                            t = self.wall_s(now),
                            process = p.name,
                            restarted_after_ms = ms(now - t_fault),
                            "ready again"
                        );
                        let w = &mut self.watch[i];
                        w.phase = Phase::Running;
                        w.heartbeat = None;
                        w.running_since_ns = now;
                    } else if now - since_ns > READY_TIMEOUT.as_nanos() as u64 {
                        tracing::warn!("{} did not get ready again: SIGKILL", p.name);
                        p.signal(Signal::SIGKILL);
                        let st = p
                            .child
                            .wait()
                            .map_err(|e| Stop::Failed(format!("cannot reap {}: {e}", p.name)))?;
                        p.status = Some(st);
                        self.on_fault(stack, i, st, None)?;
                    }
                }
            }
        }
        Ok(false)
    }

    /// Watches the running stack until sim-hardware finishes the scenario,
    /// the run is interrupted, or a restart budget is spent.
    fn run(&mut self, stack: &mut Stack<'_>) -> Ended {
        let base = Duration::from_secs_f64(self.duration_s) + HW_EXTRA_TIMEOUT;
        let mut last = monotonic_ns();
        loop {
            self.drain(stack);
            self.inject(stack);
            match self.check(stack) {
                Ok(true) => return Ended::Finished,
                Ok(false) => {}
                Err(s) => return Ended::Stopped(s),
            }
            if runtime::shutdown::shutdown_requested() {
                return Ended::Stopped(Stop::Interrupted);
            }
            let now = monotonic_ns();
            if let Some(hw) = stack.index("sim-hardware") {
                if self.watch[hw].phase != Phase::Running {
                    self.hw_down_ns += now - last;
                }
            }
            last = now;
            let limit = base.as_nanos() as u64 + self.hw_down_ns;
            if now - self.t0_ns > limit {
                return Ended::Stopped(Stop::Failed(format!(
                    "sim-hardware did not finish within {:?}: see {}",
                    Duration::from_nanos(limit),
                    stack.dir.join("sim-hardware.log").display()
                )));
            }
            std::thread::sleep(POLL);
        }
    }
}

/// The file of this supervisor in [`RUNS_REGISTRY`].
fn registry_file() -> PathBuf {
    Path::new(RUNS_REGISTRY).join(format!("{}.json", std::process::id()))
}

fn register_run(dir: &Path, prefix: &str) {
    let _ = std::fs::create_dir_all(RUNS_REGISTRY);
    let v = serde_json::json!({ "pid": std::process::id(), "run_dir": dir, "prefix": prefix });
    let _ = std::fs::write(registry_file(), v.to_string() + "\n");
}

/// The run directory of the newest run in [`RUNS_REGISTRY`] whose
/// supervisor is alive.
pub fn newest_registered_run() -> Option<PathBuf> {
    let rd = std::fs::read_dir(RUNS_REGISTRY).ok()?;
    let mut best: Option<(std::time::SystemTime, PathBuf)> = None;
    for e in rd.flatten() {
        let Ok(text) = std::fs::read_to_string(e.path()) else {
            continue;
        };
        let Ok(v) = serde_json::from_str::<serde_json::Value>(&text) else {
            continue;
        };
        let (Some(pid), Some(dir)) = (v["pid"].as_u64(), v["run_dir"].as_str()) else {
            continue;
        };
        if !Path::new(&format!("/proc/{pid}")).exists() {
            continue;
        }
        let t = e
            .metadata()
            .and_then(|m| m.modified())
            .unwrap_or(std::time::UNIX_EPOCH);
        if best.as_ref().is_none_or(|(bt, _)| t > *bt) {
            best = Some((t, PathBuf::from(dir)));
        }
    }
    best.map(|(_, d)| d)
}

/// `stillwater inject`: sends `signal` to process `name` of the stack
/// supervised in `run_dir` (its `supervisor.json`). Returns the pid.
pub fn inject(run_dir: &Path, name: &str, signal: Signal) -> anyhow::Result<u32> {
    let path = run_dir.join("supervisor.json");
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {} (is a stack running there?)", path.display()))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{}", path.display()))?;
    let sup = v["pid"].as_u64().context("supervisor.json has no pid")?;
    anyhow::ensure!(
        Path::new(&format!("/proc/{sup}")).exists(),
        "the supervisor (pid {sup}) of {} is not running",
        run_dir.display()
    );
    let pid = v["children"][name]["pid"]
        .as_u64()
        .with_context(|| format!("{} names no process {name:?}", path.display()))?
        as u32;
    // Only a child of that supervisor (its parent pid), never a stranger
    // that reused the pid.
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .with_context(|| format!("{name} (pid {pid}) is not running"))?;
    let ppid: Option<u64> = stat
        .rsplit_once(')')
        .and_then(|(_, rest)| rest.split_whitespace().nth(1))
        .and_then(|x| x.parse().ok());
    anyhow::ensure!(
        ppid == Some(sup),
        "pid {pid} is not a child of the supervisor {sup} any more"
    );
    kill(Pid::from_raw(pid as i32), signal)
        .with_context(|| format!("kill({pid}, {signal}) failed"))?;
    Ok(pid)
}

/// Lines of a log that carry a warning or an error (ANSI colours removed).
pub fn warning_lines(text: &str) -> Vec<String> {
    text.lines()
        .map(strip_ansi)
        .filter(|l| l.contains("WARN") || l.contains("ERROR") || l.contains("error:"))
        .collect()
}

fn strip_ansi(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    let mut it = s.chars().peekable();
    while let Some(c) = it.next() {
        if c == '\x1b' {
            if it.peek() == Some(&'[') {
                it.next();
                for d in it.by_ref() {
                    if d.is_ascii_alphabetic() {
                        break;
                    }
                }
            }
            continue;
        }
        out.push(c);
    }
    out
}

/// Runs the stack of `cfg` (already validated) into `opts.out`.
///
/// Errors are returned only for what happens before any process starts
/// (the run directory, missing binaries); once processes run, every
/// failure ends in a report with a non-zero [`RunOutcome::exit_code`].
pub fn run(cfg: &LaunchConfig, opts: &RunOpts) -> anyhow::Result<RunOutcome> {
    let dir = opts.out.as_path();
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    clear_run_files(dir)?;
    let launch = dir.join("launch.toml");
    std::fs::write(&launch, toml::to_string(cfg)?)
        .with_context(|| format!("cannot write {}", launch.display()))?;
    // The processes read it back: make its path absolute.
    let launch = std::fs::canonicalize(&launch)?;
    let dir_abs = std::fs::canonicalize(dir)?;
    let bins = match &opts.bin_dir {
        Some(d) => d.clone(),
        None => bin_dir()?,
    };
    for name in report::all_processes() {
        let b = bins.join(binary_name(name));
        if !b.is_file() {
            anyhow::bail!(
                "{} is missing (build it with `cargo build --release --workspace --bins`, \
                 or set {BIN_DIR_ENV})",
                b.display()
            );
        }
    }

    let plan = faults::plan(&cfg.faults, 0, cfg.run.duration_s)
        .map_err(|e| anyhow::anyhow!("fault plan refused: {e}"))?;

    let prefix = new_prefix();
    let cleaned = cleanup_orphaned_prefixes(&prefix);
    if !cleaned.is_empty() {
        tracing::info!(
            ?cleaned,
            "removed leftovers of earlier runs whose supervisor is dead"
        );
    }
    if let Err(e) = remove_run_leftovers(&prefix) {
        tracing::warn!("cleaning the fresh prefix {prefix}: {e}");
    }
    runtime::shutdown::install();
    let t0_ns = monotonic_ns();

    let mut stack = Stack {
        dir: &dir_abs,
        bins,
        prefix: prefix.clone(),
        launch,
        procs: Vec::new(),
        starts: 0,
    };
    let mut warnings: Vec<String> = Vec::new();
    let mut stop: Option<Stop> = None;
    // The supervisor's own ports (heartbeats, plant state, winch commands);
    // created before the children so that every service has them from the
    // start. Without them there is no hang detection and no resume.
    let ipc = match Ipc::new(&prefix) {
        Ok(i) => Some(i),
        Err(e) => {
            warnings.push(format!(
                "the supervisor cannot subscribe to diag/stats: no hang detection: {e}"
            ));
            None
        }
    };
    register_run(&dir_abs, &prefix);
    let mut sup = Supervisor {
        cfg: &cfg.supervisor,
        duration_s: cfg.run.duration_s,
        ipc,
        watch: Vec::new(),
        plan,
        next_planned: 0,
        injections: Vec::new(),
        conts: Vec::new(),
        faults: Vec::new(),
        fault_t_ns: Vec::new(),
        outages: Vec::new(),
        last_cmd_stamp: None,
        snapshot: None,
        t0_ns,
        hw_down_ns: 0,
    };
    for name in [RECORDER, "sensor", "estimator", "controller", "allocator"] {
        if let Err(s) = stack.spawn(name).and_then(|()| stack.wait_ready()) {
            stop = Some(s);
            break;
        }
    }
    if stop.is_none() {
        if let Err(s) = stack.spawn("sim-hardware") {
            stop = Some(s);
        }
    }
    if stop.is_none() {
        let now = monotonic_ns();
        sup.watch = stack
            .procs
            .iter()
            .map(|_| Watch {
                phase: Phase::Running,
                restarts: 0,
                heartbeat: None,
                running_since_ns: now,
            })
            .collect();
        sup.t0_ns = now;
        if let Ended::Stopped(s) = sup.run(&mut stack) {
            stop = Some(s);
        }
    }
    let mut exit_code = 0;
    match &stop {
        None => stack.stop_all(true),
        Some(Stop::Interrupted) => {
            eprintln!("stillwater: interrupted: stopping the processes");
            warnings.push("run interrupted (SIGINT/SIGTERM to the supervisor)".into());
            exit_code = 130;
            stack.stop_all(false);
        }
        Some(Stop::Failed(msg)) => {
            eprintln!("stillwater: {msg}");
            warnings.push(msg.clone());
            exit_code = 1;
            stack.stop_all(false);
        }
    }

    let mut exits = BTreeMap::new();
    let mut log_warnings = Vec::new();
    for p in &stack.procs {
        exits.insert(p.name.to_string(), p.exit());
        if let Ok(text) = std::fs::read_to_string(&p.log) {
            for l in warning_lines(&text) {
                log_warnings.push(format!("[{}] {l}", p.name));
            }
        }
    }
    for name in report::all_processes() {
        exits
            .entry(name.to_string())
            .or_insert_with(|| ProcessExit {
                pid: 0,
                exit: "not started".into(),
                code: None,
                signal: None,
                stopped: "not started".into(),
            });
    }
    if exit_code == 0 && exits.values().any(|e| !e.ok()) {
        exit_code = 1;
    }

    // The supervisor's own node last: then every node is gone.
    sup.drain(&stack);
    sup.ipc = None;
    let _ = std::fs::remove_file(registry_file());
    // (A fault with no command after it at all keeps `outage_ms: null`.)
    let mut fault_records = std::mem::take(&mut sup.faults);
    let restarts: BTreeMap<String, u32> = report::all_processes()
        .iter()
        .map(|n| {
            let r = stack
                .index(n)
                .and_then(|i| sup.watch.get(i))
                .map_or(0, |w| w.restarts);
            (n.to_string(), r)
        })
        .collect();

    // The run's iceoryx2 resources: every node is gone now.
    match remove_run_leftovers(&prefix) {
        Ok(l) => tracing::debug!(?l, "removed the run's iceoryx2 leftovers"),
        Err(e) => warnings.push(format!("cleanup of the iceoryx2 prefix {prefix}: {e}")),
    }
    let left = shm_files_with_prefix(&prefix);
    if !left.is_empty() {
        warnings.push(format!(
            "/dev/shm still holds {} file(s) of prefix {prefix}: {}",
            left.len(),
            left.join(", ")
        ));
    }

    let mut report = report::collect(dir, cfg, &prefix, &exits, warnings);
    report.restarts = restarts;
    if !fault_records.is_empty() {
        if let Ok(rows) = recorder::trace::read_trace(&dir.join("trace.csv")) {
            report.fault_steady_bound_deg =
                Some(launch_report::faults::analyse(&rows, &mut fault_records));
        }
    }
    report.faults = fault_records;
    report::write(dir, &report)?;
    let plots = if opts.plots {
        let title = format!(
            "run {} / {}",
            cfg.reference.scenario.name(),
            cfg.controller.kind.name()
        );
        let (files, w) = report::render_plots(dir, &title);
        for line in w {
            tracing::warn!("{line}");
        }
        files
    } else {
        Vec::new()
    };
    Ok(RunOutcome {
        report,
        exit_code,
        log_warnings,
        plots,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prefixes_are_short_unique_and_parse_back() {
        let a = new_prefix();
        std::thread::sleep(Duration::from_millis(1));
        let b = new_prefix();
        assert_ne!(a, b);
        assert!(a.len() <= 24, "{a}");
        let (p, pid) = parse_prefix(&format!("{a}iox2_abc.global_mgmt")).expect("parses");
        assert_eq!(p, a);
        assert_eq!(pid, std::process::id());
        assert_eq!(parse_prefix("sw_notours"), None);
        assert_eq!(parse_prefix("swx12_ab_"), None);
        assert_eq!(parse_prefix("sw12_zz_"), None);
        assert_eq!(parse_prefix("iox2_12_ab_"), None);
    }

    #[test]
    fn a_live_supervisors_prefix_is_never_cleaned() {
        // Our own pid is alive: a prefix naming it is skipped even if it is
        // not `own`.
        let mine = format!("{PREFIX_STEM}{}_beef_", std::process::id());
        let fake = format!("/dev/shm/{mine}test.global_mgmt");
        if std::fs::write(&fake, b"x").is_ok() {
            let cleaned = cleanup_orphaned_prefixes("other_");
            assert!(!cleaned.contains(&mine));
            assert!(Path::new(&fake).exists());
            let _ = std::fs::remove_file(&fake);
        }
    }

    #[test]
    fn warnings_are_found_in_logs_without_colours() {
        let log = "\x1b[2m2026\x1b[0m \x1b[33m WARN\x1b[0m proc: REAL-TIME SETTING NOT APPLIED\n\
                   2026 INFO ready\nstillwater-sensor: error: boom\n";
        let w = warning_lines(log);
        assert_eq!(w.len(), 2, "{w:?}");
        assert!(w[0].starts_with("2026  WARN proc"), "{:?}", w[0]);
    }

    #[test]
    fn stale_run_files_are_cleared_and_others_kept() {
        let d = std::env::temp_dir().join(format!("sw-sup-test-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        for f in [
            "sensor.ready",
            "sim-hardware.e2e_latency.hgrm",
            "recorder.counters.json",
            "trace.csv",
            "notes.txt",
            "sensorX.ready",
        ] {
            std::fs::write(d.join(f), b"x").unwrap();
        }
        clear_run_files(&d).unwrap();
        let mut left: Vec<String> = std::fs::read_dir(&d)
            .unwrap()
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .collect();
        left.sort();
        assert_eq!(left, vec!["notes.txt", "sensorX.ready"]);
        let _ = std::fs::remove_dir_all(&d);
    }
}
