//! `stillwater-raw-hop`: the baselines of `stillwater bench`.
//!
//! - `--role clock|sensor|estimator|controller|allocator`: a raw iceoryx2
//!   chain with the stack's processes, hops, services and sample types
//!   (`RawHw` → `SenseSample` → `EstState` → `TorqueCmd` → `WinchCmd` →
//!   back to the clock), event-driven the same way ([`runtime::ipc`]
//!   ports, [`runtime::run_loop`] in the relays), doing no work: a relay
//!   copies its input's header into a default output sample and publishes.
//!   The clock ticks on absolute 1 kHz deadlines exactly like
//!   sim-hardware, publishes `RawHw` (`origin_ns` = its wake-up) and
//!   records `e2e_latency` on the arrival of the `WinchCmd` of that cycle,
//!   and its `tick_jitter`.
//! - `--role floor`: the scheduling floor, an absolute-deadline 1 kHz
//!   sleeper (what cyclictest measures): `wakeup` = actual minus ideal
//!   wake-up.
//!
//! Each role applies its RT settings (`--priority`, `--cpus`,
//! `--mlockall`; `RUN_DIR/raw-ROLE.rt.json`), writes `RUN_DIR/raw-ROLE.ready`
//! (its pid) once its ports exist, and at the end `raw-ROLE.<hist>.hgrm`,
//! `raw-ROLE.hist.json` and `raw-ROLE.counters.json` (with
//! `allocations_after_warmup`). The clock and the floor end by themselves
//! after `--cycles`; relays on SIGTERM/SIGINT.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use clap::{Parser, ValueEnum};
use iceoryx2::prelude::ZeroCopySend;
use runtime::clock::{age_ns, monotonic_ns, sleep_until_ns, Wake};
use runtime::cycle::{run_loop, Control, LoopSettings, WakeReason};
use runtime::rt::RtSettings;
use runtime::shutdown::shutdown_requested;
use runtime::{IpcNode, Served, StageTimers};
use shared_types::services::{CTRL_TORQUE, EST_STATE, HW_RAW, HW_WINCH_CMD, SENSE_SAMPLE};
use shared_types::{EstState, HasHeader, RawHw, SenseSample, TorqueCmd, WinchCmd, PERIOD_NS};

runtime::count_allocations!();

/// How long the clock waits for the chain to connect.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(5);

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Role {
    Clock,
    Sensor,
    Estimator,
    Controller,
    Allocator,
    Floor,
}

impl Role {
    fn name(self) -> &'static str {
        match self {
            Role::Clock => "clock",
            Role::Sensor => "sensor",
            Role::Estimator => "estimator",
            Role::Controller => "controller",
            Role::Allocator => "allocator",
            Role::Floor => "floor",
        }
    }
}

/// A baseline process of `stillwater bench` (a raw iceoryx2 chain, or the
/// scheduling floor); normally started by the bench.
#[derive(Debug, Parser)]
#[command(name = "stillwater-raw-hop")]
struct Args {
    /// What this process is.
    #[arg(long, value_enum)]
    role: Role,
    /// Where ready, RT report, histograms and counters go.
    #[arg(long)]
    run_dir: PathBuf,
    /// The iceoryx2 prefix (chain roles).
    #[arg(long, env = runtime::ipc::PREFIX_ENV, default_value = "swraw_")]
    prefix: String,
    /// Cycles to tick (clock, floor).
    #[arg(long, default_value_t = 10_000)]
    cycles: u64,
    /// SCHED_FIFO priority; 0: SCHED_OTHER.
    #[arg(long, default_value_t = 0)]
    priority: u8,
    /// CPUs to run on, comma-separated; empty: any.
    #[arg(long, value_delimiter = ',')]
    cpus: Vec<usize>,
    /// mlockall(MCL_CURRENT|MCL_FUTURE).
    #[arg(long)]
    mlockall: bool,
    /// End-to-end deadline (µs) for the clock's deadline misses.
    #[arg(long, default_value_t = 800)]
    deadline_us: u64,
}

fn main() -> ExitCode {
    let args = Args::parse();
    runtime::main_support::init_logging();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("stillwater-raw-hop ({}): error: {e:#}", args.role.name());
            ExitCode::FAILURE
        }
    }
}

fn file(dir: &Path, role: Role, suffix: &str) -> PathBuf {
    dir.join(format!("raw-{}.{suffix}", role.name()))
}

fn write_json(dir: &Path, role: Role, suffix: &str, v: &serde_json::Value) -> anyhow::Result<()> {
    std::fs::write(
        file(dir, role, suffix),
        serde_json::to_string_pretty(v)? + "\n",
    )?;
    Ok(())
}

fn run(a: &Args) -> anyhow::Result<()> {
    if let Err(e) = runtime::parent::die_with_parent() {
        if matches!(e, runtime::parent::ParentError::Orphaned { .. }) {
            anyhow::bail!("{e}");
        }
    }
    std::fs::create_dir_all(&a.run_dir)?;
    let rt = runtime::rt::apply(&RtSettings {
        priority: (a.priority > 0).then_some(a.priority),
        cpus: a.cpus.clone(),
        mlockall: a.mlockall,
        prefault_stack_kib: 256,
    });
    write_json(&a.run_dir, a.role, "rt.json", &serde_json::to_value(&rt)?)?;
    runtime::shutdown::install();
    let name = format!("raw-{}", a.role.name());
    match a.role {
        Role::Floor => floor(a, &name),
        Role::Clock => clock(a, &name),
        Role::Sensor => relay::<RawHw, SenseSample>(a, &name, HW_RAW, SENSE_SAMPLE),
        Role::Estimator => relay::<SenseSample, EstState>(a, &name, SENSE_SAMPLE, EST_STATE),
        Role::Controller => relay::<EstState, TorqueCmd>(a, &name, EST_STATE, CTRL_TORQUE),
        Role::Allocator => relay::<TorqueCmd, WinchCmd>(a, &name, CTRL_TORQUE, HW_WINCH_CMD),
    }
}

fn ready(a: &Args) -> anyhow::Result<()> {
    let p = file(&a.run_dir, a.role, "ready");
    let tmp = a.run_dir.join(format!(".raw-{}.ready.tmp", a.role.name()));
    std::fs::write(&tmp, format!("{}\n", std::process::id()))?;
    std::fs::rename(tmp, p)?;
    Ok(())
}

fn finish(
    a: &Args,
    name: &str,
    timers: &StageTimers,
    counters: serde_json::Value,
) -> anyhow::Result<()> {
    runtime::alloc_count::freeze();
    timers.write_histograms(&a.run_dir, name)?;
    let mut c = counters;
    runtime::alloc_count::annotate(&mut c);
    write_json(&a.run_dir, a.role, "counters.json", &c)
}

/// The scheduling floor: wake-up latency of an absolute-deadline sleeper.
fn floor(a: &Args, name: &str) -> anyhow::Result<()> {
    let mut timers = StageTimers::new()?;
    let wakeup = timers.add("wakeup")?;
    ready(a)?;
    let start = monotonic_ns() + PERIOD_NS;
    let mut k = 0u64;
    let mut overruns = 0u64;
    while k < a.cycles && !shutdown_requested() {
        let t_k = start + k * PERIOD_NS;
        if sleep_until_ns(t_k) == Wake::Interrupted {
            continue;
        }
        let now = monotonic_ns();
        timers.record(wakeup, age_ns(now, t_k));
        timers.record_arrival(now);
        if now >= t_k + PERIOD_NS {
            overruns += 1;
        }
        k += 1;
    }
    finish(
        a,
        name,
        &timers,
        serde_json::json!({ "cycles": k, "overruns": overruns }),
    )
}

/// The raw chain's clock: ticks like sim-hardware, publishes `RawHw`,
/// waits for the `WinchCmd` of the cycle until the next tick.
fn clock(a: &Args, name: &str) -> anyhow::Result<()> {
    let node = IpcNode::new(name, Some(&a.prefix))?;
    let mut raw_out = node.output::<RawHw>(HW_RAW)?;
    raw_out.set_epoch(runtime::ipc::new_epoch());
    let cmd_in = node.input::<WinchCmd>(HW_WINCH_CMD)?;
    let mut timers = StageTimers::new()?;
    let jitter = timers.add("tick_jitter")?;
    let e2e = timers.add("e2e_latency")?;
    ready(a)?;

    let t0 = monotonic_ns();
    loop {
        if raw_out.number_of_subscribers() > 0
            && raw_out.number_of_listeners() > 0
            && cmd_in.number_of_publishers() > 0
            && cmd_in.number_of_notifiers() > 0
        {
            break;
        }
        if shutdown_requested() {
            return finish(a, name, &timers, serde_json::json!({ "cycles": 0 }));
        }
        if age_ns(monotonic_ns(), t0) > CONNECT_TIMEOUT.as_nanos() as u64 {
            anyhow::bail!("the raw chain did not connect within {CONNECT_TIMEOUT:?}");
        }
        std::thread::sleep(Duration::from_millis(10));
    }

    let deadline_ns = a.deadline_us * 1_000;
    let (mut cycles, mut misses, mut missing, mut overruns, mut errors) =
        (0u64, 0u64, 0u64, 0u64, 0u64);
    let start = monotonic_ns() + PERIOD_NS;
    let mut k = 0u64;
    while k < a.cycles && !shutdown_requested() {
        let t_k = start + k * PERIOD_NS;
        if sleep_until_ns(t_k) == Wake::Interrupted {
            continue;
        }
        let now = monotonic_ns();
        let t_next = t_k + PERIOD_NS;
        timers.record(jitter, age_ns(now, t_k));
        timers.record_arrival(now);
        if now >= t_next {
            overruns += 1;
        }
        let mut raw = RawHw::default();
        raw.header.cycle = k;
        raw.header.origin_ns = now;
        let stamp = monotonic_ns();
        if raw_out.publish_stamped(raw, stamp).is_err() {
            errors += 1;
        }
        timers.record(StageTimers::OUTPUT_AGE, age_ns(stamp, now));
        cycles += 1;
        let mut got = false;
        // The same precise wait as sim-hardware's clock.
        let end = cmd_in.serve_until(t_next, || {
            match cmd_in.drain_latest() {
                Ok(Some(cmd)) => {
                    let t_a = monotonic_ns();
                    let age = age_ns(t_a, cmd.header.origin_ns);
                    timers.record(StageTimers::INPUT_AGE, age);
                    if cmd.header.cycle == k {
                        timers.record(e2e, age);
                        if age > deadline_ns {
                            misses += 1;
                        }
                        got = true;
                    }
                }
                Ok(None) => {}
                Err(_) => errors += 1,
            }
            got
        });
        if let Served::WaitFailed(_) = end {
            errors += 1;
        }
        if !got {
            missing += 1;
            misses += 1;
        }
        k += 1;
    }
    let counters = serde_json::json!({
        "cycles": cycles,
        "deadline_misses": misses,
        "missing_commands": missing,
        "overruns": overruns,
        "errors": errors,
        "lost": cmd_in.counters().lost(),
    });
    finish(a, name, &timers, counters)
}

/// A relay: the input's header into a default output sample, published.
fn relay<In, Out>(
    a: &Args,
    name: &str,
    input: &'static str,
    output: &'static str,
) -> anyhow::Result<()>
where
    In: std::fmt::Debug + Copy + ZeroCopySend + HasHeader + 'static,
    Out: std::fmt::Debug + Copy + ZeroCopySend + HasHeader + Default + 'static,
{
    let node = IpcNode::new(name, Some(&a.prefix))?;
    let input = node.input::<In>(input)?;
    let mut out = node.output::<Out>(output)?;
    out.set_epoch(runtime::ipc::new_epoch());
    let mut timers = StageTimers::new()?;
    ready(a)?;
    let (mut cycles, mut errors) = (0u64, 0u64);
    let settings = LoopSettings::new(Duration::from_nanos(5 * PERIOD_NS));
    let exit = run_loop(&[&input], settings, |why| {
        if let WakeReason::Input(_) = why {
            match input.drain_latest() {
                Ok(Some(s)) => {
                    let now = monotonic_ns();
                    timers.record_arrival(now);
                    timers.record(StageTimers::INPUT_AGE, age_ns(now, s.header().origin_ns));
                    let mut o = Out::default();
                    *o.header_mut() = *s.header();
                    if out.publish_stamped(o, monotonic_ns()).is_err() {
                        errors += 1;
                    }
                    cycles += 1;
                }
                Ok(None) => {}
                Err(_) => errors += 1,
            }
        }
        Control::Continue
    });
    let counters = serde_json::json!({
        "cycles": cycles,
        "errors": errors,
        "lost": input.counters().lost(),
        "input": input.counters(),
    });
    finish(a, name, &timers, counters)?;
    exit?;
    Ok(())
}
