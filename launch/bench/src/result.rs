//! `bench.json`: what the three runs measured, read from their run
//! directories, and the printed table.

use std::collections::BTreeMap;
use std::path::Path;

use launch_config::LaunchConfig;
use launch_report::report;
use runtime::rt::RtReport;
use runtime::timing::Summary;
use serde::Serialize;

use crate::machine::{Machine, Memory};
use crate::placement::Placement;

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
    /// Input age when the stage woke for it, before its drain and checks,
    /// in the stack (µs, p50): `input_age` less this is the drain's share
    /// of the hop.
    pub stack_wake_age_p50: f64,
    /// The same in the raw chain (µs, p50).
    pub raw_wake_age_p50: f64,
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
    /// Stack: sensor sample to winch command arrival, of the primary
    /// chain (its own commands, `e2e_primary`, with the standby on): the
    /// five processes the raw chain and the chain floor stand for.
    pub e2e_latency_us: Option<Summary>,
    /// With the standby on, the same of the command that served each
    /// cycle, of either chain (`e2e_latency`: what the drives applied).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub e2e_served_us: Option<Summary>,
    /// Raw chain: the same path with relays doing nothing.
    pub raw_chain_latency_us: Option<Summary>,
    /// The scheduling floor: wake-up latency of a 1 kHz absolute sleeper.
    pub wakeup_floor_us: Option<Summary>,
    /// Stack: sim-hardware's tick jitter.
    pub tick_jitter_us: Option<Summary>,
    /// Raw chain: its clock's tick jitter.
    pub raw_chain_tick_jitter_us: Option<Summary>,
    /// The chain floor: the same five processes (placement, priorities)
    /// passing each cycle on by futex, clock to clock.
    pub chain_floor_us: Option<Summary>,
    /// Its hops, each from send to the receiver's wake-up (by receiver:
    /// sensor ... allocator, and clock for the way back).
    pub hop_floor_us: BTreeMap<String, Summary>,
    /// e2e p50 / chain floor p50.
    pub floor_ratio_p50: Option<f64>,
    /// e2e p99 / chain floor p99.
    pub floor_ratio_p99: Option<f64>,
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
    /// How the binaries were built (release, profile-guided).
    pub build: crate::build::Build,
    /// Memory of the stack run.
    pub memory: Memory,
    /// `allocations_after_warmup` (and the iceoryx2-loan share) per process.
    pub allocations: BTreeMap<String, serde_json::Value>,
    /// Per-stage histograms, stack and raw chain.
    pub stages: Vec<StageRow>,
    /// `--repeat`: the chain floor, the raw chain and the stack again, in
    /// turns, each round's ratios and their medians.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub repeats: Option<crate::repeat::Repeats>,
    /// `--compare-recording`: the stack with its MCAP recording and without.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recording: Option<RecordingAb>,
    /// `--compare-standby`: the stack with the standby chain and without.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub standby: Option<StandbyAb>,
    /// What went wrong.
    pub warnings: Vec<String>,
}

/// The stack with the recorder writing `run.mcap` and without, in one
/// sitting.
#[derive(Debug, Clone, Serialize)]
pub struct RecordingAb {
    /// The primary chain's e2e latency with the recording (the main stack
    /// run).
    pub e2e_on_us: Option<Summary>,
    /// The same without it (`record.mcap = false`).
    pub e2e_off_us: Option<Summary>,
    /// The recorder's CPU time over its wall time, each way.
    pub recorder_cpu_on: Option<f64>,
    pub recorder_cpu_off: Option<f64>,
    /// Bytes of the main run's recording.
    pub mcap_bytes: u64,
    /// Deadline misses of the run without it (the main run's are above).
    pub deadline_misses_off: u64,
    /// Every round's e2e, the cost and the noise (`--rounds`).
    pub rounds: crate::ab::AbRounds,
}

/// The stack with the standby chain and without, in one sitting: what the
/// standby costs the primary chain's latency, and the CPU it takes.
#[derive(Debug, Clone, Serialize)]
pub struct StandbyAb {
    /// Whether the main stack run had the standby on (the other run has
    /// the opposite).
    pub main_run_standby: bool,
    /// The primary chain's e2e latency (tick to its command at the drives)
    /// without the standby.
    pub e2e_off_us: Option<Summary>,
    /// The same with it on (`e2e_primary`: every primary command of its
    /// cycle, whether it served or the standby's did).
    pub e2e_on_us: Option<Summary>,
    /// With it on, the e2e of the command that served each cycle, of
    /// either chain (`e2e_latency`: what the drives applied).
    pub e2e_served_on_us: Option<Summary>,
    /// Cycles the standby's command was applied (the primary's late or missing).
    pub standby_served: Option<u64>,
    pub deadline_misses_off: u64,
    pub deadline_misses_on: u64,
    /// Each process's CPU time over its wall time (its share of one CPU),
    /// each way.
    pub cpu_share_off: BTreeMap<String, f64>,
    pub cpu_share_on: BTreeMap<String, f64>,
    /// The standby stages' shares summed: what the standby chain costs.
    pub standby_cpu_share: f64,
    /// Every round's e2e, the cost and the noise (`--rounds`).
    pub rounds: crate::ab::AbRounds,
}

/// Each process's `cpu_s / wall_s` from its counters in `dir`.
pub fn cpu_shares(dir: &Path) -> BTreeMap<String, f64> {
    shared_types::topology::names()
        .filter_map(|n| {
            let c = read_counters(dir, n)?;
            let (cpu, wall) = (c.get("cpu_s")?.as_f64()?, c.get("wall_s")?.as_f64()?);
            (wall > 0.0).then(|| (n.to_string(), cpu / wall))
        })
        .collect()
}

pub fn hist(dir: &Path, name: &str, h: &str) -> Option<Summary> {
    report::read_hist_json(dir, name).and_then(|m| m.get(h).copied())
}

pub fn read_rt(dir: &Path, file: &str) -> Option<RtReport> {
    let t = std::fs::read_to_string(dir.join(file)).ok()?;
    serde_json::from_str(&t).ok()
}

pub fn read_counters(dir: &Path, name: &str) -> Option<serde_json::Value> {
    let t = std::fs::read_to_string(dir.join(format!("{name}.counters.json"))).ok()?;
    serde_json::from_str(&t).ok()
}

pub fn ratio(a: Option<Summary>, b: Option<Summary>, f: fn(&Summary) -> f64) -> Option<f64> {
    match (a, b) {
        (Some(a), Some(b)) if f(&b) > 0.0 => Some(f(&a) / f(&b)),
        _ => None,
    }
}

/// The printed table.
pub fn table(r: &BenchResult) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "stillwater bench: {} cycles, placement {}, {}, {} ({} / {} on {} × {})",
        r.cycles,
        r.placement.name(),
        if r.realtime_requested {
            "SCHED_FIFO + mlockall"
        } else {
            "SCHED_OTHER (--no-rt)"
        },
        r.build.name(),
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
        ("  the served command's", r.e2e_served_us),
        ("raw chain e2e", r.raw_chain_latency_us),
        ("chain floor (futex)", r.chain_floor_us),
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
            None if label.starts_with(' ') => {}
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
        "  against the chain floor: p50 {}×  p99 {}×  (hops p50 [µs]: {})",
        f(r.floor_ratio_p50),
        f(r.floor_ratio_p99),
        r.hop_floor_us
            .iter()
            .map(|(k, v)| format!("{k} {:.1}", v.p50))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let _ = writeln!(
        s,
        "  deadline misses: stack {} ({} missing), raw chain {}",
        r.deadline_misses,
        r.missing_commands,
        r.raw_chain_deadline_misses
            .map_or("-".into(), |n| n.to_string())
    );
    if let Some(x) = &r.repeats {
        repeat_line(x, &mut s);
    }
    let e = |v: Option<Summary>| {
        v.map_or("-".to_string(), |x| {
            format!("p50 {:.1} p99 {:.1}", x.p50, x.p99)
        })
    };
    if let Some(a) = &r.recording {
        let pct = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{:.1}%", x * 100.0));
        let _ = writeln!(
            s,
            "  recording: stack e2e with run.mcap {} µs, without {} µs; recorder CPU {} / {}; {:.1} MB written",
            e(a.e2e_on_us),
            e(a.e2e_off_us),
            pct(a.recorder_cpu_on),
            pct(a.recorder_cpu_off),
            a.mcap_bytes as f64 / 1e6
        );
        ab_line(&a.rounds, "the recording", &mut s);
    }
    if let Some(b) = &r.standby {
        let chain = |m: &BTreeMap<String, f64>| -> f64 { m.values().sum::<f64>() * 100.0 };
        let _ = writeln!(
            s,
            "  standby chain: the primary chain's e2e without {} µs, with {} µs (the served \
             command's {} µs, the standby's in {} cycles); deadline misses {} / {}; CPU of all \
             processes {:.1}% / {:.1}% of one CPU, the standby's stages {:.1}%",
            e(b.e2e_off_us),
            e(b.e2e_on_us),
            e(b.e2e_served_on_us),
            b.standby_served.map_or("-".into(), |n| n.to_string()),
            b.deadline_misses_off,
            b.deadline_misses_on,
            chain(&b.cpu_share_off),
            chain(&b.cpu_share_on),
            b.standby_cpu_share * 100.0
        );
        ab_line(&b.rounds, "the standby", &mut s);
    }
    stages_and_memory(r, &mut s);
    for w in &r.warnings {
        let _ = writeln!(s, "  WARNING: {w}");
    }
    s
}

/// The line of `--repeat`'s rounds in [`table`].
fn repeat_line(r: &crate::repeat::Repeats, s: &mut String) {
    use std::fmt::Write as _;
    let over = |v: &Option<crate::repeat::RatioOverRounds>| {
        v.map_or("-".to_string(), |x| {
            format!(
                "p50 {:.2}× ({:.2}–{:.2}), p99 {:.2}× ({:.2}–{:.2})",
                x.median.p50,
                x.range_p50.min,
                x.range_p50.max,
                x.median.p99,
                x.range_p99.min,
                x.range_p99.max
            )
        })
    };
    let _ = writeln!(
        s,
        "  {} rounds in turns, medians (ranges): stack / raw chain {}; stack / chain floor {}; \
         p50 ≤ 1.2× the raw chain in {} of {} rounds, ≤ 3× the chain floor at p50 and p99 in {} of {}",
        r.rounds,
        over(&r.overhead_ratio),
        over(&r.floor_ratio),
        r.rounds_overhead_p50_within_1_2x,
        r.rounds,
        r.rounds_floor_within_3x,
        r.rounds
    );
}

/// The line of an A/B's rounds in [`table`] (none for one round).
fn ab_line(r: &crate::ab::AbRounds, what: &str, s: &mut String) {
    use std::fmt::Write as _;
    if r.rounds < 2 {
        return;
    }
    let p = |v: Option<crate::ab::P50P99>| {
        v.map_or("-".to_string(), |x| {
            format!("p50 {:+.1} p99 {:+.1}", x.p50, x.p99)
        })
    };
    let yes = |v: Option<bool>| match v {
        Some(true) => "yes",
        Some(false) => "no",
        None => "-",
    };
    let _ = writeln!(
        s,
        "    {} rounds: {what} costs {} µs (medians, with − without); the noise (one \
         configuration's spread) {} µs; within the noise: p50 {}, p99 {}",
        r.rounds,
        p(r.cost_us),
        p(r.noise_us).replace('+', ""),
        yes(r.within_noise_p50),
        yes(r.within_noise_p99)
    );
}

/// The per-stage, memory and RT lines of [`table`].
fn stages_and_memory(r: &BenchResult, s: &mut String) {
    use std::fmt::Write as _;
    let _ = writeln!(
        s,
        "  per stage [µs]           in-age p50  raw p50  in-age p99  raw p99  compute p50  out-age p50  \
         wake-age p50  raw p50"
    );
    for st in &r.stages {
        let _ = writeln!(
            s,
            "  {:<24} {:>10.1} {:>8.1} {:>11.1} {:>8.1} {:>12.1} {:>12.1} {:>13.1} {:>8.1}",
            st.process,
            st.stack_input_age_p50,
            st.raw_input_age_p50,
            st.stack_input_age_p99,
            st.raw_input_age_p99,
            st.stack_compute_p50,
            st.stack_output_age_p50,
            st.stack_wake_age_p50,
            st.raw_wake_age_p50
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
                    "allocs after warm-up {} (iceoryx2 loans {}, connects {}, other {})",
                    a.get("allocations_after_warmup")
                        .unwrap_or(&serde_json::Value::Null),
                    a.get("allocations_in_iceoryx2_loan")
                        .unwrap_or(&serde_json::Value::Null),
                    a.get("allocations_in_iceoryx2_connect")
                        .unwrap_or(&serde_json::Value::Null),
                    a.get("allocations_outside_iceoryx2")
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
            "    rt {name:<14} {} {:>2} cpus {:?} mlockall {}{}",
            e.policy,
            e.priority,
            e.cpus,
            if e.mlockall { "yes" } else { "no" },
            if e.keep_awake.is_empty() {
                String::new()
            } else {
                format!(" keep-awake {:?}", e.keep_awake)
            }
        );
    }
}

/// The RT settings in effect, the allocation counters and the CPUs of each
/// process of the stack run.
#[allow(clippy::type_complexity)]
pub fn stack_rt_allocations_cpus(
    cfg: &LaunchConfig,
    stack_dir: &Path,
) -> (
    BTreeMap<String, RtReport>,
    BTreeMap<String, serde_json::Value>,
    BTreeMap<String, Vec<usize>>,
) {
    let mut rt = BTreeMap::new();
    let mut allocations = BTreeMap::new();
    let mut cpus = BTreeMap::new();
    for name in report::all_processes() {
        if let Some(r) = read_rt(stack_dir, &format!("{name}.rt.json")) {
            rt.insert(name.to_string(), r);
        }
        if let Some(c) = read_counters(stack_dir, name) {
            let keys = [
                "allocation_counting",
                "allocations_after_warmup",
                "allocations_in_iceoryx2_loan",
                "allocations_in_iceoryx2_connect",
                "allocations_outside_iceoryx2",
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
    (rt, allocations, cpus)
}

/// The RT settings in effect of the baselines; their allocation counters
/// go into `allocations`.
pub fn baseline_rt_allocations(
    raw_dir: &Path,
    floor_dir: &Path,
    allocations: &mut BTreeMap<String, serde_json::Value>,
) -> BTreeMap<String, RtReport> {
    let mut rt_baselines = BTreeMap::new();
    for role in ["clock", "sensor", "estimator", "controller", "allocator"] {
        if let Some(r) = read_rt(raw_dir, &format!("raw-{role}.rt.json")) {
            rt_baselines.insert(format!("raw-{role}"), r);
        }
        if let Some(c) = read_counters(raw_dir, &format!("raw-{role}")) {
            if let Some(n) = c.get("allocations_outside_iceoryx2") {
                allocations.insert(
                    format!("raw-{role}"),
                    serde_json::json!({
                        "allocations_after_warmup": c.get("allocations_after_warmup"),
                        "allocations_outside_iceoryx2": n,
                    }),
                );
            }
        }
    }
    if let Some(r) = read_rt(floor_dir, "raw-floor.rt.json") {
        rt_baselines.insert("raw-floor".into(), r);
    }
    rt_baselines
}

/// Per stage: input age and compute of the stack against the raw chain.
pub fn stage_rows(stack_dir: &Path, raw_dir: &Path) -> Vec<StageRow> {
    ["sensor", "estimator", "controller", "allocator"]
        .iter()
        .map(|p| {
            let s = report::read_hist_json(stack_dir, p).unwrap_or_default();
            let r = report::read_hist_json(raw_dir, &format!("raw-{p}")).unwrap_or_default();
            let g = |m: &BTreeMap<String, Summary>, h: &str| m.get(h).copied().unwrap_or_default();
            StageRow {
                process: p.to_string(),
                stack_input_age_p50: g(&s, "input_age").p50,
                stack_input_age_p99: g(&s, "input_age").p99,
                raw_input_age_p50: g(&r, "input_age").p50,
                raw_input_age_p99: g(&r, "input_age").p99,
                stack_compute_p50: g(&s, "compute").p50,
                stack_output_age_p50: g(&s, "output_age").p50,
                stack_wake_age_p50: g(&s, "wake_age").p50,
                raw_wake_age_p50: g(&r, "wake_age").p50,
            }
        })
        .collect()
}
