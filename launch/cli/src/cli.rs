//! The command line of `stillwater`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use clap::{Args, Parser, Subcommand};

use launch_config::{ConfigError, LaunchConfig, DEFAULT_TOML};
use launch_lockstep as sim;
use launch_report::metrics::{self, Metrics};
use launch_report::{plots, report};
use launch_supervisor as supervisor;
use recorder::trace::{TraceRow, TraceWriter};

use crate::progress::Progress;

/// stillwater: the real-time control stack of a cable-driven underwater
/// camera stabilizer.
#[derive(Debug, Parser)]
#[command(name = "stillwater", version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run the five stages in lockstep on a simulated clock, faster than
    /// real time and bit-for-bit repeatable; write a trace, metrics and plots.
    Sim(SimArgs),
    /// Run the real-time process stack (recorder, sensor, estimator,
    /// controller, allocator, then sim-hardware as the clock) for the
    /// scenario's duration; write the trace, histograms, report.json and
    /// plots into --out, print the latency and tracking table.
    Run(RunArgs),
    /// Print the table of a finished run directory and render its plots again.
    Report(ReportArgs),
    /// Replay a run's recording through the stages again (lockstep, the
    /// same stage code) and compare every sample with the recorded one.
    Replay(crate::replay::ReplayArgs),
    /// Benchmark the stack's end-to-end latency against a raw iceoryx2
    /// chain of the same hops and the scheduling floor, one after the
    /// other with the same placement and priorities; write DIR/bench.json.
    ///
    /// Every binary it measures is of its own build, found beside it
    /// (bench.json's `build`, named in the table's first line):
    /// `scripts/pgo-build` makes the profile-guided one, run as
    /// `target/pgo/release/stillwater bench`.
    Bench(BenchArgs),
    /// Print the embedded default launch file (every key, with its default).
    DefaultLaunch,
    /// Send a signal to one process of a running `stillwater run` (fault
    /// injection by hand; the supervisor detects it and restarts it).
    Inject(InjectArgs),
    /// Point the running platform: world-hold, carrier-hold, track-sine,
    /// park, unpark, status (one command, its answer; exit 0 accepted,
    /// 3 refused, 2 bad usage, 1 no answer within a second).
    Cmd(crate::operate::CmdArgs),
    /// A live monitor of a running stack (q quits; --once --json: one
    /// snapshot as JSON).
    Top(launch_monitor::TopArgs),
    /// Calibrate the IMUs: hold the platform still at home on a catamaran
    /// at rest (the simulated hardware of the launch file, at the dock) and
    /// print the `[sensor]` offsets of both gyros and accelerometers, to
    /// paste into the launch file (docs/model.md, "Calibration").
    Calibrate(CalibrateArgs),
}

#[derive(Debug, Args)]
pub struct CalibrateArgs {
    #[command(flatten)]
    pub launch: LaunchArgs,
    /// Seconds at the start of the still period that are left out (the
    /// platform settles).
    #[arg(long, default_value_t = 2.0)]
    pub settle: f64,
    /// Also write the `[sensor]` lines into this file.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print the calibration as JSON instead of TOML.
    #[arg(long)]
    pub json: bool,
}

/// Options shared by every command that reads a launch file.
#[derive(Debug, Clone, Args)]
pub struct LaunchArgs {
    /// Launch file (TOML). Without it, the embedded default: the paper's
    /// Section V set-up with waves and catamaran motion on.
    pub launch: Option<PathBuf>,
    /// Override a launch-file key by its dotted path, e.g.
    /// `--set waves.gain=0 --set sensors.ideal=true`. Repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Length of the scenario in seconds (sets `run.duration_s`).
    #[arg(long, allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// Seed of the waves and sensor errors (sets `run.seed`).
    #[arg(long)]
    pub seed: Option<u64>,
}

#[derive(Debug, Args)]
pub struct SimArgs {
    #[command(flatten)]
    pub launch: LaunchArgs,
    /// Reference to follow (sets `reference.scenario`).
    #[arg(long, value_parser = ["sine", "step", "hold", "world-hold"])]
    pub scenario: Option<String>,
    /// Control law (sets `controller.kind`).
    #[arg(long, value_parser = ["digftsmc", "gftsmc", "smc"])]
    pub controller: Option<String>,
    /// Run all three controllers on the same disturbance and print one table.
    #[arg(long, conflicts_with = "controller")]
    pub compare: bool,
    /// Output directory (created if needed).
    #[arg(long)]
    pub out: PathBuf,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// A fault of a simulated sensor, in scenario time: `stop gyro_p @4s`,
    /// `stick accel_o @4s for 2s`, `jump gyro_o @4s by 0.5` (°/s, m/s², m
    /// or °); sensors gyro_p, accel_p, gyro_o, accel_o, encoder_0..3,
    /// heading (appended to the launch file's `[[sim.sensor_faults]]`).
    /// Repeatable.
    #[arg(long = "fault", value_name = "FAULT")]
    pub faults: Vec<String>,
}

#[derive(Debug, Args)]
pub struct RunArgs {
    #[command(flatten)]
    pub launch: LaunchArgs,
    /// Run directory (created): launch.toml, NAME.log, histograms,
    /// counters, trace.csv, report.json, plots.
    #[arg(long)]
    pub out: PathBuf,
    /// Skip the SVG plots.
    #[arg(long)]
    pub no_plots: bool,
    /// Run until SIGTERM or SIGINT (the normal end: exit 0 with a report),
    /// in the operator's modes, starting in world-hold at
    /// reference.hold_deg (sets run.until_stopped; docs/operating.md).
    #[arg(long)]
    pub until_stopped: bool,
    /// A planned fault, in scenario time, e.g. `kill controller @5s`,
    /// `stop estimator @8s for 300ms`, `stall @4s for 30ms` (every stage of
    /// the chain stopped at once), `kill-supervisor @6s` (appended to
    /// the launch file's `[[faults]]`); or of a simulated sensor, as for
    /// `stillwater sim`: `stop gyro_p @4s`, `jump gyro_o @4s by 0.5`.
    /// Repeatable.
    #[arg(long = "fault", value_name = "FAULT")]
    pub faults: Vec<String>,
}

#[derive(Debug, Args)]
pub struct InjectArgs {
    /// The process: sim-hardware, sensor, estimator, controller, allocator, recorder.
    pub name: String,
    /// The signal.
    #[arg(long, value_parser = ["KILL", "STOP", "CONT", "TERM"])]
    pub signal: String,
    /// The run directory of the running stack (its supervisor.json);
    /// default: the newest run registered in /tmp/stillwater-runs/.
    #[arg(long)]
    pub run: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct BenchArgs {
    #[command(flatten)]
    pub launch: LaunchArgs,
    /// 1 ms cycles of each run (stack, raw chain, floor).
    #[arg(long, default_value_t = 100_000)]
    pub cycles: u64,
    /// CPUs of the five processes: same-core (all on the last CPU),
    /// spread (sim-hardware and sensor on CPU 0, the rest on CPU 1), auto
    /// (the launch file's own).
    #[arg(long, value_enum, default_value_t = launch_bench::Placement::Auto)]
    pub placement: launch_bench::Placement,
    /// SCHED_OTHER and no mlockall for all five and the baselines.
    #[arg(long)]
    pub no_rt: bool,
    /// Output directory (created): bench.json, bench-percentiles.svg, and
    /// the runs in floor/, raw/, stack/.
    #[arg(long)]
    pub out: PathBuf,
    /// Then run the stack once more without the MCAP recording
    /// (`record.mcap = false`, into stack-no-mcap/) and compare its e2e
    /// latency and the recorder's CPU with the main run's.
    #[arg(long)]
    pub compare_recording: bool,
    /// Then run the stack once more with `[redundancy] standby` the other
    /// way (into stack-standby/ or stack-no-standby/) and compare the e2e
    /// latency, the deadline misses and every process's CPU share with
    /// the standby chain and without.
    #[arg(long)]
    pub compare_standby: bool,
    /// With --compare-recording or --compare-standby: run each side N
    /// times, in turns (A B, B A, A B, ...), and set the cost (the
    /// difference of the medians) against the noise (the spread of one
    /// side's runs) in bench.json's `rounds`.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=20))]
    pub rounds: u32,
    /// Measure the chain floor, the raw chain and the stack N times in all,
    /// in turns (into repeat-rR/), and give each round's stack / raw chain
    /// and stack / chain floor with their medians and ranges in
    /// bench.json's `repeats`: the ratios with the host's noise beside
    /// them.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=20))]
    pub repeat: u32,
}

#[derive(Debug, Args)]
pub struct ReportArgs {
    /// A run directory written by `stillwater run`.
    pub dir: PathBuf,
}

impl LaunchArgs {
    /// The `--set` list with the dedicated flags appended (they win).
    pub fn all_sets(&self, extra: &[(&str, Option<String>)]) -> Vec<String> {
        let mut sets = self.sets.clone();
        if let Some(d) = self.duration {
            sets.push(format!("run.duration_s={d:?}"));
        }
        if let Some(s) = self.seed {
            sets.push(format!("run.seed={s}"));
        }
        for (k, v) in extra {
            if let Some(v) = v {
                sets.push(format!("{k}=\"{v}\""));
            }
        }
        sets
    }

    /// Load and validate the launch configuration.
    pub fn load(&self, extra: &[(&str, Option<String>)]) -> Result<LaunchConfig, ConfigError> {
        let sets = self.all_sets(extra);
        match &self.launch {
            None => LaunchConfig::load(None, &sets),
            Some(p) => {
                let text = std::fs::read_to_string(p).map_err(|e| {
                    ConfigError::Overlay(launch_config::overlay::OverlayError::Parse {
                        source: p.display().to_string(),
                        message: format!("cannot read: {e}"),
                    })
                })?;
                LaunchConfig::load(Some((p.as_path(), &text)), &sets)
            }
        }
    }
}

/// The result of one lockstep scenario.
pub struct SimOutcome {
    pub rows: Vec<TraceRow>,
    pub metrics: Metrics,
}

/// Run one lockstep scenario of `cfg` and write its outputs into `out`.
pub fn sim_once(cfg: &LaunchConfig, out: &Path, progress: bool) -> anyhow::Result<SimOutcome> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let bar = Progress::new(cfg.cycles(), progress);
    let t0 = Instant::now();
    let launch_toml = toml::to_string(cfg)?;
    recorder::recording::write::remove_all(out).with_context(|| {
        format!(
            "removing the recording of an earlier run in {}",
            out.display()
        )
    })?;
    let mut recording = if cfg.record.mcap {
        let clock = recorder::recording::Clock::simulated_from_now();
        let ctx = recorder::recording::context(
            &launch_toml,
            "sim",
            "",
            runtime::machine::machine().pairs(),
            &clock,
        );
        let w = recorder::recording::RunWriter::create(out, cfg.record.settings(), ctx)?;
        Some((w, clock))
    } else {
        None
    };
    let (rows, counters) = sim::run_with(
        cfg,
        |n| bar.inc(n),
        |s| {
            if let Some((w, clock)) = recording.as_mut() {
                sim::record(w, clock, s)?;
            }
            Ok(())
        },
    )?;
    if let Some((w, _)) = recording {
        w.finish()?;
    }
    let wall_s = t0.elapsed().as_secs_f64();
    bar.finish();
    let mut w = TraceWriter::create(&out.join("trace.csv"))?;
    for r in &rows {
        w.push(r)?;
    }
    w.finish()?;
    let m = metrics::of_launch(&rows, cfg, wall_s, counters.cycles);
    let mut json = serde_json::to_value(&m)?;
    json["counters"] = serde_json::to_value(counters)?;
    std::fs::write(
        out.join("metrics.json"),
        serde_json::to_string_pretty(&json)? + "\n",
    )?;
    std::fs::write(out.join("launch.toml"), launch_toml)?;
    let title = format!(
        "{} / {}",
        cfg.reference.scenario.name(),
        cfg.controller.kind.name()
    );
    plots::plot_run(&rows, out, &title)?;
    Ok(SimOutcome { rows, metrics: m })
}

/// `stillwater sim`.
pub fn cmd_sim(a: &SimArgs) -> anyhow::Result<i32> {
    let extra = [
        ("reference.scenario", a.scenario.clone()),
        ("controller.kind", a.controller.clone()),
    ];
    let mut cfg = match a.launch.load(&extra) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("stillwater: launch configuration refused: {e}");
            return Ok(e.exit_code());
        }
    };
    if let Err(e) = launch_config::faults::add_cli(&mut cfg, &a.faults, false) {
        eprintln!("stillwater: launch configuration refused: {e}");
        return Ok(2);
    }
    let progress = !a.quiet;
    if !a.compare {
        let o = sim_once(&cfg, &a.out, progress)?;
        print!("{}", metrics::summary_table(&o.metrics));
        println!("wrote {}", a.out.display());
        return Ok(0);
    }
    let mut outcomes = Vec::new();
    for kind in controller::Kind::ALL {
        let mut c = cfg.clone();
        c.controller.kind = kind;
        let o = sim_once(&c, &a.out.join(kind.name()), progress)?;
        outcomes.push((kind.name(), o));
    }
    let ms: Vec<Metrics> = outcomes.iter().map(|(_, o)| o.metrics.clone()).collect();
    std::fs::write(
        a.out.join("compare.json"),
        serde_json::to_string_pretty(&ms)? + "\n",
    )?;
    let runs: Vec<(&str, &[TraceRow])> = outcomes
        .iter()
        .map(|(n, o)| (*n, o.rows.as_slice()))
        .collect();
    plots::plot_compare(&runs, &a.out)?;
    print!("{}", metrics::compare_table(&ms));
    println!("wrote {}", a.out.display());
    Ok(0)
}

/// `stillwater run`.
pub fn cmd_run(a: &RunArgs) -> anyhow::Result<i32> {
    // Everything is validated before anything starts.
    let mut launch = a.launch.clone();
    if a.until_stopped {
        launch.sets.push("run.until_stopped=true".into());
    }
    let mut cfg = match launch.load(&[]) {
        Ok(c) => c.effective(),
        Err(e) => {
            eprintln!("stillwater: launch configuration refused: {e}");
            return Ok(e.exit_code());
        }
    };
    let n_cli = match launch_config::faults::add_cli(&mut cfg, &a.faults, true) {
        Ok(n) => n,
        Err(e) => {
            eprintln!("stillwater: launch configuration refused: {e}");
            return Ok(2);
        }
    };
    if let Err(e) = launch_config::faults::plan(&cfg.faults, n_cli, cfg.run.duration_s) {
        eprintln!("stillwater: launch configuration refused: {e}");
        return Ok(2);
    }
    let opts = supervisor::RunOpts {
        out: a.out.clone(),
        bin_dir: None,
        plots: !a.no_plots,
    };
    let o = supervisor::run(&cfg, &opts)?;
    if !o.log_warnings.is_empty() {
        println!("warnings in the process logs:");
        const MAX: usize = 40;
        for l in o.log_warnings.iter().take(MAX) {
            println!("  {l}");
        }
        if o.log_warnings.len() > MAX {
            println!(
                "  ... {} more in {}/*.log",
                o.log_warnings.len() - MAX,
                a.out.display()
            );
        }
    }
    print!("{}", report::table(&o.report));
    for w in &o.report.warnings {
        println!("WARNING: {w}");
    }
    println!("wrote {}", a.out.display());
    Ok(o.exit_code)
}

/// `stillwater bench`.
pub fn cmd_bench(a: &BenchArgs) -> anyhow::Result<i32> {
    let cfg = match a.launch.load(&[]) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("stillwater: launch configuration refused: {e}");
            return Ok(e.exit_code());
        }
    };
    if a.cycles < 1000 {
        eprintln!("stillwater: --cycles must be at least 1000");
        return Ok(2);
    }
    if a.rounds > 1 && !(a.compare_recording || a.compare_standby) {
        eprintln!("stillwater: --rounds needs --compare-recording or --compare-standby");
        return Ok(2);
    }
    let opts = launch_bench::BenchOpts {
        cycles: a.cycles,
        placement: a.placement,
        no_rt: a.no_rt,
        out: a.out.clone(),
        bin_dir: None,
        compare_recording: a.compare_recording,
        compare_standby: a.compare_standby,
        rounds: a.rounds,
        repeat: a.repeat,
    };
    let r = launch_bench::run(&cfg, &opts)?;
    print!("{}", launch_bench::table(&r));
    println!("wrote {}", a.out.join("bench.json").display());
    let ok = r.stack_exit_code == 0 && r.e2e_latency_us.is_some();
    Ok(if ok { 0 } else { 1 })
}

/// The launch configuration of the run in `dir`: its `launch.toml`, else
/// the one its recording holds.
fn run_config(dir: &Path) -> anyhow::Result<LaunchConfig> {
    let path = dir.join("launch.toml");
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(_) => {
            let files = recorder::recording::write::files(dir);
            let Some(first) = files.first() else {
                anyhow::bail!(
                    "{}: no launch.toml and no recording: not a run directory",
                    dir.display()
                );
            };
            let rec = recorder::recording::read::read_file(first, &[])?;
            rec.metadata
                .get("launch")
                .and_then(|m| m.get("toml"))
                .cloned()
                .with_context(|| format!("{}: no launch metadata", first.display()))?
        }
    };
    LaunchConfig::load(Some((path.as_path(), &text)), &[])
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

/// `stillwater report DIR`: the run's table and plots again, the tracking
/// figures computed afresh from its recording (or `trace.csv`). A run
/// without `report.json` (its supervisor did not finish) or a lockstep
/// run is reported from what it left.
pub fn cmd_report(a: &ReportArgs) -> anyhow::Result<i32> {
    let cfg = run_config(&a.dir)?;
    let title = format!(
        "run {} / {}",
        cfg.reference.scenario.name(),
        cfg.controller.kind.name()
    );
    let until_stopped = cfg.run.until_stopped;
    let mut warnings = Vec::new();
    let tracking = report::tracking(&a.dir, &cfg, &mut warnings);
    if a.dir.join("report.json").exists() {
        let mut r = report::read(&a.dir)?;
        if !tracking.is_null() {
            r.tracking = tracking;
        }
        print!("{}", report::table(&r));
        warnings.extend(r.warnings.iter().cloned());
    } else if a.dir.join("metrics.json").exists() {
        // a lockstep run: its metrics from its rows
        let l = launch_report::rows::load(&a.dir, false).map_err(|e| anyhow::anyhow!(e))?;
        let m = metrics::of_launch(&l.rows, &cfg, cfg.run.duration_s, l.rows.len() as u64);
        print!("{}", metrics::summary_table(&m));
        for w in l.damage.iter() {
            println!("WARNING: recording not read whole: {w}");
        }
        let files = plots::plot_run(&l.rows, &a.dir, cfg.reference.scenario.name())?;
        println!("wrote {} plots into {}", files.len(), a.dir.display());
        return Ok(0);
    } else {
        warnings.push(format!(
            "{}: no report.json (the run did not finish): the report of what it left",
            a.dir.display()
        ));
        let r = report::collect(
            &a.dir,
            &cfg,
            "",
            &std::collections::BTreeMap::new(),
            warnings,
        );
        print!("{}", report::table(&r));
        warnings = r.warnings;
    }
    let (files, warns) = report::render_plots(&a.dir, &title, until_stopped);
    for w in warnings.iter().chain(&warns) {
        println!("WARNING: {w}");
    }
    println!("wrote {} plots into {}", files.len(), a.dir.display());
    Ok(0)
}

/// `stillwater inject NAME --signal SIG [--run DIR]`.
pub fn cmd_inject(a: &InjectArgs) -> anyhow::Result<i32> {
    let dir = match &a.run {
        Some(d) => d.clone(),
        None => match supervisor::newest_registered_run() {
            Some(d) => d,
            None => {
                eprintln!(
                    "stillwater: no running stack registered in {} (give --run DIR)",
                    supervisor::RUNS_REGISTRY
                );
                return Ok(1);
            }
        },
    };
    let sig = match a.signal.as_str() {
        "KILL" => nix::sys::signal::Signal::SIGKILL,
        "STOP" => nix::sys::signal::Signal::SIGSTOP,
        "CONT" => nix::sys::signal::Signal::SIGCONT,
        _ => nix::sys::signal::Signal::SIGTERM,
    };
    match supervisor::inject(&dir, &a.name, sig) {
        Ok(pid) => {
            println!(
                "sent SIG{} to {} (pid {pid}) of {}",
                a.signal,
                a.name,
                dir.display()
            );
            Ok(0)
        }
        Err(e) => {
            eprintln!("stillwater: inject: {e:#}");
            Ok(1)
        }
    }
}

/// `stillwater calibrate`: the still period lasts `--duration` (default
/// 30 s).
pub fn cmd_calibrate(a: &CalibrateArgs) -> anyhow::Result<i32> {
    let cfg = match a.launch.load(&[]) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("stillwater: launch configuration refused: {e}");
            return Ok(e.exit_code());
        }
    };
    let duration = a.launch.duration.unwrap_or(30.0);
    let cal = match sim::calibrate::calibrate(&cfg, duration, a.settle) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("stillwater: calibrate: {e:#}");
            return Ok(2);
        }
    };
    let text = cal.to_toml();
    if let Some(p) = &a.out {
        std::fs::write(p, &text).with_context(|| format!("writing {}", p.display()))?;
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&cal)?);
    } else {
        print!("{text}");
    }
    Ok(0)
}

/// Run the command line; returns the process exit code.
pub fn main_with(cli: Cli) -> anyhow::Result<i32> {
    match cli.command {
        Command::Sim(a) => cmd_sim(&a),
        Command::Run(a) => cmd_run(&a),
        Command::Report(a) => cmd_report(&a),
        Command::Replay(a) => crate::replay::cmd_replay(&a),
        Command::Bench(a) => cmd_bench(&a),
        Command::Inject(a) => cmd_inject(&a),
        Command::Cmd(a) => crate::operate::cmd_cmd(&a),
        Command::Top(a) => launch_monitor::cmd_top(&a),
        Command::Calibrate(a) => cmd_calibrate(&a),
        Command::DefaultLaunch => {
            print!("{DEFAULT_TOML}");
            Ok(0)
        }
    }
}
