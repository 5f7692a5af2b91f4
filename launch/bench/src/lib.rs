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
//!    control running: `e2e_latency_us` (the primary chain's; with the
//!    standby on, `e2e_served_us` of the command that served),
//!    `tick_jitter_us`, deadline misses;
//!    meanwhile every 100 ms the bench samples each process's
//!    `/proc/PID/status` (VmRSS, VmHWM) and the run's `/dev/shm` files.
//!
//! `DIR/bench.json` holds it all, plus the RT settings in effect, machine
//! facts, memory, allocations after warm-up and the per-stage histograms;
//! `DIR/bench-percentiles.svg` plots the three distributions. The runs
//! themselves are kept in `DIR/floor`, `DIR/raw`, `DIR/stack`.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::SystemTime;

use anyhow::Context;
use launch_config::LaunchConfig;
use launch_report::{plots, report};
use launch_supervisor as supervisor;

pub mod ab;
pub mod baselines;
pub use launch_report::build;
pub mod futex;
pub mod machine;
pub mod placement;
pub mod repeat;
pub mod result;

pub use baselines::RAW_HOP_BIN;
pub use machine::{machine, Machine, Memory, ProcMemory};
pub use placement::{apply_no_rt, apply_placement, Placement};
pub use result::{table, BenchResult, StageRow};

use baselines::{run_floor, run_futex_chain, run_raw_chain};
use machine::sample_memory;
use result::{
    baseline_rt_allocations, hist, ratio, read_counters, stack_rt_allocations_cpus, stage_rows,
};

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
    /// Run the stack a second time without the MCAP recording, and
    /// compare (`recording` in bench.json).
    pub compare_recording: bool,
    /// Run the stack a second time with the standby chain switched the
    /// other way, and compare (`standby` in bench.json).
    pub compare_standby: bool,
    /// Rounds of each comparison (1: the main run and one the other way;
    /// more: both again, in turns, and the noise, [`ab`]).
    pub rounds: u32,
    /// Rounds of the chain floor, the raw chain and the stack (1: the main
    /// measurement alone; more: the three again, in turns, [`repeat`]).
    pub repeat: u32,
}

fn bins(opts: &BenchOpts) -> anyhow::Result<PathBuf> {
    match &opts.bin_dir {
        Some(d) => Ok(d.clone()),
        None => supervisor::bin_dir(),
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
    let cfg = bench_config(cfg, opts)?;
    runtime::shutdown::install();

    let (floor_dir, raw_dir, stack_dir) = (out.join("floor"), out.join("raw"), out.join("stack"));
    let chain_floor_dir = out.join("chain-floor");
    let mut warnings = Vec::new();
    let build = build::Build::current();
    warnings.extend(build.warning());

    eprintln!("bench 1/4: scheduling floor, {} cycles", opts.cycles);
    if let Err(e) = run_floor(&raw_bin, &floor_dir, &cfg, opts.cycles) {
        warnings.push(format!("{e:#}"));
    }
    eprintln!(
        "bench 2/4: chain floor (the five processes by futex), {} cycles",
        opts.cycles
    );
    match run_futex_chain(&raw_bin, &chain_floor_dir, &cfg, opts.cycles) {
        Ok(w) => warnings.extend(w),
        Err(e) => warnings.push(format!("{e:#}")),
    }
    eprintln!("bench 3/4: raw iceoryx2 chain, {} cycles", opts.cycles);
    match run_raw_chain(&raw_bin, &raw_dir, &cfg, opts.cycles) {
        Ok(w) => warnings.extend(w),
        Err(e) => warnings.push(format!("{e:#}")),
    }
    eprintln!("bench 4/4: the stack, {} cycles", opts.cycles);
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

    // The primary chain's, the five processes the baselines stand for
    // (with the standby on, the served command's is beside it).
    let e2e = primary_e2e(&stack_dir, &outcome.report);
    let e2e_served = cfg
        .redundancy
        .standby
        .then_some(outcome.report.e2e_latency_us)
        .flatten();
    let raw = hist(&raw_dir, "raw-clock", "e2e_latency");
    let floor = hist(&floor_dir, "raw-floor", "wakeup");
    let (rt, mut allocations, cpus) = stack_rt_allocations_cpus(&cfg, &stack_dir);
    let rt_baselines = baseline_rt_allocations(&raw_dir, &floor_dir, &mut allocations);
    let stages = stage_rows(&stack_dir, &raw_dir);
    let p50 = ratio(e2e, raw, |s| s.p50);
    let chain_floor = hist(&chain_floor_dir, "raw-futex-clock", "e2e_latency");
    let hop_floor_us: std::collections::BTreeMap<String, runtime::timing::Summary> = [
        "futex-sensor",
        "futex-estimator",
        "futex-controller",
        "futex-allocator",
        "futex-clock",
    ]
    .iter()
    .filter_map(|r| {
        let s = hist(&chain_floor_dir, &format!("raw-{r}"), "hop")?;
        Some((r.trim_start_matches("futex-").to_string(), s))
    })
    .collect();
    let repeats = if opts.repeat > 1 {
        let main_round = repeat::RepeatRound::of(
            (1, String::new()),
            [e2e, raw, chain_floor].map(|s| s.map(ab::P50P99::from)),
            (
                outcome.report.deadline_misses,
                raw_deadline_misses(&raw_dir),
            ),
        );
        Some(repeat_rounds(
            &cfg,
            (&bins, &raw_bin),
            (&out, opts.repeat),
            main_round,
            &mut warnings,
        )?)
    } else {
        None
    };
    let recording = if opts.compare_recording {
        Some(compare_recording(
            &cfg,
            &bins,
            (&out, opts.rounds),
            (&stack_dir, &outcome.report),
            &mut warnings,
        )?)
    } else {
        None
    };
    let standby = if opts.compare_standby {
        Some(compare_standby(
            &cfg,
            &bins,
            (&out, opts.rounds),
            (&stack_dir, &outcome.report),
            &mut warnings,
        )?)
    } else {
        None
    };
    let result = BenchResult {
        cycles: opts.cycles,
        placement: opts.placement,
        realtime_requested: !opts.no_rt,
        cpus,
        e2e_latency_us: e2e,
        e2e_served_us: e2e_served,
        raw_chain_latency_us: raw,
        wakeup_floor_us: floor,
        tick_jitter_us: outcome.report.tick_jitter_us,
        raw_chain_tick_jitter_us: hist(&raw_dir, "raw-clock", "tick_jitter"),
        overhead_ratio_p50: p50,
        chain_floor_us: chain_floor,
        hop_floor_us,
        floor_ratio_p50: ratio(e2e, chain_floor, |s| s.p50),
        floor_ratio_p99: ratio(e2e, chain_floor, |s| s.p99),
        overhead_ratio_p99: ratio(e2e, raw, |s| s.p99),
        goal_p50_within_1_2x: p50.map(|r| r <= 1.2),
        deadline_misses: outcome.report.deadline_misses,
        missing_commands: outcome.report.missing_commands,
        raw_chain_deadline_misses: raw_deadline_misses(&raw_dir),
        stack_exit_code: outcome.exit_code,
        rt,
        rt_baselines,
        machine: machine(),
        build,
        memory,
        allocations,
        stages,
        repeats,
        recording,
        standby,
        warnings,
    };
    std::fs::write(
        out.join("bench.json"),
        serde_json::to_string_pretty(&result)? + "\n",
    )?;
    plot_percentiles(opts, &out, [&stack_dir, &raw_dir, &floor_dir]);
    Ok(result)
}

/// The raw chain's deadline misses (its clock's counters in `dir`).
fn raw_deadline_misses(dir: &Path) -> Option<u64> {
    read_counters(dir, "raw-clock")?
        .get("deadline_misses")?
        .as_u64()
}

/// Rounds `2..=rounds` of the chain floor, the raw chain and the stack
/// (`--repeat`, [`repeat`] for the order), after `main_round`.
fn repeat_rounds(
    cfg: &LaunchConfig,
    (bins, raw_bin): (&Path, &Path),
    (out, rounds): (&Path, u32),
    main_round: repeat::RepeatRound,
    warnings: &mut Vec<String>,
) -> anyhow::Result<repeat::Repeats> {
    let cycles = cfg.cycles();
    let mut runs = vec![main_round];
    for round in 2..=rounds {
        let name = format!("repeat-r{round}");
        let dir = out.join(&name);
        let mut stack = None;
        for chain in repeat::order(round) {
            let d = dir.join(chain.dir_name());
            eprintln!(
                "bench, repeat round {round} of {rounds}: {}, {cycles} cycles ({})",
                match chain {
                    repeat::Chain::Floor => "chain floor",
                    repeat::Chain::Raw => "raw iceoryx2 chain",
                    repeat::Chain::Stack => "the stack",
                },
                d.display()
            );
            let tagged = |w: Vec<String>| w.into_iter().map(|w| format!("{name}: {w}"));
            match chain {
                repeat::Chain::Floor => match run_futex_chain(raw_bin, &d, cfg, cycles) {
                    Ok(w) => warnings.extend(tagged(w)),
                    Err(e) => warnings.push(format!("{name}: {e:#}")),
                },
                repeat::Chain::Raw => match run_raw_chain(raw_bin, &d, cfg, cycles) {
                    Ok(w) => warnings.extend(tagged(w)),
                    Err(e) => warnings.push(format!("{name}: {e:#}")),
                },
                repeat::Chain::Stack => {
                    stack = Some(run_again(cfg, bins, &d, &name, warnings)?.report);
                }
            }
        }
        let stack_dir = dir.join("stack");
        let e2e = stack.as_ref().and_then(|r| primary_e2e(&stack_dir, r));
        let raw_dir = dir.join("raw");
        runs.push(repeat::RepeatRound::of(
            (round, name.clone()),
            [
                e2e,
                hist(&raw_dir, "raw-clock", "e2e_latency"),
                hist(&dir.join("chain-floor"), "raw-futex-clock", "e2e_latency"),
            ]
            .map(|s| s.map(ab::P50P99::from)),
            (
                stack.as_ref().map_or(0, |r| r.deadline_misses),
                raw_deadline_misses(&raw_dir),
            ),
        ));
    }
    Ok(repeat::Repeats::of(runs))
}

/// The recorder's CPU share of one CPU (`recorder.counters.json`).
fn recorder_cpu_share(dir: &Path) -> Option<f64> {
    let c = read_counters(dir, "recorder")?;
    let cpu = c.get("cpu_s")?.as_f64()?;
    let wall = c.get("wall_s")?.as_f64()?;
    (wall > 0.0).then(|| cpu / wall)
}

/// The stack once more, its recorder writing no `run.mcap`: the e2e
/// latency and the recorder's CPU with the recording and without; with
/// `rounds` > 1 both again in turns, and the noise ([`ab`]).
fn compare_recording(
    cfg: &LaunchConfig,
    bins: &Path,
    (out, rounds): (&Path, u32),
    (stack_dir, main): (&Path, &report::Report),
    warnings: &mut Vec<String>,
) -> anyhow::Result<result::RecordingAb> {
    let mut off = cfg.clone();
    off.record.mcap = false;
    let dir = out.join("stack-no-mcap");
    eprintln!(
        "bench, then: the stack without the MCAP recording, {} cycles",
        off.cycles()
    );
    let outcome = run_again(&off, bins, &dir, "no-mcap run", warnings)?;
    let mcap_bytes = recorder::recording::write::files(stack_dir)
        .iter()
        .filter_map(|p| std::fs::metadata(p).ok())
        .map(|m| m.len())
        .sum();
    let main_side = ab::Side {
        cfg,
        with: true,
        dir_name: "stack",
    };
    let other_side = ab::Side {
        cfg: &off,
        with: false,
        dir_name: "stack-no-mcap",
    };
    let rounds = ab_rounds(
        (&main_side, stack_dir, main),
        (&other_side, &dir, &outcome.report),
        (out, rounds, &primary_e2e),
        bins,
        warnings,
    )?;
    Ok(result::RecordingAb {
        e2e_on_us: primary_e2e(stack_dir, main),
        e2e_off_us: primary_e2e(&dir, &outcome.report),
        recorder_cpu_on: recorder_cpu_share(stack_dir),
        recorder_cpu_off: recorder_cpu_share(&dir),
        mcap_bytes,
        deadline_misses_off: outcome.report.deadline_misses,
        rounds,
    })
}

/// Round 1 of an A/B (the main run and the other, made already) and the
/// further rounds up to `rounds`, with their `figure` ([`ab`]).
fn ab_rounds(
    (main, main_dir, main_report): (&ab::Side, &Path, &report::Report),
    (other, other_dir, other_report): (&ab::Side, &Path, &report::Report),
    (out, rounds, figure): (&Path, u32, ab::Figure),
    bins: &Path,
    warnings: &mut Vec<String>,
) -> anyhow::Result<ab::AbRounds> {
    let mut runs = vec![
        ab::ab_run(1, main, (out, main_dir), main_report, figure),
        ab::ab_run(1, other, (out, other_dir), other_report, figure),
    ];
    runs.extend(ab::further_rounds(
        (main, other),
        rounds,
        out,
        figure,
        |cfg, dir| {
            let tag = dir
                .file_name()
                .map_or(String::new(), |n| n.to_string_lossy().into_owned());
            Ok(run_again(cfg, bins, dir, &tag, warnings)?.report)
        },
    )?);
    Ok(ab::AbRounds::of(rounds.max(1), runs))
}

/// The primary chain's own e2e latency: `e2e_primary` with the standby
/// on (its commands whether they served or not), `e2e_latency` without
/// (every one of its commands in time serves).
fn primary_e2e(dir: &Path, r: &report::Report) -> Option<runtime::timing::Summary> {
    hist(dir, "sim-hardware", "e2e_primary").or(r.e2e_latency_us)
}

/// A further stack run of `cfg` into `dir` (no plots), its warnings
/// added to `warnings` as `tag: ...`.
fn run_again(
    cfg: &LaunchConfig,
    bins: &Path,
    dir: &Path,
    tag: &str,
    warnings: &mut Vec<String>,
) -> anyhow::Result<supervisor::RunOutcome> {
    let outcome = supervisor::run(
        cfg,
        &supervisor::RunOpts {
            out: dir.to_path_buf(),
            bin_dir: Some(bins.to_path_buf()),
            plots: false,
        },
    )?;
    warnings.extend(
        outcome
            .report
            .warnings
            .iter()
            .map(|w| format!("{tag}: {w}")),
    );
    Ok(outcome)
}

/// The stack once more with `[redundancy] standby` the other way: the
/// e2e latency, deadline misses and CPU shares with the standby chain and
/// without; with `rounds` > 1 both again in turns, and the noise ([`ab`]).
fn compare_standby(
    cfg: &LaunchConfig,
    bins: &Path,
    (out, rounds): (&Path, u32),
    (main_dir, main): (&Path, &report::Report),
    warnings: &mut Vec<String>,
) -> anyhow::Result<result::StandbyAb> {
    let mut other = cfg.clone();
    other.redundancy.standby = !cfg.redundancy.standby;
    let dir = out.join(if other.redundancy.standby {
        "stack-standby"
    } else {
        "stack-no-standby"
    });
    eprintln!(
        "bench, then: the stack with the standby {}, {} cycles",
        if other.redundancy.standby {
            "on"
        } else {
            "off"
        },
        other.cycles()
    );
    let tag = if other.redundancy.standby {
        "standby run"
    } else {
        "no-standby run"
    };
    let outcome = run_again(&other, bins, &dir, tag, warnings)?;
    let other_name = dir
        .file_name()
        .map_or(String::new(), |n| n.to_string_lossy().into_owned());
    let main_side = ab::Side {
        cfg,
        with: cfg.redundancy.standby,
        dir_name: "stack",
    };
    let other_side = ab::Side {
        cfg: &other,
        with: other.redundancy.standby,
        dir_name: &other_name,
    };
    let rounds = ab_rounds(
        (&main_side, main_dir, main),
        (&other_side, &dir, &outcome.report),
        (out, rounds, &primary_e2e),
        bins,
        warnings,
    )?;
    let (on, on_dir, off, off_dir) = if cfg.redundancy.standby {
        (main, main_dir, &outcome.report, dir.as_path())
    } else {
        (&outcome.report, dir.as_path(), main, main_dir)
    };
    let cpu_share_on = result::cpu_shares(on_dir);
    let standby_cpu_share = cpu_share_on
        .iter()
        .filter(|(n, _)| shared_types::topology::process(n).is_some_and(|p| p.is_standby()))
        .map(|(_, s)| s)
        .sum();
    Ok(result::StandbyAb {
        main_run_standby: cfg.redundancy.standby,
        e2e_off_us: primary_e2e(off_dir, off),
        e2e_on_us: primary_e2e(on_dir, on),
        e2e_served_on_us: on.e2e_latency_us,
        standby_served: on.redundancy["served_by"][1].as_u64(),
        deadline_misses_off: off.deadline_misses,
        deadline_misses_on: on.deadline_misses,
        cpu_share_off: result::cpu_shares(off_dir),
        cpu_share_on,
        standby_cpu_share,
        rounds,
    })
}

/// The launch configuration of the three runs: the placement, SCHED_OTHER
/// with `--no-rt`, `cycles` ms, validated.
fn bench_config(cfg: &LaunchConfig, opts: &BenchOpts) -> anyhow::Result<LaunchConfig> {
    let mut cfg = cfg.clone();
    apply_placement(&mut cfg, opts.placement, runtime::rt::cpu_count());
    if opts.no_rt {
        apply_no_rt(&mut cfg);
    }
    cfg.run.duration_s = opts.cycles as f64 / 1000.0;
    cfg.validate()?;
    cfg.processes.validate(runtime::rt::cpu_count())?;
    Ok(cfg)
}

/// `DIR/bench-percentiles.svg`: the three latency distributions.
fn plot_percentiles(opts: &BenchOpts, out: &Path, [stack_dir, raw_dir, floor_dir]: [&PathBuf; 3]) {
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
}
