//! `stillwater bench`: the latency benchmark of the real-time stack against
//! its two floors, on the same machine with the same placement and
//! priorities, one after the other (never at the same time):
//!
//! 1. the scheduling floor: `stillwater-raw-hop --role floor`, an
//!    absolute-deadline 1 kHz sleeper with sim-hardware's priority and CPUs
//!    (what cyclictest measures): `wakeup_floor_us`;
//! 2. the raw iceoryx2 chain: `stillwater-raw-hop` as clock and four
//!    relays, the stack's hops, services and sample types, doing no work:
//!    `raw_chain_latency_us`;
//! 3. the stack itself, through [`supervisor::run`] for `cycles` ms with
//!    control running: `e2e_latency_us`, `tick_jitter_us`, deadline misses;
//!    meanwhile every 100 ms the bench samples each process's
//!    `/proc/PID/status` (VmRSS, VmHWM) and the run's `/dev/shm` files.
//!
//! `DIR/bench.json` holds it all, plus the RT settings in effect, machine
//! facts, memory, allocations after warm-up and the per-stage histograms;
//! `DIR/bench-percentiles.svg` plots the three distributions. The runs
//! themselves are kept in `DIR/floor`, `DIR/raw`, `DIR/stack`.

use std::collections::BTreeMap;
use std::fs::File;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime};

use anyhow::Context;
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use runtime::rt::RtReport;
use runtime::timing::Summary;
use serde::Serialize;
use shared_types::topology::{self, ProcessSettings};

use launch_config::LaunchConfig;
use launch_report::{plots, report};
use launch_supervisor as supervisor;

/// The baseline binary.
pub const RAW_HOP_BIN: &str = "stillwater-raw-hop";
/// Memory sampling interval.
pub const SAMPLE_EVERY: Duration = Duration::from_millis(100);

/// Where the five processes run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Placement {
    /// All five on the last CPU.
    SameCore,
    /// sim-hardware and sensor on CPU 0, the rest on CPU 1.
    Spread,
    /// The launch file's own `[processes.*].cpus`.
    Auto,
}

impl Placement {
    /// The CLI name.
    pub fn name(self) -> &'static str {
        match self {
            Placement::SameCore => "same-core",
            Placement::Spread => "spread",
            Placement::Auto => "auto",
        }
    }
}

/// Options of one benchmark.
#[derive(Debug, Clone)]
pub struct BenchOpts {
    /// 1 ms cycles of each of the three runs.
    pub cycles: u64,
    /// Where the processes run.
    pub placement: Placement,
    /// SCHED_OTHER and no mlockall for all five (and the baselines).
    pub no_rt: bool,
    /// Output directory (created).
    pub out: PathBuf,
    /// Where the binaries are; `None`: [`supervisor::bin_dir`].
    pub bin_dir: Option<PathBuf>,
}

fn settings_mut<'a>(cfg: &'a mut LaunchConfig, name: &str) -> &'a mut ProcessSettings {
    cfg.processes
        .get_mut(name)
        .expect("a process of the topology table")
}

/// Applies `placement` to the five processes' `cpus` for a machine of
/// `n_cpus` CPUs (the recorder keeps its own).
pub fn apply_placement(cfg: &mut LaunchConfig, placement: Placement, n_cpus: usize) {
    let last = n_cpus.saturating_sub(1);
    for name in topology::control_path().map(|p| p.name) {
        let cpus = match placement {
            Placement::Auto => continue,
            Placement::SameCore => vec![last],
            Placement::Spread => match name {
                "sim-hardware" | "sensor" => vec![0],
                _ => vec![1.min(last)],
            },
        };
        settings_mut(cfg, name).cpus = cpus;
    }
}

/// SCHED_OTHER and no mlockall for the five processes.
pub fn apply_no_rt(cfg: &mut LaunchConfig) {
    for name in topology::control_path().map(|p| p.name) {
        let s = settings_mut(cfg, name);
        s.realtime = false;
        s.mlockall = false;
    }
}

/// Facts of this machine.
#[derive(Debug, Clone, Serialize)]
pub struct Machine {
    /// `model name` of /proc/cpuinfo.
    pub cpu_model: String,
    /// CPUs configured.
    pub cores: usize,
    /// `uname -r` (/proc/sys/kernel/osrelease).
    pub kernel: String,
    /// `uname -v` (/proc/sys/kernel/version).
    pub kernel_version: String,
    /// PREEMPT_RT, PREEMPT_DYNAMIC, PREEMPT, or "none/voluntary".
    pub preemption: String,
    /// /sys/kernel/debug/sched/preempt, if readable (the active mode in brackets).
    pub preempt_mode: Option<String>,
    /// /sys/devices/system/cpu/isolated, if any.
    pub isolated_cpus: Option<String>,
}

fn read_trim(path: &str) -> Option<String> {
    std::fs::read_to_string(path)
        .ok()
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
}

/// Reads [`Machine`].
pub fn machine() -> Machine {
    let cpu_model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_string())
        })
        .unwrap_or_else(|| "unknown".into());
    let kernel = read_trim("/proc/sys/kernel/osrelease").unwrap_or_else(|| "unknown".into());
    let kernel_version = read_trim("/proc/sys/kernel/version").unwrap_or_default();
    let version = read_trim("/proc/version").unwrap_or_default();
    let rt = read_trim("/sys/kernel/realtime").is_some_and(|s| s == "1");
    let text = format!("{kernel_version} {version}");
    let preemption = if rt || text.contains("PREEMPT_RT") {
        "PREEMPT_RT"
    } else if text.contains("PREEMPT_DYNAMIC") {
        "PREEMPT_DYNAMIC"
    } else if text.contains("PREEMPT") {
        "PREEMPT"
    } else {
        "none/voluntary"
    }
    .to_string();
    Machine {
        cpu_model,
        cores: runtime::rt::cpu_count(),
        kernel,
        kernel_version,
        preemption,
        preempt_mode: read_trim("/sys/kernel/debug/sched/preempt"),
        isolated_cpus: read_trim("/sys/devices/system/cpu/isolated"),
    }
}

/// Memory of one process of the stack.
#[derive(Debug, Clone, Default, Serialize)]
pub struct ProcMemory {
    /// Peak resident set (VmHWM) last seen while it ran (KiB).
    pub peak_rss_kib: u64,
    /// Mean VmRSS over the first 10 % of the samples (KiB).
    pub rss_first_10pct_kib: f64,
    /// Mean VmRSS over the last 10 % of the samples (KiB).
    pub rss_last_10pct_kib: f64,
    /// last - first (KiB): 0 when memory does not grow.
    pub rss_growth_kib: f64,
    /// Samples taken.
    pub samples: usize,
}

/// Memory of the stack run.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Memory {
    /// Per process.
    pub processes: BTreeMap<String, ProcMemory>,
    /// Largest total size of the run's `/dev/shm` files seen (bytes).
    pub shm_total_bytes_max: u64,
    /// Number of those files at that moment.
    pub shm_files: usize,
    /// RSS over time: `[t_s, rss_kib]` per process (every [`SAMPLE_EVERY`]).
    pub rss_over_time_kib: BTreeMap<String, Vec<(f64, u64)>>,
}

fn status_kib(text: &str, key: &str) -> Option<u64> {
    text.lines()
        .find(|l| l.starts_with(key))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|v| v.parse().ok())
}

/// Samples the stack run in `dir` until `stop`: RSS of every process that
/// wrote a fresh `.ready`, and the `/dev/shm` files of `shm_stem`.
fn sample_memory(
    dir: PathBuf,
    shm_stem: String,
    since: SystemTime,
    stop: Arc<AtomicBool>,
) -> Memory {
    let mut m = Memory::default();
    let t0 = Instant::now();
    let names = report::all_processes();
    while !stop.load(Ordering::Relaxed) {
        let t = t0.elapsed().as_secs_f64();
        for name in &names {
            let ready = dir.join(format!("{name}.ready"));
            let fresh = std::fs::metadata(&ready)
                .and_then(|md| md.modified())
                .is_ok_and(|mt| mt >= since);
            if !fresh {
                continue;
            }
            let Some(pid) = std::fs::read_to_string(&ready)
                .ok()
                .and_then(|s| s.trim().parse::<u32>().ok())
            else {
                continue;
            };
            let Ok(status) = std::fs::read_to_string(format!("/proc/{pid}/status")) else {
                continue;
            };
            let (Some(rss), hwm) = (status_kib(&status, "VmRSS:"), status_kib(&status, "VmHWM:"))
            else {
                continue;
            };
            let e = m.processes.entry(name.to_string()).or_default();
            e.peak_rss_kib = e.peak_rss_kib.max(hwm.unwrap_or(rss));
            m.rss_over_time_kib
                .entry(name.to_string())
                .or_default()
                .push((t, rss));
        }
        let (mut total, mut n) = (0u64, 0usize);
        if let Ok(rd) = std::fs::read_dir("/dev/shm") {
            for e in rd.flatten() {
                if e.file_name().to_string_lossy().starts_with(&shm_stem) {
                    total += e.metadata().map(|md| md.len()).unwrap_or(0);
                    n += 1;
                }
            }
        }
        if total > m.shm_total_bytes_max {
            m.shm_total_bytes_max = total;
            m.shm_files = n;
        }
        std::thread::sleep(SAMPLE_EVERY);
    }
    for (name, series) in &m.rss_over_time_kib {
        let n = series.len();
        let k = (n / 10).max(1);
        let mean =
            |s: &[(f64, u64)]| s.iter().map(|x| x.1 as f64).sum::<f64>() / s.len().max(1) as f64;
        if let Some(e) = m.processes.get_mut(name) {
            e.samples = n;
            e.rss_first_10pct_kib = mean(&series[..k.min(n)]);
            e.rss_last_10pct_kib = mean(&series[n.saturating_sub(k)..]);
            e.rss_growth_kib = e.rss_last_10pct_kib - e.rss_first_10pct_kib;
        }
    }
    m
}

/// Overhead of the stack over the raw chain and per-stage histograms, for
/// "where does the time go".
#[derive(Debug, Clone, Serialize)]
pub struct StageRow {
    /// Process.
    pub process: String,
    /// Input age on receipt in the stack (µs, p50 / p99).
    pub stack_input_age_p50: f64,
    /// p99 of the same.
    pub stack_input_age_p99: f64,
    /// Input age on receipt in the raw chain (µs, p50 / p99).
    pub raw_input_age_p50: f64,
    /// p99 of the same.
    pub raw_input_age_p99: f64,
    /// Compute time in the stack (µs, p50).
    pub stack_compute_p50: f64,
    /// Output age on publish in the stack (µs, p50).
    pub stack_output_age_p50: f64,
}

/// `bench.json`.
#[derive(Debug, Clone, Serialize)]
pub struct BenchResult {
    /// Cycles of each run.
    pub cycles: u64,
    /// The placement.
    pub placement: Placement,
    /// SCHED_FIFO and mlockall asked for (not `--no-rt`).
    pub realtime_requested: bool,
    /// The CPUs of each process as run.
    pub cpus: BTreeMap<String, Vec<usize>>,
    /// Stack: sensor sample to winch command arrival.
    pub e2e_latency_us: Option<Summary>,
    /// Raw chain: the same path with relays doing nothing.
    pub raw_chain_latency_us: Option<Summary>,
    /// The scheduling floor: wake-up latency of a 1 kHz absolute sleeper.
    pub wakeup_floor_us: Option<Summary>,
    /// Stack: sim-hardware's tick jitter.
    pub tick_jitter_us: Option<Summary>,
    /// Raw chain: its clock's tick jitter.
    pub raw_chain_tick_jitter_us: Option<Summary>,
    /// e2e p50 / raw chain p50.
    pub overhead_ratio_p50: Option<f64>,
    /// e2e p99 / raw chain p99.
    pub overhead_ratio_p99: Option<f64>,
    /// The goal: stack median within 1.2 × the raw chain's.
    pub goal_p50_within_1_2x: Option<bool>,
    /// Stack cycles with a late or missing command.
    pub deadline_misses: u64,
    /// Stack cycles with no command at all.
    pub missing_commands: u64,
    /// Raw chain cycles with a late or missing command.
    pub raw_chain_deadline_misses: Option<u64>,
    /// `stillwater run`'s exit code for the stack.
    pub stack_exit_code: i32,
    /// RT settings in effect per process (`NAME.rt.json`), stack.
    pub rt: BTreeMap<String, RtReport>,
    /// The same for the baselines (`raw-ROLE.rt.json`).
    pub rt_baselines: BTreeMap<String, RtReport>,
    /// This machine.
    pub machine: Machine,
    /// Memory of the stack run.
    pub memory: Memory,
    /// `allocations_after_warmup` (and the iceoryx2-loan share) per process.
    pub allocations: BTreeMap<String, serde_json::Value>,
    /// Per-stage histograms, stack and raw chain.
    pub stages: Vec<StageRow>,
    /// What went wrong.
    pub warnings: Vec<String>,
}

fn bins(opts: &BenchOpts) -> anyhow::Result<PathBuf> {
    match &opts.bin_dir {
        Some(d) => Ok(d.clone()),
        None => supervisor::bin_dir(),
    }
}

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
    v
}

fn spawn_raw(
    bin: &Path,
    dir: &Path,
    role: &str,
    prefix: &str,
    extra: &[String],
) -> anyhow::Result<Child> {
    let log = File::create(dir.join(format!("raw-{role}.log")))?;
    let err = log.try_clone()?;
    Command::new(bin)
        .arg("--role")
        .arg(role)
        .arg("--run-dir")
        .arg(dir)
        .arg("--prefix")
        .arg(prefix)
        .args(extra)
        .env(
            runtime::parent::SUPERVISOR_PID_ENV,
            std::process::id().to_string(),
        )
        .env("NO_COLOR", "1")
        .stdin(Stdio::null())
        .stdout(log)
        .stderr(err)
        .process_group(0)
        .spawn()
        .with_context(|| format!("cannot start {}", bin.display()))
}

fn wait_file(path: &Path, child: &mut Child, timeout: Duration) -> anyhow::Result<()> {
    let t0 = Instant::now();
    loop {
        if std::fs::metadata(path).is_ok_and(|m| m.len() > 0) {
            return Ok(());
        }
        if let Some(st) = child.try_wait()? {
            anyhow::bail!("{} not written: the process exited ({st})", path.display());
        }
        if t0.elapsed() > timeout || runtime::shutdown::shutdown_requested() {
            anyhow::bail!("{} not written within {timeout:?}", path.display());
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn wait_exit(child: &mut Child, timeout: Duration) -> anyhow::Result<bool> {
    let t0 = Instant::now();
    loop {
        if let Some(st) = child.try_wait()? {
            return Ok(st.success());
        }
        if t0.elapsed() > timeout || runtime::shutdown::shutdown_requested() {
            stop(child);
            return Ok(false);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// SIGTERM by pid, 5 s, SIGKILL.
fn stop(child: &mut Child) {
    if matches!(child.try_wait(), Ok(Some(_))) {
        return;
    }
    let _ = kill(Pid::from_raw(child.id() as i32), Signal::SIGTERM);
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(5) {
        if matches!(child.try_wait(), Ok(Some(_))) {
            return;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let _ = child.kill();
    let _ = child.wait();
}

fn hist(dir: &Path, name: &str, h: &str) -> Option<Summary> {
    report::read_hist_json(dir, name).and_then(|m| m.get(h).copied())
}

fn read_rt(dir: &Path, file: &str) -> Option<RtReport> {
    let t = std::fs::read_to_string(dir.join(file)).ok()?;
    serde_json::from_str(&t).ok()
}

fn read_counters(dir: &Path, name: &str) -> Option<serde_json::Value> {
    let t = std::fs::read_to_string(dir.join(format!("{name}.counters.json"))).ok()?;
    serde_json::from_str(&t).ok()
}

/// The scheduling floor.
fn run_floor(bin: &Path, dir: &Path, cfg: &LaunchConfig, cycles: u64) -> anyhow::Result<()> {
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
    role: &str,
    prefix: &str,
    extra: &[String],
    cycles: u64,
) -> anyhow::Result<()> {
    let mut c = spawn_raw(bin, dir, role, prefix, extra)?;
    let ok = wait_exit(
        &mut c,
        Duration::from_millis(cycles) + Duration::from_secs(30),
    )?;
    anyhow::ensure!(
        ok,
        "the raw {role} run failed: see {}/raw-{role}.log",
        dir.display()
    );
    Ok(())
}

/// The raw chain; returns warnings.
fn run_raw_chain(
    bin: &Path,
    dir: &Path,
    cfg: &LaunchConfig,
    cycles: u64,
) -> anyhow::Result<Vec<String>> {
    std::fs::create_dir_all(dir)?;
    let prefix = supervisor::new_prefix();
    let mut warnings = Vec::new();
    let mut relays: Vec<Child> = Vec::new();
    let mut result = Ok(());
    for name in ["sensor", "estimator", "controller", "allocator"] {
        let s = cfg.processes.get(name).cloned().unwrap_or_default();
        match spawn_raw(bin, dir, name, &prefix, &raw_args(&s)) {
            Ok(mut c) => {
                let r = wait_file(
                    &dir.join(format!("raw-{name}.ready")),
                    &mut c,
                    Duration::from_secs(10),
                );
                relays.push(c);
                if let Err(e) = r {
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
        let mut extra = raw_args(hw);
        extra.push(format!("--cycles={cycles}"));
        extra.push(format!("--deadline-us={}", hw.deadline_us));
        result = run_raw_to_end(bin, dir, "clock", &prefix, &extra, cycles);
    }
    std::thread::sleep(supervisor::DRAIN_GRACE);
    for c in relays.iter_mut() {
        let _ = kill(Pid::from_raw(c.id() as i32), Signal::SIGTERM);
    }
    for c in relays.iter_mut() {
        stop(c);
    }
    match runtime::ipc::remove_run_leftovers(&prefix) {
        Ok(_) => {}
        Err(e) => warnings.push(format!("raw chain cleanup of {prefix}: {e}")),
    }
    result.map(|()| warnings)
}

fn ratio(a: Option<Summary>, b: Option<Summary>, f: fn(&Summary) -> f64) -> Option<f64> {
    match (a, b) {
        (Some(a), Some(b)) if f(&b) > 0.0 => Some(f(&a) / f(&b)),
        _ => None,
    }
}

/// Runs the benchmark of `cfg` (validated) with `opts`; writes
/// `DIR/bench.json` and the plot, returns the result.
pub fn run(cfg: &LaunchConfig, opts: &BenchOpts) -> anyhow::Result<BenchResult> {
    let out = opts.out.as_path();
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let out = std::fs::canonicalize(out)?;
    let bins = bins(opts)?;
    let raw_bin = bins.join(RAW_HOP_BIN);
    anyhow::ensure!(
        raw_bin.is_file(),
        "{} is missing (build it with `cargo build --release --workspace --bins`)",
        raw_bin.display()
    );
    let mut cfg = cfg.clone();
    apply_placement(&mut cfg, opts.placement, runtime::rt::cpu_count());
    if opts.no_rt {
        apply_no_rt(&mut cfg);
    }
    cfg.run.duration_s = opts.cycles as f64 / 1000.0;
    cfg.validate()?;
    cfg.processes.validate(runtime::rt::cpu_count())?;
    runtime::shutdown::install();

    let (floor_dir, raw_dir, stack_dir) = (out.join("floor"), out.join("raw"), out.join("stack"));
    let mut warnings = Vec::new();

    eprintln!("bench 1/3: scheduling floor, {} cycles", opts.cycles);
    if let Err(e) = run_floor(&raw_bin, &floor_dir, &cfg, opts.cycles) {
        warnings.push(format!("{e:#}"));
    }
    eprintln!("bench 2/3: raw iceoryx2 chain, {} cycles", opts.cycles);
    match run_raw_chain(&raw_bin, &raw_dir, &cfg, opts.cycles) {
        Ok(w) => warnings.extend(w),
        Err(e) => warnings.push(format!("{e:#}")),
    }
    eprintln!("bench 3/3: the stack, {} cycles", opts.cycles);
    let stop_flag = Arc::new(AtomicBool::new(false));
    let since = SystemTime::now();
    let sampler = {
        let (d, s, f) = (
            stack_dir.clone(),
            format!("{}{}_", supervisor::PREFIX_STEM, std::process::id()),
            stop_flag.clone(),
        );
        std::thread::spawn(move || sample_memory(d, s, since, f))
    };
    let run_opts = supervisor::RunOpts {
        out: stack_dir.clone(),
        bin_dir: Some(bins.clone()),
        plots: false,
    };
    let outcome = supervisor::run(&cfg, &run_opts);
    stop_flag.store(true, Ordering::Relaxed);
    let memory = sampler.join().unwrap_or_default();
    let outcome = outcome?;
    warnings.extend(outcome.report.warnings.iter().cloned());

    let e2e = outcome.report.e2e_latency_us;
    let raw = hist(&raw_dir, "raw-clock", "e2e_latency");
    let floor = hist(&floor_dir, "raw-floor", "wakeup");
    let mut rt = BTreeMap::new();
    let mut allocations = BTreeMap::new();
    let mut cpus = BTreeMap::new();
    for name in report::all_processes() {
        if let Some(r) = read_rt(&stack_dir, &format!("{name}.rt.json")) {
            rt.insert(name.to_string(), r);
        }
        if let Some(c) = read_counters(&stack_dir, name) {
            let keys = [
                "allocation_counting",
                "allocations_after_warmup",
                "allocations_in_iceoryx2_loan",
                "allocations_outside_iceoryx2_loan",
            ];
            let v: serde_json::Map<String, serde_json::Value> = keys
                .iter()
                .filter_map(|k| c.get(*k).map(|v| (k.to_string(), v.clone())))
                .collect();
            if !v.is_empty() {
                allocations.insert(name.to_string(), serde_json::Value::Object(v));
            }
        }
        if let Some(s) = cfg.processes.get(name) {
            cpus.insert(name.to_string(), s.cpus.clone());
        }
    }
    let mut rt_baselines = BTreeMap::new();
    for role in ["clock", "sensor", "estimator", "controller", "allocator"] {
        if let Some(r) = read_rt(&raw_dir, &format!("raw-{role}.rt.json")) {
            rt_baselines.insert(format!("raw-{role}"), r);
        }
        if let Some(c) = read_counters(&raw_dir, &format!("raw-{role}")) {
            if let Some(n) = c.get("allocations_outside_iceoryx2_loan") {
                allocations.insert(
                    format!("raw-{role}"),
                    serde_json::json!({
                        "allocations_after_warmup": c.get("allocations_after_warmup"),
                        "allocations_outside_iceoryx2_loan": n,
                    }),
                );
            }
        }
    }
    if let Some(r) = read_rt(&floor_dir, "raw-floor.rt.json") {
        rt_baselines.insert("raw-floor".into(), r);
    }
    let raw_counters = read_counters(&raw_dir, "raw-clock");
    let stages = ["sensor", "estimator", "controller", "allocator"]
        .iter()
        .map(|p| {
            let s = report::read_hist_json(&stack_dir, p).unwrap_or_default();
            let r = report::read_hist_json(&raw_dir, &format!("raw-{p}")).unwrap_or_default();
            let g = |m: &BTreeMap<String, Summary>, h: &str| m.get(h).copied().unwrap_or_default();
            StageRow {
                process: p.to_string(),
                stack_input_age_p50: g(&s, "input_age").p50,
                stack_input_age_p99: g(&s, "input_age").p99,
                raw_input_age_p50: g(&r, "input_age").p50,
                raw_input_age_p99: g(&r, "input_age").p99,
                stack_compute_p50: g(&s, "compute").p50,
                stack_output_age_p50: g(&s, "output_age").p50,
            }
        })
        .collect();
    let p50 = ratio(e2e, raw, |s| s.p50);
    let result = BenchResult {
        cycles: opts.cycles,
        placement: opts.placement,
        realtime_requested: !opts.no_rt,
        cpus,
        e2e_latency_us: e2e,
        raw_chain_latency_us: raw,
        wakeup_floor_us: floor,
        tick_jitter_us: outcome.report.tick_jitter_us,
        raw_chain_tick_jitter_us: hist(&raw_dir, "raw-clock", "tick_jitter"),
        overhead_ratio_p50: p50,
        overhead_ratio_p99: ratio(e2e, raw, |s| s.p99),
        goal_p50_within_1_2x: p50.map(|r| r <= 1.2),
        deadline_misses: outcome.report.deadline_misses,
        missing_commands: outcome.report.missing_commands,
        raw_chain_deadline_misses: raw_counters
            .as_ref()
            .and_then(|c| c.get("deadline_misses"))
            .and_then(serde_json::Value::as_u64),
        stack_exit_code: outcome.exit_code,
        rt,
        rt_baselines,
        machine: machine(),
        memory,
        allocations,
        stages,
        warnings,
    };
    std::fs::write(
        out.join("bench.json"),
        serde_json::to_string_pretty(&result)? + "\n",
    )?;
    let mut series: Vec<(&str, Vec<(f64, f64)>)> = Vec::new();
    for (label, dir, name, h) in [
        ("stack e2e", &stack_dir, "sim-hardware", "e2e_latency"),
        ("raw chain e2e", &raw_dir, "raw-clock", "e2e_latency"),
        ("wake-up floor", &floor_dir, "raw-floor", "wakeup"),
    ] {
        if let Some(rows) = report::read_hgrm(dir, name, h) {
            series.push((label, report::percentile_curve(&rows)));
        }
    }
    if !series.is_empty() {
        let title = format!(
            "stillwater bench: {} cycles, {}, {}",
            opts.cycles,
            opts.placement.name(),
            if opts.no_rt {
                "SCHED_OTHER"
            } else {
                "SCHED_FIFO"
            }
        );
        if let Err(e) = plots::plot_percentiles(&series, &out.join("bench-percentiles.svg"), &title)
        {
            tracing::warn!("percentile plot: {e}");
        }
    }
    Ok(result)
}

/// The printed table.
pub fn table(r: &BenchResult) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "stillwater bench: {} cycles, placement {}, {} ({} / {} on {} × {})",
        r.cycles,
        r.placement.name(),
        if r.realtime_requested {
            "SCHED_FIFO + mlockall"
        } else {
            "SCHED_OTHER (--no-rt)"
        },
        r.machine.kernel,
        r.machine.preemption,
        r.machine.cores,
        r.machine.cpu_model
    );
    let _ = writeln!(
        s,
        "  {:<24} {:>8} {:>8} {:>8} {:>8} {:>8}",
        "[µs]", "p50", "p99", "p99.9", "p99.99", "max"
    );
    for (label, v) in [
        ("stack e2e", r.e2e_latency_us),
        ("raw chain e2e", r.raw_chain_latency_us),
        ("wake-up floor", r.wakeup_floor_us),
        ("stack tick jitter", r.tick_jitter_us),
        ("raw chain tick jitter", r.raw_chain_tick_jitter_us),
    ] {
        match v {
            Some(x) => {
                let _ = writeln!(
                    s,
                    "  {label:<24} {:>8.1} {:>8.1} {:>8.1} {:>8.1} {:>8.1}",
                    x.p50, x.p99, x.p999, x.p9999, x.max
                );
            }
            None => {
                let _ = writeln!(s, "  {label:<24} {:>8}", "-");
            }
        }
    }
    let f = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.2}"));
    let _ = writeln!(
        s,
        "  overhead stack / raw chain: p50 {}×  p99 {}×  (goal p50 ≤ 1.2×: {})",
        f(r.overhead_ratio_p50),
        f(r.overhead_ratio_p99),
        match r.goal_p50_within_1_2x {
            Some(true) => "met",
            Some(false) => "NOT met",
            None => "-",
        }
    );
    let _ = writeln!(
        s,
        "  deadline misses: stack {} ({} missing), raw chain {}",
        r.deadline_misses,
        r.missing_commands,
        r.raw_chain_deadline_misses
            .map_or("-".into(), |n| n.to_string())
    );
    let _ = writeln!(
        s,
        "  per stage [µs]           in-age p50  raw p50  in-age p99  raw p99  compute p50  out-age p50"
    );
    for st in &r.stages {
        let _ = writeln!(
            s,
            "  {:<24} {:>10.1} {:>8.1} {:>11.1} {:>8.1} {:>12.1} {:>12.1}",
            st.process,
            st.stack_input_age_p50,
            st.raw_input_age_p50,
            st.stack_input_age_p99,
            st.raw_input_age_p99,
            st.stack_compute_p50,
            st.stack_output_age_p50
        );
    }
    let _ = writeln!(
        s,
        "  memory: /dev/shm {:.1} MiB in {} files",
        r.memory.shm_total_bytes_max as f64 / 1_048_576.0,
        r.memory.shm_files
    );
    for (name, m) in &r.memory.processes {
        let alloc = r
            .allocations
            .get(name)
            .map(|a| {
                format!(
                    "allocs after warm-up {} (iceoryx2 loans {}, other {})",
                    a.get("allocations_after_warmup")
                        .unwrap_or(&serde_json::Value::Null),
                    a.get("allocations_in_iceoryx2_loan")
                        .unwrap_or(&serde_json::Value::Null),
                    a.get("allocations_outside_iceoryx2_loan")
                        .unwrap_or(&serde_json::Value::Null)
                )
            })
            .unwrap_or_default();
        let _ = writeln!(
            s,
            "    {name:<14} peak RSS {:>7} KiB, first/last 10 % {:>7.0}/{:>7.0} KiB  {alloc}",
            m.peak_rss_kib, m.rss_first_10pct_kib, m.rss_last_10pct_kib
        );
    }
    for (name, e) in &r.rt {
        let _ = writeln!(
            s,
            "    rt {name:<14} {} {:>2} cpus {:?} mlockall {}",
            e.policy,
            e.priority,
            e.cpus,
            if e.mlockall { "yes" } else { "no" }
        );
    }
    for w in &r.warnings {
        let _ = writeln!(s, "  WARNING: {w}");
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn placements_set_the_five_processes_cpus() {
        let mut c = LaunchConfig::default();
        apply_placement(&mut c, Placement::SameCore, 2);
        for n in topology::control_path().map(|p| p.name) {
            assert_eq!(c.processes.get(n).unwrap().cpus, vec![1], "{n}");
        }
        apply_placement(&mut c, Placement::Spread, 2);
        assert_eq!(c.processes.get("sim-hardware").unwrap().cpus, vec![0]);
        assert_eq!(c.processes.get("sensor").unwrap().cpus, vec![0]);
        assert_eq!(c.processes.get("allocator").unwrap().cpus, vec![1]);
        // The recorder keeps the launch file's CPUs.
        assert_eq!(
            c.processes.get("recorder").unwrap().cpus,
            LaunchConfig::default()
                .processes
                .get("recorder")
                .unwrap()
                .cpus
        );
        let before = c.clone();
        apply_placement(&mut c, Placement::Auto, 2);
        assert_eq!(c, before);
        apply_no_rt(&mut c);
        let ctl = c.processes.get("controller").unwrap();
        assert!(!ctl.realtime && !ctl.mlockall);
    }

    #[test]
    fn status_lines_parse() {
        let t = "Name:\tx\nVmHWM:\t  1234 kB\nVmRSS:\t  1000 kB\n";
        assert_eq!(status_kib(t, "VmHWM:"), Some(1234));
        assert_eq!(status_kib(t, "VmRSS:"), Some(1000));
        assert_eq!(status_kib(t, "VmSwap:"), None);
    }
}
