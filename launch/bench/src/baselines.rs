//! The three baselines of the benchmark, run with `stillwater-raw-hop` as
//! children of the supervisor's kind ([`Proc`]): the timer wake-up floor,
//! the chain floor (the stack's hops by futex, [`crate::futex`]) and the
//! raw iceoryx2 chain of the stack's hops.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use launch_config::LaunchConfig;
use launch_supervisor as supervisor;
use launch_supervisor::children::{Proc, Stop};
use nix::sys::signal::Signal;
use shared_types::topology::{self, ProcessSettings};

/// The baseline binary.
pub const RAW_HOP_BIN: &str = "stillwater-raw-hop";
fn raw_args(s: &ProcessSettings) -> Vec<String> {
    let mut v = Vec::new();
    if s.realtime {
        v.push(format!("--priority={}", s.priority));
    }
    if !s.cpus.is_empty() {
        let c: Vec<String> = s.cpus.iter().map(|c| c.to_string()).collect();
        v.push(format!("--cpus={}", c.join(",")));
    }
    if s.mlockall {
        v.push("--mlockall".into());
    }
    if s.keep_awake {
        v.push("--keep-awake".into());
    }
    v
}

/// Starts `stillwater-raw-hop` as `role`, its output in `DIR/raw-ROLE.log`
/// (the supervisor's own child handling).
fn spawn_raw(
    bin: &Path,
    dir: &Path,
    role: &'static str,
    prefix: &str,
    extra: &[String],
) -> anyhow::Result<Proc> {
    let mut cmd = Command::new(bin);
    cmd.arg("--role")
        .arg(role)
        .arg("--run-dir")
        .arg(dir)
        .arg("--prefix")
        .arg(prefix)
        .args(extra);
    let log = dir.join(format!("raw-{role}.log"));
    Proc::spawn(role, cmd, &log, false, 0).map_err(anyhow::Error::msg)
}

/// Waits for `p` to exit by itself within `timeout`; stops it (and
/// returns false) past that or on Ctrl-C. True if it exited with 0.
fn wait_exit(p: &mut Proc, timeout: Duration) -> bool {
    let t0 = Instant::now();
    loop {
        if let Some(st) = p.poll() {
            return st.success();
        }
        if t0.elapsed() > timeout || runtime::shutdown::shutdown_requested() {
            p.stop();
            return false;
        }
        std::thread::sleep(supervisor::POLL);
    }
}

fn stop_to_error(s: Stop) -> anyhow::Error {
    match s {
        Stop::Interrupted => anyhow::anyhow!("interrupted"),
        Stop::Failed(m) => anyhow::anyhow!(m),
    }
}

/// The scheduling floor.
pub fn run_floor(bin: &Path, dir: &Path, cfg: &LaunchConfig, cycles: u64) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir)?;
    let mut extra = raw_args(cfg.processes.hardware());
    extra.push(format!("--cycles={cycles}"));
    run_raw_to_end(bin, dir, "floor", "swfloor_", &extra, cycles)
}

/// Spawns `stillwater-raw-hop` as `role` and waits for it to finish its
/// `cycles` by itself (30 s of grace); a failure names its log.
fn run_raw_to_end(
    bin: &Path,
    dir: &Path,
    role: &'static str,
    prefix: &str,
    extra: &[String],
    cycles: u64,
) -> anyhow::Result<()> {
    let mut c = spawn_raw(bin, dir, role, prefix, extra)?;
    let ok = wait_exit(
        &mut c,
        Duration::from_millis(cycles) + Duration::from_secs(30),
    );
    anyhow::ensure!(
        ok,
        "the raw {role} run failed: see {}/raw-{role}.log",
        dir.display()
    );
    Ok(())
}

/// The chain floor: the stack's five processes (placement, priorities)
/// passing each cycle on by futex; returns warnings.
pub fn run_futex_chain(
    bin: &Path,
    dir: &Path,
    cfg: &LaunchConfig,
    cycles: u64,
) -> anyhow::Result<Vec<String>> {
    std::fs::create_dir_all(dir)?;
    let prefix = supervisor::new_prefix();
    let file = std::path::PathBuf::from(format!("/dev/shm/{prefix}futex-chain"));
    crate::futex::create(&file)?;
    let file_arg = format!("--futex-file={}", file.display());
    let roles = |i: usize| FUTEX_RELAYS[i];
    let result = run_chain(
        bin,
        dir,
        cfg,
        cycles,
        &prefix,
        roles,
        "futex-clock",
        &[file_arg],
    );
    let mut warnings = Vec::new();
    if let Err(e) = std::fs::remove_file(&file) {
        warnings.push(format!(
            "chain floor: cannot remove {}: {e}",
            file.display()
        ));
    }
    result.map(|()| warnings)
}

/// A chain of `stillwater-raw-hop` processes: the relay `role(i)` for the
/// `i`th stage of the control path (with that stage's RT settings), each
/// ready before the next, then `clock` (the hardware's settings) for
/// `cycles`; the relays stopped after. `extra` goes to every process.
#[allow(clippy::too_many_arguments)]
fn run_chain(
    bin: &Path,
    dir: &Path,
    cfg: &LaunchConfig,
    cycles: u64,
    prefix: &str,
    role: impl Fn(usize) -> &'static str,
    clock: &'static str,
    extra: &[String],
) -> anyhow::Result<()> {
    let mut relays: Vec<Proc> = Vec::new();
    let mut result = Ok(());
    let stages = topology::control_path().filter(|p| p.role == topology::Role::Stage);
    for (i, name) in stages.map(|p| p.name).enumerate() {
        let s = cfg.processes.get(name).cloned().unwrap_or_default();
        let r = role(i);
        let mut args = raw_args(&s);
        if s.warm_lead_us > 0 {
            // An iceoryx2 relay loans its next sample in the slack as the
            // stage does in its warm-up (a futex relay has nothing to loan).
            args.push(format!("--loan-lead-us={}", s.warm_lead_us));
        }
        args.extend_from_slice(extra);
        match spawn_raw(bin, dir, r, prefix, &args) {
            Ok(mut c) => {
                let ready = c
                    .wait_file(
                        &dir.join(format!("raw-{r}.ready")),
                        supervisor::READY_TIMEOUT,
                    )
                    .map_err(stop_to_error);
                relays.push(c);
                if let Err(e) = ready {
                    result = Err(e);
                    break;
                }
            }
            Err(e) => {
                result = Err(e);
                break;
            }
        }
    }
    if result.is_ok() {
        let hw = cfg.processes.hardware();
        let mut args = raw_args(hw);
        args.push(format!("--cycles={cycles}"));
        args.push(format!("--deadline-us={}", hw.deadline_us));
        args.extend_from_slice(extra);
        result = run_raw_to_end(bin, dir, clock, prefix, &args, cycles);
    }
    std::thread::sleep(supervisor::DRAIN_GRACE);
    for c in &relays {
        c.signal(Signal::SIGTERM);
    }
    for c in relays.iter_mut() {
        c.stop();
    }
    result
}

/// The chain floor's stages, in the order of the control path.
const FUTEX_RELAYS: [&str; 4] = [
    "futex-sensor",
    "futex-estimator",
    "futex-controller",
    "futex-allocator",
];

/// The raw chain; returns warnings.
pub fn run_raw_chain(
    bin: &Path,
    dir: &Path,
    cfg: &LaunchConfig,
    cycles: u64,
) -> anyhow::Result<Vec<String>> {
    std::fs::create_dir_all(dir)?;
    let prefix = supervisor::new_prefix();
    let mut warnings = Vec::new();
    let stages: Vec<&'static str> = topology::control_path()
        .filter(|p| p.role == topology::Role::Stage)
        .map(|p| p.name)
        .collect();
    let result = run_chain(bin, dir, cfg, cycles, &prefix, |i| stages[i], "clock", &[]);
    match runtime::ipc::remove_run_leftovers(&prefix) {
        Ok(_) => {}
        Err(e) => warnings.push(format!("raw chain cleanup of {prefix}: {e}")),
    }
    result.map(|()| warnings)
}
