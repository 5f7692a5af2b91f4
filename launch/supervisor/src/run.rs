//! `stillwater run`, phase by phase: prepare the run directory and find the
//! binaries, a fresh prefix, start the children in the topology table's
//! start order, supervise them until the hardware ends the scenario, stop
//! them, clean the prefix, and merge what they left into `report.json`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Context;
use launch_config::faults::{self, PlannedFault};
use launch_config::LaunchConfig;
use launch_report::faults::FaultRecord;
use launch_report::report::{self, ProcessExit, Report};
use runtime::ipc::remove_run_leftovers;
use shared_types::topology::{self, Role};

use crate::children::{Stack, Stop};
use crate::logs::warning_lines;
use crate::registry;
use crate::shm::{cleanup_orphaned_prefixes, new_prefix, shm_files_with_prefix};
use crate::watchdog::{Ended, Ipc, Supervisor};

/// The environment variable naming the directory of the process binaries.
pub const BIN_DIR_ENV: &str = "STILLWATER_BIN_DIR";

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

/// Files of an earlier run in `dir` that would be mistaken for this run's.
fn clear_run_files(dir: &Path) -> anyhow::Result<()> {
    let names = report::all_processes();
    for e in std::fs::read_dir(dir)?.flatten() {
        let n = e.file_name().to_string_lossy().into_owned();
        let stale = n == "trace.csv"
            || recorder::rotate::segment_index(&n).is_some()
            || recorder::recording::write::is_recording_file(&n)
            || n == "supervisor.log"
            || n == "operator.jsonl"
            || n == "intervals.jsonl"
            || n == "report.json"
            || n == "supervisor.json"
            || n == "sim-hardware.resume.json"
            || n == "controller.resume.json"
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

/// Runs the stack of `cfg` (already validated) into `opts.out`.
///
/// Errors are returned only for what happens before any process starts
/// (the run directory, missing binaries); once processes run, every
/// failure ends in a report with a non-zero [`RunOutcome::exit_code`].
pub fn run(cfg: &LaunchConfig, opts: &RunOpts) -> anyhow::Result<RunOutcome> {
    let dir = opts.out.as_path();
    let prep = prepare(cfg, opts, dir)?;
    if let Err(e) = crate::logfile::set(Some(&prep.dir_abs.join("supervisor.log"))) {
        tracing::warn!("no supervisor.log (its lines are not in the recording): {e}");
    }
    let prefix = fresh_prefix();
    runtime::shutdown::install();

    let mut stack = Stack::new(&prep.dir_abs, prep.binaries, prefix.clone(), prep.launch);
    let mut warnings: Vec<String> = Vec::new();
    // The supervisor's own ports (heartbeats, plant state, winch commands);
    // created before the children so that every service has them from the
    // start. Without them there is no hang detection and no resume.
    let ipc = match Ipc::new(&prefix, &cfg.supervisor) {
        Ok(i) => Some(i),
        Err(e) => {
            warnings.push(format!(
                "the supervisor cannot subscribe to diag/stats: no hang detection: {e}"
            ));
            None
        }
    };
    registry::register_run(&prep.dir_abs, &prefix);
    let duration = (!cfg.run.until_stopped).then_some(cfg.run.duration_s);
    let mut sup = Supervisor::new(&cfg.supervisor, duration, ipc, prep.plan);
    sup.intervals = Some(crate::intervals::Intervals::new(
        &prep.dir_abs,
        cfg.run.stats_interval_s,
        runtime::clock::monotonic_ns(),
    ));
    let stop = start_and_supervise(&mut stack, &mut sup);
    let mut exit_code = stop_stack(
        &mut stack,
        stop.as_ref(),
        cfg.run.until_stopped,
        &mut warnings,
    );
    let _ = crate::logfile::set(None);
    let (exits, log_warnings) = exits_and_log_warnings(&stack);
    if exit_code == 0 && exits.values().any(|e| !e.ok()) {
        exit_code = 1;
    }

    // The supervisor's own node last: then every node is gone.
    sup.drain(&stack);
    if let Some(iv) = sup.intervals.as_mut() {
        iv.finish(runtime::clock::monotonic_ns());
    }
    sup.ipc = None;
    let _ = std::fs::remove_file(registry::registry_file());
    // (A fault with no command after it at all keeps `outage_ms: null`.)
    let fault_records = std::mem::take(&mut sup.faults);
    let restarts: BTreeMap<String, u32> = report::processes_run(&cfg.redundancy)
        .iter()
        .map(|n| (n.to_string(), sup.restarts_of(&stack, n)))
        .collect();
    remove_prefix(&prefix, &mut warnings);

    let mut report = report::collect(dir, cfg, &prefix, &exits, warnings);
    report.restarts = restarts;
    add_fault_figures(&mut report, dir, fault_records);
    report::write(dir, &report)?;
    let plots = if opts.plots {
        plots(cfg, dir)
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

/// What a run needs before anything starts.
struct Prepared {
    dir_abs: PathBuf,
    launch: PathBuf,
    binaries: BTreeMap<&'static str, PathBuf>,
    plan: Vec<PlannedFault>,
}

/// The run directory with its effective `launch.toml`, every binary found,
/// the fault plan checked.
fn prepare(cfg: &LaunchConfig, opts: &RunOpts, dir: &Path) -> anyhow::Result<Prepared> {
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
    let binaries = binaries(cfg, &bins)?;
    let plan = faults::plan(&cfg.faults, 0, cfg.run.duration_s)
        .map_err(|e| anyhow::anyhow!("fault plan refused: {e}"))?;
    Ok(Prepared {
        dir_abs,
        launch,
        binaries,
        plan,
    })
}

/// The binary of every process: `[processes.NAME] binary` (a file name in
/// `bins`, or a path), else `stillwater-NAME` in `bins`; each must exist.
pub fn binaries(
    cfg: &LaunchConfig,
    bins: &Path,
) -> anyhow::Result<BTreeMap<&'static str, PathBuf>> {
    let mut out = BTreeMap::new();
    for (spec, settings) in cfg.processes.iter() {
        if !cfg.redundancy.runs(spec) {
            continue;
        }
        let b = match settings.binary.as_str() {
            "" => bins.join(spec.binary()),
            s if s.contains('/') => PathBuf::from(s),
            s => bins.join(s),
        };
        if !b.is_file() {
            anyhow::bail!(
                "{} ({}) is missing (build it with `cargo build --release --workspace --bins`, \
                 or set {BIN_DIR_ENV})",
                b.display(),
                spec.name
            );
        }
        out.insert(spec.name, b);
    }
    Ok(out)
}

/// A fresh prefix for this run; leftovers of dead supervisors' runs and of
/// the fresh prefix itself are removed first.
fn fresh_prefix() -> String {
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
    prefix
}

/// Starts the processes in the topology table's start order, each waited
/// for until it is ready (the hardware last, not waited for: it starts the
/// clock), then supervises them. `None`: the scenario ran to its end.
fn start_and_supervise(stack: &mut Stack<'_>, sup: &mut Supervisor<'_>) -> Option<Stop> {
    for spec in topology::start_order() {
        if !stack.runs(spec) {
            continue;
        }
        let started = stack.spawn(spec.name);
        let ready = match spec.role {
            Role::Hardware => started,
            _ => started.and_then(|()| stack.wait_ready()),
        };
        if let Err(s) = ready {
            return Some(s);
        }
    }
    sup.watch_all(stack);
    match sup.run(stack) {
        Ended::Stopped(s) => Some(s),
        Ended::Finished => None,
    }
}

/// Stops every process (after the drain grace if the run ended well);
/// returns the exit code the run has so far. A run `until_stopped` ends
/// well on SIGTERM/SIGINT.
fn stop_stack(
    stack: &mut Stack<'_>,
    stop: Option<&Stop>,
    until_stopped: bool,
    warnings: &mut Vec<String>,
) -> i32 {
    match stop {
        None => {
            stack.stop_all(true);
            0
        }
        Some(Stop::Interrupted) if until_stopped => {
            eprintln!("stillwater: stop requested: braking the winches and stopping the stack");
            tracing::info!("stop requested (SIGTERM/SIGINT): the end of a run until stopped");
            stack.stop_all(true);
            0
        }
        Some(Stop::Interrupted) => {
            eprintln!("stillwater: interrupted: stopping the processes");
            warnings.push("run interrupted (SIGINT/SIGTERM to the supervisor)".into());
            stack.stop_all(false);
            130
        }
        Some(Stop::Failed(msg)) => {
            eprintln!("stillwater: {msg}");
            warnings.push(msg.clone());
            stack.stop_all(false);
            1
        }
    }
}

/// Every process's exit ("not started" for those that never were) and
/// the warning lines of their logs.
fn exits_and_log_warnings(stack: &Stack<'_>) -> (BTreeMap<String, ProcessExit>, Vec<String>) {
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
    for &name in stack.binaries.keys() {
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
    (exits, log_warnings)
}

/// Removes the run's iceoryx2 resources (every node is gone) and checks
/// that `/dev/shm` holds nothing of the prefix any more.
fn remove_prefix(prefix: &str, warnings: &mut Vec<String>) {
    match remove_run_leftovers(prefix) {
        Ok(l) => tracing::debug!(?l, "removed the run's iceoryx2 leftovers"),
        Err(e) => warnings.push(format!("cleanup of the iceoryx2 prefix {prefix}: {e}")),
    }
    let left = shm_files_with_prefix(prefix);
    if !left.is_empty() {
        warnings.push(format!(
            "/dev/shm still holds {} file(s) of prefix {prefix}: {}",
            left.len(),
            left.join(", ")
        ));
    }
}

/// The faults' failovers (from the drives' events), peak and recovery
/// figures (from the trace), into the report.
fn add_fault_figures(report: &mut Report, dir: &Path, mut faults: Vec<FaultRecord>) {
    launch_report::faults::attach_failovers(&report.redundancy, &mut faults);
    if !faults.is_empty() {
        // the whole run's rows: a fault may lie before the newest file
        if let Ok(l) = launch_report::rows::load(dir, false) {
            report.fault_steady_bound_deg =
                Some(launch_report::faults::analyse(&l.rows, &mut faults));
        }
    }
    report.faults = faults;
}

/// The run's SVG plots.
fn plots(cfg: &LaunchConfig, dir: &Path) -> Vec<PathBuf> {
    let title = format!(
        "run {} / {}",
        cfg.reference.scenario.name(),
        cfg.controller.kind.name()
    );
    let (files, w) = report::render_plots(dir, &title, cfg.run.until_stopped);
    for line in w {
        tracing::warn!("{line}");
    }
    files
}

#[cfg(test)]
mod tests {
    use super::*;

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

    #[test]
    fn a_process_binary_of_the_launch_file_is_used_and_must_exist() {
        let d = std::env::temp_dir().join(format!("sw-sup-bins-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let mut cfg = LaunchConfig::default();
        for spec in topology::PROCESSES {
            std::fs::write(d.join(spec.binary()), b"x").unwrap();
        }
        let b = binaries(&cfg, &d).unwrap();
        assert_eq!(b["sim-hardware"], d.join("stillwater-sim-hardware"));
        cfg.processes.get_mut("sim-hardware").unwrap().binary = "acme-drives".into();
        let e = binaries(&cfg, &d).unwrap_err().to_string();
        assert!(
            e.contains("acme-drives") && e.contains("sim-hardware"),
            "{e}"
        );
        std::fs::write(d.join("acme-drives"), b"x").unwrap();
        assert_eq!(
            binaries(&cfg, &d).unwrap()["sim-hardware"],
            d.join("acme-drives")
        );
        let _ = std::fs::remove_dir_all(&d);
    }
}
