//! `stillwater-sim-hardware`: the clock and the physics of the stack. See
//! `docs/process-contract.md`; `--help` for the arguments.
//!
//! After its ports exist it waits (at most [`CONNECT_TIMEOUT`]) until the
//! chain is connected: `hw/raw` has a subscriber and a listener (the sensor)
//! and `hw/winch-cmd` a publisher and a notifier (the allocator). It then
//! ticks `run.duration_s` seconds at 1 kHz on absolute CLOCK_MONOTONIC
//! deadlines `t_k = start + k·1 ms`. At each tick:
//!
//! 1. wake at `t_k` (`clock_nanosleep(TIMER_ABSTIME)`), record the tick
//!    jitter `now − t_k`; a wake at or after `t_{k+1}` is an overrun (the
//!    schedule stays absolute and no plant time is skipped);
//! 2. integrate the plant to `k·1 ms` (nothing to do when the previous
//!    cycle's command came: see 4), sample it, publish `hw/raw`
//!    (`origin_ns` = the wake-up time); `hw/truth` of the same instant goes
//!    out after the command (off the control path);
//! 3. wait on the `hw/winch-cmd` listener until the command of cycle `k`
//!    arrives or `t_{k+1}` passes (`ppoll` on its socket with a
//!    high-resolution timeout: no busy-waiting, no jiffy rounding); every
//!    queued command is offered to the drives, which refuse the broken and
//!    foreign ones (counted per reason). A command
//!    arriving at `t_a` is applied at plant time `k·1 ms + (t_a − t_k)`
//!    (zero-order hold from that moment); for cycle `k` its end-to-end
//!    latency `t_a − origin_ns` is recorded, a deadline miss counted when it
//!    exceeds `processes.sim-hardware.deadline_us`; no command for cycle `k`
//!    by `t_{k+1}` is a missing command and a deadline miss;
//! 4. once the command of cycle `k` is applied, integrate the plant on to
//!    `(k+1)·1 ms` in the slack of the cycle (the drives hold that command
//!    until the next tick either way), so the next tick samples and
//!    publishes at once.
//!
//! Then it writes its histograms (the four standard ones, `tick_jitter`,
//! `e2e_latency`) and counters, and exits 0 by itself.

use std::process::ExitCode;
use std::time::Duration;

use platform::catamaran::CatamaranParams;
use platform::params::PlatformParams;
use platform::sensors::SensorSpecs;
use platform::waves::WaveParams;
use runtime::clock::{age_ns, monotonic_ns, sleep_until_ns, Wake};
use runtime::main_support::{
    bad_config, process_main, ExitError, Process, RateLimited, RejectCounts, EXIT_NOT_CONNECTED,
    EXIT_USAGE,
};
use runtime::shutdown::shutdown_requested;
use runtime::{Counters, HistId, Input, InputCounters, IpcError, Output, ProcessKind, Served};
use runtime::{StageTimers, StatsPublisher};
use serde::{Deserialize, Serialize};
use shared_types::services::{HW_RAW, HW_STATE, HW_TRUTH, HW_WINCH_CMD};
use shared_types::{PlantSnapshot, RawHw, Truth, WinchCmd, FLAG_LAST_CYCLE, PERIOD_NS};
use sim_hardware::{
    HardwareConfig, HardwareSetup, InitialState, Refusal, ResumeFile, SimConfig, SimHardware,
    WinchConfig,
};

/// How long to wait for the chain to connect before giving up.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(5);

/// `[run]`: the keys this process needs.
#[derive(Deserialize)]
struct Run {
    duration_s: f64,
    seed: u64,
}

/// The launch-file sections this process needs (as
/// `launch::config::LaunchConfig::hardware()` assembles them).
#[derive(Deserialize)]
struct Cfg {
    run: Run,
    platform: PlatformParams,
    waves: WaveParams,
    catamaran: CatamaranParams,
    sensors: SensorSpecs,
    sim: SimConfig,
    winch: WinchConfig,
    initial: InitialState,
}

/// `sim-hardware.counters.json`.
#[derive(Debug, Default, Serialize)]
struct HwCounters {
    process: &'static str,
    epoch: u32,
    /// Cycles ticked (raw samples published).
    cycles: u64,
    /// Cycles of the scenario (`round(run.duration_s / 1 ms)`).
    cycles_planned: u64,
    /// Cycles whose command was later than `deadline_us`, or missing.
    deadline_misses: u64,
    /// Cycles that got no command at all by the next tick.
    missing_commands: u64,
    /// Commands of an earlier cycle that arrived (after their own cycle ended).
    late_commands: u64,
    /// Ticks that woke at or after the next tick's deadline.
    overruns: u64,
    /// Commands received.
    commands_received: u64,
    /// Commands the drives took.
    commands_applied: u64,
    /// Commands the drives refused (invalid, fatally flagged, out of order).
    rejected: u64,
    /// The commands refused as broken or foreign, per reason (payload and
    /// header checks); the degraded ones are `rejected_fatal_flag`.
    rejected_by_reason: RejectCounts,
    /// Refused for a fatal flag (`FLAG_DEGRADED`).
    rejected_fatal_flag: u64,
    /// Commands published that were never acted on.
    lost: u64,
    /// The command port's own counters.
    input: InputCounters,
    /// Cycles in which the drives were braked (command timeout).
    braked_cycles: u64,
    publish_errors: u64,
    notify_failures: u64,
    receive_errors: u64,
    listen_errors: u64,
    stats_published: u64,
    /// `--resume`: the cycle this start resumed after (`cycles` then counts
    /// from there: the cycle the clock reached).
    resumed_after_cycle: Option<u64>,
    /// The drives were braked when the process exited (it brakes them
    /// itself before it exits, e.g. on SIGTERM when its supervisor died).
    braked_at_exit: bool,
    /// Why the clock stopped: "end of scenario", "signal", "not connected".
    stopped_by: &'static str,
}

// Counts heap allocations after warm-up (`allocations_after_warmup`).
runtime::count_allocations!();

fn main() -> ExitCode {
    process_main(ProcessKind::SimHardware, run)
}

fn run(proc: &Process) -> anyhow::Result<()> {
    let cfg: Cfg = proc.config()?;
    let d = cfg.run.duration_s;
    if !(d.is_finite() && d > 0.0 && d <= 86_400.0) {
        return Err(ExitError::new(
            EXIT_USAGE,
            anyhow::anyhow!("run.duration_s: must be in (0, 86400] s, got {d}"),
        )
        .into());
    }
    let cycles = (d * 1e9 / PERIOD_NS as f64).round() as u64;
    let setup = HardwareSetup {
        platform: cfg.platform,
        waves: cfg.waves,
        catamaran: cfg.catamaran,
        sensors: cfg.sensors,
        hardware: HardwareConfig {
            sim: cfg.sim,
            winch: cfg.winch,
            initial: cfg.initial,
        },
        seed: cfg.run.seed,
    };
    let mut hw = SimHardware::new(&setup, proc.epoch()).map_err(bad_config)?;
    let resume = match &proc.args().resume {
        Some(path) => {
            let text = std::fs::read_to_string(path).map_err(|e| {
                ExitError::new(
                    EXIT_USAGE,
                    anyhow::anyhow!("--resume {}: cannot read: {e}", path.display()),
                )
            })?;
            let r: ResumeFile = serde_json::from_str(&text).map_err(|e| {
                ExitError::new(
                    EXIT_USAGE,
                    anyhow::anyhow!("--resume {}: {e}", path.display()),
                )
            })?;
            if !r.is_finite() || r.cycle >= cycles {
                return Err(ExitError::new(
                    EXIT_USAGE,
                    anyhow::anyhow!(
                        "--resume {}: not a usable snapshot (non-finite, or cycle {} not \
                         before the scenario's {cycles})",
                        path.display(),
                        r.cycle
                    ),
                )
                .into());
            }
            hw.restore(&r.state);
            Some(r.cycle)
        }
        None => None,
    };

    proc.apply_rt()?;
    let node = proc.node()?;
    let mut raw_out = node.output::<RawHw>(HW_RAW)?;
    raw_out.set_epoch(proc.epoch());
    let mut truth_out = node.output::<Truth>(HW_TRUTH)?;
    truth_out.set_epoch(proc.epoch());
    let mut state_out = node.output::<PlantSnapshot>(HW_STATE)?;
    state_out.set_epoch(proc.epoch());
    let cmd_in = node.input::<WinchCmd>(HW_WINCH_CMD)?;
    let mut stats = StatsPublisher::new(&node, ProcessKind::SimHardware)?;
    let mut timers = StageTimers::new()?;
    let hists = Hists {
        jitter: timers.add("tick_jitter")?,
        e2e: timers.add("e2e_latency")?,
    };
    proc.write_ready()?;

    let mut c = HwCounters {
        process: proc.name(),
        epoch: proc.epoch(),
        cycles_planned: cycles,
        resumed_after_cycle: resume,
        stopped_by: "not connected",
        ..HwCounters::default()
    };
    // A resumed start does not wait: the others are running already.
    let connected = match resume {
        Some(k) => {
            tracing::info!(
                after_cycle = k,
                epoch = proc.epoch(),
                "resumed from the supervisor's snapshot; ticking"
            );
            c.cycles = k + 1;
            true
        }
        None => wait_connected(&raw_out, &cmd_in)?,
    };
    if connected {
        tracing::info!(cycles, epoch = proc.epoch(), "chain connected; ticking");
        let from = resume.map_or(0, |k| k + 1);
        let mut clock = Clock {
            hw: &mut hw,
            raw_out: &mut raw_out,
            truth_out: &mut truth_out,
            state_out: &mut state_out,
            cmd_in: &cmd_in,
            stats: &mut stats,
            timers: &mut timers,
            hists,
            deadline_ns: proc.deadline_ns(),
            c: &mut c,
            io_warn: RateLimited::default(),
        };
        c.stopped_by = clock.run(from, cycles);
    } else if shutdown_requested() {
        c.stopped_by = "signal";
    }
    // The drives' safe state: braked when nothing commands them any more.
    c.braked_at_exit = hw.brake_now();

    let hc = hw.counters();
    c.commands_applied = hc.commands_applied;
    c.rejected = hc.commands_rejected;
    c.input = cmd_in.counters();
    c.lost = c.input.lost();
    c.notify_failures =
        raw_out.notify_failures() + truth_out.notify_failures() + state_out.notify_failures();
    proc.write_histograms(&timers)?;
    proc.write_counters(&c)?;
    let e2e = timers.summary(hists.e2e);
    let jitter = timers.summary(hists.jitter);
    tracing::info!(
        cycles = c.cycles,
        deadline_misses = c.deadline_misses,
        missing_commands = c.missing_commands,
        overruns = c.overruns,
        e2e_p50_us = e2e.p50,
        e2e_p99_us = e2e.p99,
        e2e_max_us = e2e.max,
        jitter_p99_us = jitter.p99,
        jitter_max_us = jitter.max,
        "done"
    );
    drop(stats);
    drop(cmd_in);
    drop(state_out);
    drop(truth_out);
    drop(raw_out);
    drop(node);
    Ok(())
}

/// Waits until the sensor subscribes to `hw/raw` and the allocator
/// publishes on `hw/winch-cmd`. `Ok(false)`: shutdown was requested first.
fn wait_connected(raw_out: &Output<RawHw>, cmd_in: &Input<WinchCmd>) -> anyhow::Result<bool> {
    let start = monotonic_ns();
    loop {
        let subscribers = raw_out.number_of_subscribers();
        let listeners = raw_out.number_of_listeners();
        let publishers = cmd_in.number_of_publishers();
        let notifiers = cmd_in.number_of_notifiers();
        if subscribers > 0 && listeners > 0 && publishers > 0 && notifiers > 0 {
            return Ok(true);
        }
        if shutdown_requested() {
            tracing::warn!("shutdown requested before the chain connected");
            return Ok(false);
        }
        if age_ns(monotonic_ns(), start) > CONNECT_TIMEOUT.as_nanos() as u64 {
            return Err(ExitError::new(
                EXIT_NOT_CONNECTED,
                anyhow::anyhow!(
                    "the chain did not connect within {CONNECT_TIMEOUT:?}: {HW_RAW} has \
                     {subscribers} subscriber(s) and {listeners} listener(s), {HW_WINCH_CMD} \
                     has {publishers} publisher(s) and {notifiers} notifier(s) (each needs >= 1)"
                ),
            )
            .into());
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

#[derive(Debug, Clone, Copy)]
struct Hists {
    jitter: HistId,
    e2e: HistId,
}

/// The tick loop and everything it touches.
struct Clock<'a> {
    hw: &'a mut SimHardware,
    raw_out: &'a mut Output<RawHw>,
    truth_out: &'a mut Output<Truth>,
    state_out: &'a mut Output<PlantSnapshot>,
    cmd_in: &'a Input<WinchCmd>,
    stats: &'a mut StatsPublisher,
    timers: &'a mut StageTimers,
    hists: Hists,
    deadline_ns: u64,
    c: &'a mut HwCounters,
    io_warn: RateLimited,
}

impl Clock<'_> {
    /// Ticks cycles `from..cycles` (fewer on shutdown); returns why it
    /// stopped. Never allocates.
    fn run(&mut self, from: u64, cycles: u64) -> &'static str {
        // The first tick one period from now: a clean phase for cycle `from`.
        let start = monotonic_ns() + PERIOD_NS;
        let mut k = from;
        while k < cycles {
            if shutdown_requested() {
                tracing::info!(cycle = k, "shutdown requested; stopping the clock");
                return "signal";
            }
            let t_k = start + (k - from) * PERIOD_NS;
            if sleep_until_ns(t_k) == Wake::Interrupted {
                continue; // a signal: check for shutdown, then sleep on
            }
            self.tick(k, t_k, k + 1 == cycles);
            k += 1;
        }
        "end of scenario"
    }

    /// Cycle `k`, woken for `t_k`; `last`: the last cycle of the scenario.
    fn tick(&mut self, k: u64, t_k: u64, last: bool) {
        let now = monotonic_ns();
        let t_next = t_k + PERIOD_NS;
        self.timers.record(self.hists.jitter, age_ns(now, t_k));
        self.timers.record_arrival(now);
        if now >= t_next {
            self.c.overruns += 1;
        }

        // Sample the plant at exactly k·1 ms and publish.
        self.hw.advance_to(k * PERIOD_NS);
        let mut raw = self.hw.sample_raw(now);
        if last {
            // Downstream then knows the silence after it is the end.
            raw.header.flags |= FLAG_LAST_CYCLE;
        }
        let stamp = monotonic_ns();
        self.publish_raw(raw, stamp);
        let published = monotonic_ns();
        // The truth of the same instant (the plant moves only when a command
        // is taken), published after the command: the recorder is not on
        // the control path, and the sensor runs as soon as this blocks.
        let truth = self.hw.truth(raw.header);
        self.timers
            .record(StageTimers::OUTPUT_AGE, age_ns(stamp, now));
        self.timers
            .record(StageTimers::COMPUTE, age_ns(published, now));
        if raw.header.flags & shared_types::FLAG_BRAKED != 0 {
            self.c.braked_cycles += 1;
        }
        self.c.cycles += 1;

        // Wait for the command of cycle k until the next tick.
        let mut got = false;
        let cmd_in = self.cmd_in;
        let end = cmd_in.serve_until(t_next, || {
            // Every queued command in order: the drives take each valid one
            // (the last stands) and refuse the rest; only the allocator's
            // own command of this cycle ends the wait.
            let drained = cmd_in.drain_each(|cmd| {
                let ours = self.take(cmd, k, t_k);
                got |= ours == Some(true);
                ours.is_some()
            });
            if let Err(e) = drained {
                self.c.receive_errors += 1;
                if let Some(n) = self.io_warn.hit(monotonic_ns()) {
                    tracing::warn!(count = n, "receive failed: {e}");
                }
            }
            got
        });
        if let Served::WaitFailed(errno) = end {
            // The next tick's drain takes what arrived meanwhile.
            self.c.listen_errors += 1;
            if let Some(n) = self.io_warn.hit(monotonic_ns()) {
                tracing::warn!(count = n, errno, "waiting for the winch command failed");
            }
        }
        if got {
            // Integrate the rest of cycle k now, in the slack after the
            // command, not at the next wake-up: the drives hold this command
            // until then (a later one is taken at the next tick), so the
            // plant is the same, and the next sample goes out without 1 ms of
            // RK4 in front of it.
            self.hw.advance_to((k + 1) * PERIOD_NS);
        } else {
            self.c.missing_commands += 1;
            self.c.deadline_misses += 1;
        }

        self.publish_truth(truth, published);

        // The plant after this cycle, for a restart of this process.
        let snap = self.hw.snapshot_sample(k, monotonic_ns());
        match self.state_out.publish_stamped(snap, snap.header.stamp_ns) {
            Ok(()) | Err(IpcError::Notify { .. }) => {}
            Err(e) => {
                self.c.publish_errors += 1;
                if let Some(n) = self.io_warn.hit(monotonic_ns()) {
                    tracing::warn!(count = n, "publish failed: {e}");
                }
            }
        }

        // Housekeeping in the slack of the cycle.
        let counters = Counters {
            cycles: self.c.cycles,
            rejected: self.hw.counters().commands_rejected,
            lost: self.cmd_in.counters().lost(),
            deadline_misses: self.c.deadline_misses,
        };
        match self
            .stats
            .publish_if_due(&counters, self.timers, monotonic_ns())
        {
            Ok(true) => self.c.stats_published += 1,
            Ok(false) => {}
            Err(IpcError::Notify { .. }) => self.c.stats_published += 1,
            Err(e) => {
                if let Some(n) = self.io_warn.hit(monotonic_ns()) {
                    tracing::warn!(count = n, "stats publish failed: {e}");
                }
            }
        }
    }

    /// Offers a command that arrived during cycle `k` to the drives.
    /// Returns `Some(is cycle k's)` for the allocator's own command in
    /// order (applied, or refused only for its degraded flag: the chain
    /// answered), `None` for one refused as broken or foreign.
    fn take(&mut self, cmd: WinchCmd, k: u64, t_k: u64) -> Option<bool> {
        let t_a = monotonic_ns();
        self.c.commands_received += 1;
        // The plant's time of the arrival, kept inside cycle k.
        let offset = age_ns(t_a, t_k).min(PERIOD_NS - 1);
        self.hw.advance_to(k * PERIOD_NS + offset);
        if let Err(r) = self.hw.apply(&cmd, t_a) {
            if !self.count_refusal(r) {
                return None;
            }
        }
        let age = age_ns(t_a, cmd.header.origin_ns);
        self.timers.record(StageTimers::INPUT_AGE, age);
        if cmd.header.cycle == k {
            self.timers.record(self.hists.e2e, age);
            if age > self.deadline_ns {
                self.c.deadline_misses += 1;
            }
            Some(true)
        } else {
            if cmd.header.cycle < k {
                self.c.late_commands += 1;
            }
            Some(false)
        }
    }

    /// Counts a refusal by its reason; true if the command is still the
    /// allocator's own (refused for its flag, not for being broken or
    /// foreign), to count it as received in order.
    fn count_refusal(&mut self, r: Refusal) -> bool {
        match r {
            Refusal::Payload(why) | Refusal::Header(why) => {
                self.c.rejected_by_reason.count(&why);
                false
            }
            Refusal::Flagged => {
                self.c.rejected_fatal_flag += 1;
                true
            }
        }
    }

    fn publish_raw(&mut self, raw: RawHw, stamp: u64) {
        match self.raw_out.publish_stamped(raw, stamp) {
            Ok(()) | Err(IpcError::Notify { .. }) => {}
            Err(e) => {
                self.c.publish_errors += 1;
                if let Some(n) = self.io_warn.hit(stamp) {
                    tracing::warn!(count = n, "publish failed: {e}");
                }
            }
        }
    }

    fn publish_truth(&mut self, truth: Truth, stamp: u64) {
        match self.truth_out.publish_stamped(truth, stamp) {
            Ok(()) | Err(IpcError::Notify { .. }) => {}
            Err(e) => {
                self.c.publish_errors += 1;
                if let Some(n) = self.io_warn.hit(stamp) {
                    tracing::warn!(count = n, "publish failed: {e}");
                }
            }
        }
    }
}
