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
use std::fs::File;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::Context;
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use runtime::ipc::{remove_run_leftovers, IpcError, PREFIX_ENV};
use runtime::parent::SUPERVISOR_PID_ENV;
use runtime::process::binary_name;

use crate::config::LaunchConfig;
use crate::report::{self, ProcessExit, Report, RECORDER};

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
    reported_early_exit: bool,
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
}

impl Stack<'_> {
    fn spawn(&mut self, name: &'static str) -> Result<(), Stop> {
        let bin = self.bins.join(binary_name(name));
        let log = self.dir.join(format!("{name}.log"));
        let out = File::create(&log)
            .map_err(|e| Stop::Failed(format!("cannot create {}: {e}", log.display())))?;
        let err = out
            .try_clone()
            .map_err(|e| Stop::Failed(format!("cannot open {}: {e}", log.display())))?;
        let epoch = runtime::ipc::new_epoch()
            .wrapping_add(self.procs.len() as u32)
            .max(1);
        let child = Command::new(&bin)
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
        tracing::debug!(name, pid, "started");
        self.procs.push(Proc {
            name,
            child,
            pid,
            log,
            status: None,
            stopped: "by itself",
            reported_early_exit: false,
        });
        Ok(())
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

    /// Waits for sim-hardware (the last process) to end by itself.
    fn wait_hardware(&mut self, timeout: Duration) -> Result<(), Stop> {
        let t0 = Instant::now();
        loop {
            let (hw, others) = self.procs.split_last_mut().expect("sim-hardware started");
            if hw.poll().is_some() {
                return Ok(());
            }
            for p in others.iter_mut() {
                if let Some(st) = p.poll() {
                    if !p.reported_early_exit {
                        p.reported_early_exit = true;
                        tracing::warn!(
                            "{} exited during the run ({}): see {}",
                            p.name,
                            describe(st),
                            p.log.display()
                        );
                    }
                }
            }
            if runtime::shutdown::shutdown_requested() {
                return Err(Stop::Interrupted);
            }
            if t0.elapsed() >= timeout {
                return Err(Stop::Failed(format!(
                    "sim-hardware did not finish within {timeout:?}: see {}",
                    hw.log.display()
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

    let mut stack = Stack {
        dir: &dir_abs,
        bins,
        prefix: prefix.clone(),
        launch,
        procs: Vec::new(),
    };
    let mut warnings: Vec<String> = Vec::new();
    let mut stop: Option<Stop> = None;
    for name in [RECORDER, "sensor", "estimator", "controller", "allocator"] {
        if let Err(s) = stack.spawn(name).and_then(|()| stack.wait_ready()) {
            stop = Some(s);
            break;
        }
    }
    if stop.is_none() {
        let timeout = Duration::from_secs_f64(cfg.run.duration_s) + HW_EXTRA_TIMEOUT;
        if let Err(s) = stack
            .spawn("sim-hardware")
            .and_then(|()| stack.wait_hardware(timeout))
        {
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

    let report = report::collect(dir, cfg, &prefix, &exits, warnings);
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
