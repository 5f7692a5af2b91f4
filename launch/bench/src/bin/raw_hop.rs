//! `stillwater-raw-hop`: the baselines of `stillwater bench`.
//!
//! - `--role clock|sensor|estimator|controller|allocator`: a raw iceoryx2
//!   chain with the stack's processes, hops, services and sample types
//!   (`RawHw` → `SenseSample` → `EstState` → `TorqueCmd` → `WinchCmd` →
//!   back to the clock), event-driven the same way ([`runtime::ipc`]
//!   ports, [`runtime::run_loop`] in the relays), doing no work: a relay
//!   copies its input's header into a default output sample and publishes.
//!   With `--loan-lead-us` (the bench passes the stage's
//!   `warm_lead_us`) it loans that sample in the slack before its input
//!   is due, as the stage does in its warm-up.
//!   The clock is the stack's own tick loop (`runtime::tick`) over a
//!   hardware that does nothing: it ticks on absolute 1 kHz deadlines
//!   (at the stack's phase, `runtime::clock::first_tick_after`),
//!   publishes `RawHw` (`origin_ns` = its wake-up) and records
//!   `e2e_latency` on the arrival of the `WinchCmd` of that cycle, and its
//!   `tick_jitter`.
//! - `--role futex-clock|futex-sensor|...|futex-allocator`: the chain
//!   floor (`launch_bench::futex`): the same five processes passing each
//!   cycle on by a shared futex, nothing else; the clock records
//!   `e2e_latency` and every process `hop` (send to wake-up of its input).
//! - `--role floor`: the scheduling floor, an absolute-deadline 1 kHz
//!   sleeper (what cyclictest measures) at the stack's phase: `wakeup` =
//!   actual minus ideal wake-up.
//!
//! Each role applies its RT settings (`--priority`, `--cpus`,
//! `--mlockall`; `RUN_DIR/raw-ROLE.rt.json`), writes `RUN_DIR/raw-ROLE.ready`
//! (its pid) once its ports exist, and at the end `raw-ROLE.<hist>.hgrm`,
//! `raw-ROLE.hist.json` and `raw-ROLE.counters.json` (with
//! `allocations_after_warmup`). The clock and the floor end by themselves
//! after `--cycles`; relays on SIGTERM/SIGINT.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::Ordering;
use std::time::Duration;

use clap::{Parser, ValueEnum};
use iceoryx2::prelude::ZeroCopySend;
use launch_bench::futex;
use runtime::clock::{age_ns, monotonic_ns, sleep_until_ns, Wake};
use runtime::cycle::{run_loop, Control, LoopSettings, WakeReason};
use runtime::process::RateLimited;
use runtime::rt::RtSettings;
use runtime::shutdown::shutdown_requested;
use runtime::tick::{wait_connected, ClockHists, HwPorts, TickCounters, TickLoop};
use runtime::{IpcNode, StageTimers};
use shared_types::hardware::{Arrival, Hardware, Refusal, ResumeError, Tick};
use shared_types::services::{CTRL_TORQUE, EST_STATE, HW_RAW, HW_WINCH_CMD, SENSE_SAMPLE};
use shared_types::{
    EstState, HasHeader, Header, PlantSnapshot, RawHw, SenseSample, TorqueCmd, Truth, WinchCmd,
    PERIOD_NS,
};

runtime::count_allocations!();

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Role {
    Clock,
    Sensor,
    Estimator,
    Controller,
    Allocator,
    Floor,
    FutexClock,
    FutexSensor,
    FutexEstimator,
    FutexController,
    FutexAllocator,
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
            Role::FutexClock => "futex-clock",
            Role::FutexSensor => "futex-sensor",
            Role::FutexEstimator => "futex-estimator",
            Role::FutexController => "futex-controller",
            Role::FutexAllocator => "futex-allocator",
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
    /// Keep the CPUs of --cpus out of the idle halt (a SCHED_IDLE thread
    /// spinning on each), as the launch file's process of this role does.
    #[arg(long)]
    keep_awake: bool,
    /// End-to-end deadline (µs) for the clock's deadline misses.
    #[arg(long, default_value_t = 800)]
    deadline_us: u64,
    /// The chain floor's shared file (futex roles).
    #[arg(long)]
    futex_file: Option<PathBuf>,
    /// A relay loans its next output sample this long (µs) before its next
    /// input is due, as the stage of its role does in its warm-up
    /// (`processes.NAME.warm_lead_us`); 0: it loans at the publish.
    #[arg(long, default_value_t = 0)]
    loan_lead_us: u64,
}

fn main() -> ExitCode {
    let args = Args::parse();
    runtime::process::init_logging();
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
        keep_awake: a.keep_awake,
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
        Role::FutexClock => futex_clock(a, &name),
        Role::FutexSensor => futex_relay(a, &name, 1),
        Role::FutexEstimator => futex_relay(a, &name, 2),
        Role::FutexController => futex_relay(a, &name, 3),
        Role::FutexAllocator => futex_relay(a, &name, 4),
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
    let start = runtime::clock::first_tick_after(monotonic_ns());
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

/// The raw chain's hardware: reads nothing (a default sample), takes every
/// command, has no truth and nothing to resume. The baseline of the stack's
/// clock with the hardware's work taken out.
struct NoHardware {
    seq: u64,
    epoch: u32,
}

impl Hardware for NoHardware {
    fn read(&mut self, tick: Tick) -> RawHw {
        let mut raw = RawHw::default();
        raw.header.seq = self.seq;
        raw.header.cycle = tick.cycle;
        raw.header.origin_ns = tick.now_ns;
        raw.header.stamp_ns = tick.now_ns;
        raw.header.epoch = self.epoch;
        self.seq += 1;
        raw
    }

    fn truth(&mut self, _header: Header) -> Option<Truth> {
        None
    }

    fn check(&mut self, _cmd: &WinchCmd, _at: Arrival) -> Result<(), Refusal> {
        Ok(())
    }

    fn apply(&mut self, _cmd: &WinchCmd, _at: Arrival) {}

    fn hold_until(&mut self, _t_ns: u64) {}

    fn enter_safe_state(&mut self) -> bool {
        false
    }

    fn snapshot(&self, cycle: u64, now_ns: u64) -> PlantSnapshot {
        let mut s = PlantSnapshot::default();
        s.header.cycle = cycle;
        s.header.origin_ns = now_ns;
        s.header.stamp_ns = now_ns;
        s
    }

    fn resume(&mut self, _snapshot: &PlantSnapshot) -> Result<(), ResumeError> {
        Err(ResumeError::Unsupported(
            "the raw chain's clock starts afresh",
        ))
    }
}

/// The raw chain's clock: the stack's own tick loop
/// ([`runtime::tick::TickLoop`]) over [`NoHardware`], with the two
/// control-path ports alone (no truth, no snapshot, no stats).
fn clock(a: &Args, name: &str) -> anyhow::Result<()> {
    let node = IpcNode::new(name, Some(&a.prefix))?;
    let epoch = runtime::ipc::new_epoch();
    let mut ports = HwPorts::control(&node, epoch)?;
    let mut timers = StageTimers::new()?;
    let hists = ClockHists::add(&mut timers, false)?;
    ready(a)?;
    let mut c = TickCounters {
        process: "raw-clock",
        epoch,
        cycles_planned: a.cycles,
        stopped_by: "not connected",
        ..TickCounters::default()
    };
    if wait_connected(&ports)? {
        let mut hw = NoHardware { seq: 0, epoch };
        let mut clock = TickLoop {
            hw: &mut hw,
            ports: &mut ports,
            timers: &mut timers,
            hists,
            deadline_ns: a.deadline_us * 1_000,
            c: &mut c,
            io_warn: RateLimited::default(),
            // The raw chain is one chain.
            vote: runtime::tick::vote::Vote::new(&shared_types::topology::RedundancyConfig {
                standby: false,
                ..Default::default()
            }),
        };
        c.stopped_by = clock.run(0, a.cycles);
    }
    c.input = ports.cmd.counters();
    c.lost = c.input.lost();
    c.raw_preloaned = ports.raw.sent_preloaned();
    let counters = serde_json::to_value(&c)?;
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
    // as a stage's: the input's age at the wake, before the drain
    let wake_age = timers.add("wake_age")?;
    ready(a)?;
    let (mut cycles, mut errors) = (0u64, 0u64);
    let settings = LoopSettings {
        warm_lead: (a.loan_lead_us > 0).then(|| Duration::from_micros(a.loan_lead_us)),
        ..LoopSettings::new(Duration::from_nanos(5 * PERIOD_NS))
    };
    let exit = run_loop(&input, settings, |why| {
        if let WakeReason::Warm = why {
            // the next publish's loan, in the slack (as a stage's warm-up)
            out.preloan();
        }
        if let WakeReason::Tick = why {
            // The chain is idle: the noted values into the histograms, as
            // a stage's 10 Hz tick does.
            timers.flush();
        }
        if why == WakeReason::Deadline && cycles == 0 {
            // As a stage does while its input is silent before the first
            // sample: connect to the peers that appeared.
            input.connect();
            out.connect();
        }
        if let WakeReason::Input = why {
            let t_wake = monotonic_ns();
            match input.drain_latest() {
                Ok(Some(s)) => {
                    timers.record(wake_age, age_ns(t_wake, s.header().origin_ns));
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
        "preloaned_publishes": out.sent_preloaned(),
        "lost": input.counters().lost(),
        "input": input.counters(),
    });
    finish(a, name, &timers, counters)?;
    exit?;
    Ok(())
}

/// The chain floor's shared slots.
fn futex_slots(a: &Args) -> anyhow::Result<futex::Mapped> {
    let Some(p) = &a.futex_file else {
        anyhow::bail!("--futex-file is needed by the futex roles");
    };
    futex::Mapped::open(p).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))
}

/// Values a chain floor's relay notes before it flushes them into its
/// histograms in an idle moment: about 10 Hz, as a stage's housekeeping.
const FLUSH_AFTER: usize = 300;
/// How long a floor's relay waits for its next input before it flushes:
/// as long as a stage's tick waits after its last sample.
const FLUSH_IDLE_NS: u64 = runtime::cycle::TICK_AFTER_INPUT_NS;

/// A stage of the chain floor: slot `i` in, slot `i + 1` out.
fn futex_relay(a: &Args, name: &str, i: usize) -> anyhow::Result<()> {
    let m = futex_slots(a)?;
    let s = m.slots();
    let (input, output) = (&s.slot[i], &s.slot[i + 1]);
    let mut timers = StageTimers::new()?;
    let hop = timers.add("hop")?;
    ready(a)?;
    let mut last = input.word.load(Ordering::Acquire);
    let mut cycles = 0u64;
    loop {
        // With a tick's worth of values noted, wait once for at most
        // `FLUSH_IDLE_NS` and put them into the histograms if the chain
        // stays idle that long (a stage's 10 Hz tick waits the same).
        let flush_due = timers.pending() >= FLUSH_AFTER;
        let mut waited = false;
        let poll = if flush_due {
            FLUSH_IDLE_NS
        } else {
            100_000_000
        };
        let got = futex::receive(input, last, poll, || {
            let idle = flush_due && waited;
            waited = true;
            idle || shutdown_requested()
        });
        let Some(w) = got else {
            if shutdown_requested() {
                break;
            }
            timers.flush();
            continue;
        };
        last = w;
        let now = monotonic_ns();
        let origin = input.origin_ns.load(Ordering::Relaxed);
        timers.record(hop, age_ns(now, input.sent_ns.load(Ordering::Relaxed)));
        timers.record(StageTimers::INPUT_AGE, age_ns(now, origin));
        timers.record_arrival(now);
        futex::send(output, w, origin, monotonic_ns());
        cycles += 1;
    }
    finish(a, name, &timers, serde_json::json!({ "cycles": cycles }))
}

/// The chain floor's clock: absolute 1 kHz deadlines, the cycle sent to
/// the sensor, its return from the allocator awaited until the next tick.
fn futex_clock(a: &Args, name: &str) -> anyhow::Result<()> {
    let m = futex_slots(a)?;
    let s = m.slots();
    let (first, back) = (&s.slot[1], &s.slot[5]);
    let mut timers = StageTimers::new()?;
    let e2e = timers.add("e2e_latency")?;
    let jitter = timers.add("tick_jitter")?;
    let hop = timers.add("hop")?;
    ready(a)?;
    let deadline = a.deadline_us * 1_000;
    let (mut misses, mut missing) = (0u64, 0u64);
    let start = runtime::clock::first_tick_after(monotonic_ns());
    let mut k = 0u64;
    let mut last = back.word.load(Ordering::Acquire);
    while k < a.cycles && !shutdown_requested() {
        let t_k = start + k * PERIOD_NS;
        if sleep_until_ns(t_k) == Wake::Interrupted {
            continue;
        }
        let now = monotonic_ns();
        timers.record(jitter, age_ns(now, t_k));
        let word = (k + 1) as u32;
        futex::send(first, word, now, now);
        let next = t_k + PERIOD_NS;
        let mut arrived = false;
        while let Some(w) = futex::receive(back, last, 200_000, || monotonic_ns() >= next) {
            last = w;
            if w == word {
                let t = monotonic_ns();
                let age = age_ns(t, back.origin_ns.load(Ordering::Relaxed));
                timers.record(e2e, age);
                timers.record(hop, age_ns(t, back.sent_ns.load(Ordering::Relaxed)));
                misses += u64::from(age > deadline);
                arrived = true;
                break;
            }
        }
        if !arrived {
            misses += 1;
            missing += 1;
        }
        // The cycle is over: the noted values into the histograms.
        timers.flush();
        k += 1;
    }
    finish(
        a,
        name,
        &timers,
        serde_json::json!({ "cycles": k, "deadline_misses": misses, "missing_commands": missing }),
    )
}
