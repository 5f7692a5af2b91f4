//! The tick loop of the hardware process, written once, generic over the
//! hardware seam ([`shared_types::hardware::Hardware`]): the simulated
//! hardware and any real driver run the same loop, and so does the raw
//! chain's clock of `stillwater bench`.
//!
//! After its ports exist the loop waits (at most [`CONNECT_TIMEOUT`]) until
//! the chain is connected: `hw/raw` has a subscriber and a listener (the
//! sensor) and `hw/winch-cmd` a publisher and a notifier (the allocator).
//! It then ticks on absolute CLOCK_MONOTONIC deadlines
//! `t_k = start + k·1 ms`, `start` half a millisecond past a whole one
//! ([`crate::clock::first_tick_after`]: the kernel's own tick then falls
//! in the slack of a cycle). At each tick:
//!
//! 1. wake at `t_k` (`clock_nanosleep(TIMER_ABSTIME)`), record the tick
//!    jitter `now − t_k`; a wake at or after `t_{k+1}` is an overrun (the
//!    schedule stays absolute and no cycle is skipped);
//! 2. read the sensors ([`Hardware::read`]) and publish `hw/raw`
//!    (`origin_ns` = the wake-up time); the ground truth of the same
//!    instant, where the hardware has one, goes out after the command (off
//!    the control path);
//! 3. wait on the `hw/winch-cmd` listener until the command of cycle `k`
//!    arrives or `t_{k+1}` passes (`sem_wait` on its listener, bounded by
//!    the thread's alarm at `t_{k+1}`: no busy-waiting, no jiffy
//!    rounding; the standby's commands notify the same listener while the
//!    standby serves, `shared_types::services::wake_only_flagged`); every
//!    queued command is offered to the drives ([`Hardware::write`]), which
//!    refuse the broken and foreign ones (counted per reason). The first
//!    look, right after the publish, is at the leading chain's port alone:
//!    the other chain's command there is of the cycle before, and is
//!    compared once this cycle is served, off the sensor's path. A command
//!    arriving at `t_a` is applied at scenario time `k·1 ms + (t_a − t_k)`;
//!    for cycle `k` its end-to-end latency `t_a − origin_ns` is recorded, a
//!    deadline miss counted when it exceeds the deadline; no command for
//!    cycle `k` by `t_{k+1}` is a missing command and a deadline miss;
//! 4. once the command of cycle `k` is in, [`Hardware::hold_until`] the
//!    next tick (a simulation integrates ahead in the slack of the cycle),
//!    then the truth, the `hw/state` snapshot and, at 10 Hz, `diag/stats`.
//!
//! [`run_hardware`] is the whole life of a hardware process around that
//! loop; a hardware main builds its [`Hardware`] and calls it.

mod drives;
mod ports;
pub mod vote;

pub use ports::{wait_connected, HwPorts};

use std::path::Path;
use std::time::Duration;

use serde::Serialize;
use shared_types::hardware::{Hardware, Tick};
use shared_types::topology::{Chain, RedundancyConfig};
use shared_types::{PlantSnapshot, FLAG_BRAKED, FLAG_LAST_CYCLE, FLAG_STANDBY_SERVES, PERIOD_NS};

use crate::clock::{age_ns, monotonic_ns, sleep_until_ns, Wake};
use crate::ipc::{serve_on_until, Input, InputCounters, IpcError, Served};
use crate::process::{ExitError, Process, RateLimited, RejectCounts, EXIT_USAGE};
use crate::shutdown::shutdown_requested;
use crate::stats::Counters;
use crate::timing::{HistId, StageTimers};
use drives::Drives;

/// How long to wait for the chain to connect before giving up.
pub const CONNECT_TIMEOUT: Duration = Duration::from_secs(5);

/// The longest scenario a run may ask for (s).
pub const MAX_DURATION_S: f64 = 86_400.0;

/// `NAME.counters.json` of the hardware process.
#[derive(Debug, Default, Serialize)]
pub struct TickCounters {
    /// The process name.
    pub process: &'static str,
    /// The publisher epoch of this start.
    pub epoch: u32,
    /// Cycles ticked (raw samples published).
    pub cycles: u64,
    /// Cycles of the scenario (`round(run.duration_s / 1 ms)`).
    pub cycles_planned: u64,
    /// Cycles whose command was later than `deadline_us`, or missing.
    pub deadline_misses: u64,
    /// Cycles that got no command at all by the next tick.
    pub missing_commands: u64,
    /// Commands of the leading chain (the one that serves) of an earlier
    /// cycle that arrived after their own cycle ended.
    pub late_commands: u64,
    /// The same of the other chain: nearly every standby command, as it
    /// comes after the primary's has served (the drives find it with the
    /// next cycle's and compare it with what served its own).
    pub late_commands_other_chain: u64,
    /// Ticks that woke at or after the next tick's deadline.
    pub overruns: u64,
    /// Commands received.
    pub commands_received: u64,
    /// Commands the drives took.
    pub commands_applied: u64,
    /// Commands the drives refused (invalid, fatally flagged, out of order).
    pub rejected: u64,
    /// The commands refused as broken or foreign, per reason (payload and
    /// header checks); the degraded ones are `rejected_fatal_flag`.
    pub rejected_by_reason: RejectCounts,
    /// Refused for a fatal flag (`FLAG_DEGRADED`).
    pub rejected_fatal_flag: u64,
    /// Commands published that were never acted on.
    pub lost: u64,
    /// The command port's own counters.
    pub input: InputCounters,
    /// Cycles in which the drives were braked (command timeout).
    pub braked_cycles: u64,
    /// Publications that failed.
    pub publish_errors: u64,
    /// Notifications that failed (their samples were delivered).
    pub notify_failures: u64,
    /// `hw/raw` samples published in a sample loaned in the previous
    /// cycle's slack ([`crate::ipc::Output::preloan`]): every one but the
    /// first.
    pub raw_preloaned: u64,
    /// Receive errors on the command input.
    pub receive_errors: u64,
    /// Waits for the command that failed.
    pub listen_errors: u64,
    /// `diag/stats` samples published.
    pub stats_published: u64,
    /// `--resume`: the cycle this start resumed after (`cycles` then counts
    /// from there: the cycle the clock reached).
    pub resumed_after_cycle: Option<u64>,
    /// The drives were in their safe state when the process exited (it
    /// enters it itself before it exits, e.g. on SIGTERM when its
    /// supervisor died).
    pub braked_at_exit: bool,
    /// Why the clock stopped: "end of scenario", "signal", "not connected".
    pub stopped_by: &'static str,
    /// The standby's command port's counters (with the standby).
    pub input_standby: Option<InputCounters>,
    /// What the drives did with the two chains.
    pub redundancy: Option<vote::RedundancyCounters>,
}

/// The histograms of the clock beside the standard four.
#[derive(Debug, Clone, Copy)]
pub struct ClockHists {
    /// `tick_jitter`: actual minus ideal wake-up.
    pub jitter: HistId,
    /// `e2e_latency`: `origin_ns` of a sample to the arrival of the command
    /// that served its cycle, of either chain (what the drives applied).
    pub e2e: HistId,
    /// With the standby chain, `e2e_primary` and `e2e_standby`: the same
    /// for each chain's own valid command of the cycle, whether it served
    /// or not (the primary's latency with the standby on is this, not
    /// `e2e_latency`, which holds the standby's too when it serves).
    pub by_chain: Option<[HistId; 2]>,
}

impl ClockHists {
    /// Adds `tick_jitter` and `e2e_latency` to `timers`, and with
    /// `standby` `e2e_primary` and `e2e_standby`.
    pub fn add(
        timers: &mut StageTimers,
        standby: bool,
    ) -> Result<Self, crate::timing::TimingError> {
        let jitter = timers.add("tick_jitter")?;
        let e2e = timers.add("e2e_latency")?;
        let by_chain = if standby {
            Some([timers.add("e2e_primary")?, timers.add("e2e_standby")?])
        } else {
            None
        };
        Ok(ClockHists {
            jitter,
            e2e,
            by_chain,
        })
    }
}

/// The tick loop and everything it touches.
pub struct TickLoop<'a, H: Hardware> {
    /// The hardware.
    pub hw: &'a mut H,
    /// Its ports.
    pub ports: &'a mut HwPorts,
    /// The histograms.
    pub timers: &'a mut StageTimers,
    /// `tick_jitter` and `e2e_latency` in `timers`.
    pub hists: ClockHists,
    /// The end-to-end deadline (ns from `origin_ns`).
    pub deadline_ns: u64,
    /// The counters.
    pub c: &'a mut TickCounters,
    /// Rate limit of the I/O warnings.
    pub io_warn: RateLimited,
    /// The choice between the two chains' commands.
    pub vote: vote::Vote,
}

impl<H: Hardware> TickLoop<'_, H> {
    /// Ticks cycles `from..cycles` (fewer on shutdown); returns why it
    /// stopped. Never allocates.
    pub fn run(&mut self, from: u64, cycles: u64) -> &'static str {
        // A served cycle leaves the alarm armed for the next one's wait.
        let _disarm = crate::ipc::alarm::DisarmOnDrop;
        // The first tick a period or more from now (a clean phase for
        // cycle `from`), at the phase that keeps the kernel's own tick out
        // of the chain's cycle.
        let start = crate::clock::first_tick_after(monotonic_ns());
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
        // The last heartbeat says the scenario is done (`cycles` of all):
        // the supervisor watches the exit that follows (the histograms,
        // the counters, the ports' teardown) for death, not for a hang.
        self.publish_stats(true);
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

        // Read the sensors at exactly k·1 ms and publish.
        let mut raw = self.hw.read(Tick {
            cycle: k,
            now_ns: now,
        });
        if last {
            // Downstream then knows the silence after it is the end.
            raw.header.flags |= FLAG_LAST_CYCLE;
        }
        if self.vote.last_served() == Some(Chain::Standby) {
            // The chains' controllers learn which of them acts.
            raw.header.flags |= FLAG_STANDBY_SERVES;
        }
        let stamp = monotonic_ns();
        let result = self.ports.raw.publish_stamped(raw, stamp);
        self.published(result, stamp);
        let published = monotonic_ns();
        // The heading source's sample of the same instant; published, with
        // the truth, after the command: the recorder is not on the control
        // path, and the sensor runs as soon as this blocks.
        let heading = self.hw.heading();
        self.timers
            .record(StageTimers::OUTPUT_AGE, age_ns(stamp, now));
        self.timers
            .record(StageTimers::COMPUTE, age_ns(published, now));
        if raw.header.flags & FLAG_BRAKED != 0 {
            self.c.braked_cycles += 1;
        }
        self.c.cycles += 1;

        if self.serve_commands(k, t_k, t_next) {
            // The rest of cycle k in the slack after the command, not at the
            // next wake-up: the drives hold this command until then (a later
            // one is taken at the next tick), and the next sample goes out
            // at once.
            self.hw.hold_until((k + 1) * PERIOD_NS);
        } else {
            self.c.missing_commands += 1;
            self.c.deadline_misses += 1;
        }

        // The truth of the read, asked for only now: a simulation computes
        // it (a few µs) off the chain's path ([`Hardware::truth`]).
        let truth = self.hw.truth(raw.header);
        if let (Some(t), Some(out)) = (truth, self.ports.truth.as_mut()) {
            let result = out.publish_stamped(t, published);
            self.published(result, published);
        }
        if let (Some(h), Some(out)) = (heading, self.ports.heading.as_mut()) {
            let result = out.publish_stamped(h, published);
            self.published(result, published);
        }
        self.housekeeping(k);
        // The next read's sample loaned now, in the slack: at the tick the
        // read goes out with no loan on its way.
        self.ports.raw.preloan();
    }

    /// Offers every command that arrives until `t_next` to the drives, and
    /// lets the [`vote::Vote`] choose the one that serves cycle `k`: until
    /// the failover time the leading chain's, after it either; true once
    /// the cycle is served (or every running chain answered it degraded).
    fn serve_commands(&mut self, k: u64, t_k: u64, t_next: u64) -> bool {
        self.vote.begin(k);
        let failover_at = if self.vote.standby() {
            (t_k + self.vote.failover_ns()).min(t_next)
        } else {
            t_next
        };
        // Where the next cycle's first wait will end: the alarm is left
        // there once this cycle is served, so that the wait right after
        // the next publish of `hw/raw` sets no timer on the sensor's path
        // (and never at or before the next tick, whose sleep it would cut).
        let next = Some(failover_at + PERIOD_NS).filter(|&n| n > t_next);
        let end = self.serve_phase(k, t_k, failover_at, false, next);
        if !self.vote.is_done() && end != Served::Shutdown {
            // The failover time: the other chain's held command serves.
            self.drives(k, t_k).0.apply_due(true);
            if !self.vote.is_done() && failover_at < t_next {
                self.serve_phase(k, t_k, t_next, true, next);
            }
        }
        if self.vote.is_done() && self.vote.standby() {
            // The other chain's commands that came meanwhile (its command
            // of the cycle before, mostly), compared now that the cycle
            // is served: off the serving chain's path.
            self.drain_other(k, t_k);
        }
        self.vote.is_done()
    }

    /// Takes the queued commands of the chain that does not lead, each
    /// compared with what served its cycle.
    fn drain_other(&mut self, k: u64, t_k: u64) {
        let other = self.vote.lead().other();
        let (mut d, ports, io_warn) = self.drives(k, t_k);
        if let Some(input) = ports.of(other) {
            d.take_queued(other, input, false, io_warn);
        }
    }

    /// What the drives work with while they serve cycle `k`, beside the
    /// ports and the warnings' rate limit.
    fn drives(&mut self, k: u64, t_k: u64) -> (Drives<'_, H>, &HwPorts, &mut RateLimited) {
        let d = Drives {
            hw: &mut *self.hw,
            timers: &mut *self.timers,
            c: &mut *self.c,
            hists: self.hists,
            deadline_ns: self.deadline_ns,
            vote: &mut self.vote,
            k,
            t_k,
        };
        (d, &*self.ports, &mut self.io_warn)
    }

    /// Drains both chains' commands as they come until `until` or the
    /// cycle is done; done early, the thread's alarm is left at `next`
    /// ([`serve_on_until`]).
    fn serve_phase(
        &mut self,
        k: u64,
        t_k: u64,
        until: u64,
        past_failover: bool,
        next: Option<u64>,
    ) -> Served {
        let (mut d, ports, io_warn) = self.drives(k, t_k);
        // One listener for both chains (`shared_types::services::wake_service`).
        let listener = ports.cmd.listener();
        // The first drain, right after `hw/raw` went out, takes the
        // leader's port alone: the other chain's command there is of the
        // cycle before (compared after this one is served, off the
        // sensor's path). Past the failover time, and after any wake, both.
        let mut leader_only = !past_failover && d.vote.standby();
        let end = serve_on_until(listener, until, next, || {
            // Every queued command in order, the primary's first: each is
            // checked against its chain's stream (broken and foreign ones
            // refused), and the vote says which one serves the cycle.
            for chain in Chain::BOTH {
                if leader_only && chain != d.vote.lead() {
                    continue;
                }
                if let Some(input) = ports.of(chain) {
                    d.take_queued(chain, input, past_failover, io_warn);
                }
            }
            leader_only = false;
            // A leader that answered degraded hands the cycle over at once.
            d.apply_due(past_failover);
            d.vote.is_done()
        });
        if let Served::WaitFailed(errno) = end {
            // The next tick's drain takes what arrived meanwhile.
            self.c.listen_errors += 1;
            if let Some(n) = self.io_warn.hit(monotonic_ns()) {
                tracing::warn!(count = n, errno, "waiting for the winch command failed");
            }
        }
        end
    }

    /// The snapshot for a restart, the cycle's timing into the histograms
    /// (noted on the way, [`StageTimers::record`]), and the stats when due.
    fn housekeeping(&mut self, k: u64) {
        self.timers.flush();
        if let Some(out) = self.ports.state.as_mut() {
            let snap = self.hw.snapshot(k, monotonic_ns());
            let result = out.publish_stamped(snap, snap.header.stamp_ns);
            self.published(result, snap.header.stamp_ns);
        }
        self.publish_stats(false);
    }

    /// The stats on `diag/stats`: when due (10 Hz), or now as the last
    /// heartbeat of the scenario (`last`).
    fn publish_stats(&mut self, last: bool) {
        let Some(stats) = self.ports.stats.as_mut() else {
            return;
        };
        let counters = Counters {
            cycles: self.c.cycles,
            rejected: self.c.rejected,
            lost: self.ports.cmd.counters().lost(),
            deadline_misses: self.c.deadline_misses,
        };
        let t = monotonic_ns();
        let published = if last {
            stats.publish_last(&counters, self.timers, t).map(|()| true)
        } else {
            stats.publish_if_due(&counters, self.timers, t)
        };
        match published {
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

    /// Counts a failed publication (a failed notification delivered its
    /// sample and is counted by the port).
    fn published(&mut self, result: Result<(), IpcError>, now_ns: u64) {
        match result {
            Ok(()) | Err(IpcError::Notify { .. }) => {}
            Err(e) => {
                self.c.publish_errors += 1;
                if let Some(n) = self.io_warn.hit(now_ns) {
                    tracing::warn!(count = n, "publish failed: {e}");
                }
            }
        }
    }
}

/// The cycles of a scenario of `duration_s` seconds; refuses a duration
/// outside `(0, MAX_DURATION_S]`.
pub fn scenario_cycles(duration_s: f64) -> Result<u64, ExitError> {
    if !(duration_s.is_finite() && duration_s > 0.0 && duration_s <= MAX_DURATION_S) {
        return Err(ExitError::new(
            EXIT_USAGE,
            anyhow::anyhow!("run.duration_s: must be in (0, {MAX_DURATION_S}] s, got {duration_s}"),
        ));
    }
    Ok((duration_s * 1e9 / PERIOD_NS as f64).round() as u64)
}

/// Reads a `--resume FILE` (an `hw/state` sample as JSON, written by the
/// supervisor) and checks that it is usable for a scenario of `cycles`.
pub fn read_resume(path: &Path, cycles: u64) -> Result<PlantSnapshot, ExitError> {
    let usage = |m: String| ExitError::new(EXIT_USAGE, anyhow::anyhow!(m));
    let text = std::fs::read_to_string(path)
        .map_err(|e| usage(format!("--resume {}: cannot read: {e}", path.display())))?;
    let snap: PlantSnapshot = serde_json::from_str(&text)
        .map_err(|e| usage(format!("--resume {}: {e}", path.display())))?;
    if !snap.is_finite() || snap.header.cycle >= cycles {
        return Err(usage(format!(
            "--resume {}: not a usable snapshot (non-finite, or cycle {} not before the \
             scenario's {cycles})",
            path.display(),
            snap.header.cycle
        )));
    }
    Ok(snap)
}

/// The whole life of a hardware process around [`TickLoop`]: `--resume`,
/// real-time settings, every port, `NAME.ready`, the wait for the chain,
/// `cycles` ticks (from the cycle after the snapshot when resumed), the
/// safe state, then the histograms (the standard four, `tick_jitter`,
/// `e2e_latency`, with the standby `e2e_primary` and `e2e_standby`) and
/// `NAME.counters.json`.
pub fn run_hardware<H: Hardware>(proc: &Process, hw: &mut H, cycles: u64) -> anyhow::Result<()> {
    let resume = match &proc.args().resume {
        Some(path) => {
            let snap = read_resume(path, cycles)?;
            hw.resume(&snap).map_err(|e| {
                ExitError::new(
                    EXIT_USAGE,
                    anyhow::anyhow!("--resume {}: {e}", path.display()),
                )
            })?;
            Some(snap.header.cycle)
        }
        None => None,
    };

    #[derive(serde::Deserialize)]
    struct Cfg {
        #[serde(default)]
        redundancy: RedundancyConfig,
    }
    let redundancy = proc.config::<Cfg>()?.redundancy;
    // Ports first, real-time placement once they exist (as a stage does).
    let node = proc.node()?;
    let mut ports = HwPorts::all(&node, proc, redundancy.standby)?;
    let mut timers = StageTimers::new()?;
    let hists = ClockHists::add(&mut timers, redundancy.standby)?;
    proc.apply_rt()?;
    proc.write_ready()?;

    let mut c = TickCounters {
        process: proc.name(),
        epoch: proc.epoch(),
        cycles_planned: cycles,
        resumed_after_cycle: resume,
        stopped_by: "not connected",
        ..TickCounters::default()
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
        None => wait_connected(&ports)?,
    };
    if connected {
        tracing::info!(cycles, epoch = proc.epoch(), "chain connected; ticking");
        let from = resume.map_or(0, |k| k + 1);
        let mut clock = TickLoop {
            hw: &mut *hw,
            ports: &mut ports,
            timers: &mut timers,
            hists,
            deadline_ns: proc.deadline_ns(),
            c: &mut c,
            io_warn: RateLimited::default(),
            vote: vote::Vote::new(&redundancy),
        };
        let stopped = clock.run(from, cycles);
        let served = clock.vote.finish().clone();
        c.stopped_by = stopped;
        c.redundancy = Some(served);
    } else if shutdown_requested() {
        c.stopped_by = "signal";
    }
    // The drives' safe state: braked when nothing commands them any more.
    c.braked_at_exit = hw.enter_safe_state();

    c.input = ports.cmd.counters();
    c.input_standby = ports.cmd_b.as_ref().map(Input::counters);
    c.lost = c.input.lost() + c.input_standby.map_or(0, |i| i.lost());
    c.notify_failures = ports.notify_failures();
    c.raw_preloaned = ports.raw.sent_preloaned();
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
    drop(ports);
    drop(node);
    Ok(())
}
