//! The whole life of a downstream stage process around its pure `step`:
//! [`run_stage`].

use std::fmt::Debug;
use std::time::Duration;

use iceoryx2::prelude::ZeroCopySend;
use serde::Serialize;
use shared_types::services::CONTROL_SUBSCRIBER_BUFFER;
use shared_types::{HasHeader, Header, Ranges, SeqTracker, Validate, FLAG_LAST_CYCLE, PERIOD_NS};

use crate::clock::{age_ns, monotonic_ns};
use crate::cycle::{run_loop, Control, CycleError, LoopExit, LoopSettings, WakeReason, WarmBudget};
use crate::ipc::{Input, InputCounters, IpcError, IpcNode, Output};
use crate::process::{Process, RateLimited, RejectCounts};
use crate::stats::{Counters, StatsPublisher};
use crate::timing::{HistId, StageTimers};

mod sidecar;
pub use sidecar::{BetweenSteps, Sidecar};

/// A downstream stage counts its input as silent after this many periods
/// without a sample.
pub const SILENCE_PERIODS: u64 = 5;
/// A sample older than this on receipt is rejected as stale (ns).
pub const STALE_AFTER_NS: u64 = SILENCE_PERIODS * PERIOD_NS;

/// `NAME.counters.json` of a downstream stage.
#[derive(Debug, Clone, Serialize)]
pub struct StageCounters {
    /// The process name.
    pub process: &'static str,
    /// The publisher epoch of this start.
    pub epoch: u32,
    /// Cycles computed (outputs published or attempted).
    pub cycles: u64,
    /// Input samples rejected by validation, all reasons.
    pub rejected: u64,
    /// The same per reason.
    pub rejected_by_reason: RejectCounts,
    /// Input samples published upstream that this stage did not act on
    /// (skipped in a drain plus overwritten in the buffer).
    pub lost: u64,
    /// The input port's own counters.
    pub input: InputCounters,
    /// Times the input went silent (no sample for [`SILENCE_PERIODS`]
    /// periods) after it had been live; silence before the first sample is
    /// not counted.
    pub input_silent: u64,
    /// Silence deadlines hit while the input was silent (one per
    /// [`SILENCE_PERIODS`] periods of silence, before the first sample too).
    pub input_silent_deadlines: u64,
    /// Outputs older than `processes.NAME.deadline_us` (from `origin_ns`) on publish.
    pub deadline_misses: u64,
    /// Cycles whose compute time exceeded one period.
    pub overruns: u64,
    /// Publications that failed (loan or send); the cycle's output is lost.
    pub publish_errors: u64,
    /// Notifications that failed (their samples were delivered).
    pub notify_failures: u64,
    /// Receive errors on the input.
    pub receive_errors: u64,
    /// `diag/stats` samples published.
    pub stats_published: u64,
    /// Warm-ups stepped ([`crate::cycle::LoopSettings::warm_lead`]).
    pub warm_ups: u64,
    /// Outputs published in a sample loaned in the slack before
    /// ([`crate::ipc::Output::preloan`], at each warm-up's wake, stepped or
    /// left out): their loan was off the path.
    pub preloaned_publishes: u64,
    /// Warm-ups left out because they would not have ended
    /// [`crate::cycle::WARM_GUARD_NS`] before the next tick.
    pub warm_ups_skipped: u64,
    /// The stage's own counters.
    pub stage: serde_json::Value,
}

/// The whole life of a downstream stage process around `step`:
///
/// 1. the node, the input on the process's input service of the topology
///    table (control-path buffer), the output on its first output service
///    (with this start's epoch), `diag/stats`;
/// 2. then the real-time settings, `NAME.rt.json` and `NAME.ready` (so
///    that a restarting stage opens its ports below the running chain's
///    priorities);
/// 3. [`run_loop`] woken by the input, with a silence deadline of
///    [`SILENCE_PERIODS`] periods and the 10 Hz stats tick; per wake:
///    validate every queued sample (payload: [`Validate`]; header: a
///    [`SeqTracker`] for order, epoch and freshness, [`STALE_AFTER_NS`]),
///    `step(stage, &newest_valid, now)`, publish it stamped, record input age,
///    compute time, output age and period, count deadline misses
///    (output age > `processes.NAME.deadline_us`);
/// 4. with `processes.NAME.warm_lead_us` > 0, a warm-up that long before
///    each next sample is due ([`LoopSettings::warm_lead`]): a scratch copy
///    of the stage (made once; copied over, which allocates nothing for a
///    stage without heap memory) steps on the last sample made the next
///    cycle's, its output dropped, after the drain's checks ran on it
///    (a copy of the tracker): nothing published, counted or timed; and at
///    that wake, stepped or left out, the next output's sample loaned
///    ([`crate::ipc::Output::preloan`]): the publish after the step then
///    takes it, with no loan on the path from the input to the publish;
/// 5. on SIGTERM/SIGINT: the histograms and `NAME.counters.json` (with
///    `own_counters(stage)` under `"stage"`).
///
/// Rejected samples are counted per reason, with at most one warning line
/// per second. Nothing in the per-cycle path allocates (the warning line
/// formats, at most once per second).
pub fn run_stage<S, In, Out, F, C>(
    proc: &Process,
    stage: &mut S,
    step: F,
    own_counters: C,
) -> anyhow::Result<()>
where
    S: Clone,
    In: Debug + Copy + ZeroCopySend + HasHeader + Validate + 'static,
    Out: Debug + Copy + ZeroCopySend + HasHeader + 'static,
    F: FnMut(&mut S, &In, u64) -> Out,
    C: FnOnce(&S) -> serde_json::Value,
{
    run_stage_with(proc, stage, step, |_| Ok(()), own_counters)
}

/// [`run_stage`] with a [`Sidecar`], made by `sidecar` on the process's
/// node once the input exists (before `NAME.ready`).
pub fn run_stage_with<S, In, Out, F, K, M, C>(
    proc: &Process,
    stage: &mut S,
    step: F,
    sidecar: M,
    own_counters: C,
) -> anyhow::Result<()>
where
    S: Clone,
    In: Debug + Copy + ZeroCopySend + HasHeader + Validate + 'static,
    Out: Debug + Copy + ZeroCopySend + HasHeader + 'static,
    F: FnMut(&mut S, &In, u64) -> Out,
    K: Sidecar<S>,
    M: FnOnce(&IpcNode) -> anyhow::Result<K>,
    C: FnOnce(&S) -> serde_json::Value,
{
    let (input_service, output_service) = stage_services(proc)?;
    // Every port first, at the priority the process was started with; the
    // real-time placement once they exist. Opening services and mapping
    // their memory takes milliseconds: at the stage's priority on the
    // chain's CPU a restarting stage would hold off the running chain
    // (the standby's) for as long.
    let node = proc.node()?;
    // A stage that polls its input at a phase after each tick has no
    // listener on it (the standby's sensor: the hardware's publish then
    // wakes the primary sensor alone).
    let poll_phase = proc.spec().input_poll_phase();
    let input = match poll_phase {
        Some(_) => node.input_polled::<In>(input_service, CONTROL_SUBSCRIBER_BUFFER)?,
        None => node.input::<In>(input_service)?,
    };
    let mut side = sidecar(&node)?;
    // The warm-up's scratch copy of the stage, made once (a stage holds no
    // heap memory: copying it over does not allocate).
    let warm_lead = match proc.settings().warm_lead_us {
        0 => None,
        us => Some(Duration::from_micros(u64::from(us))),
    };
    let mut scratch = warm_lead.map(|_| stage.clone());
    let mut stage_loop = StageLoop::new(proc, &node, &input, output_service, stage, step)?;
    proc.apply_rt()?;
    proc.write_ready()?;
    tracing::info!(
        input = input_service,
        output = output_service,
        epoch = proc.epoch(),
        "ready"
    );

    let settings = LoopSettings {
        poll_phase,
        warm_lead,
        ..LoopSettings::new(Duration::from_nanos(SILENCE_PERIODS * PERIOD_NS))
    };
    let mut between = BetweenSteps::default();
    let exit = run_loop(&input, settings, |reason| {
        match reason {
            WakeReason::Input => {
                let b = &mut between;
                stage_loop.on_input(|stage, h, now| {
                    if b.take() {
                        side.between_steps(stage, now);
                    }
                    side.before_step(stage, h, now);
                });
                if stage_loop.stepped {
                    between.stepped();
                }
            }
            WakeReason::Deadline => stage_loop.on_silence(),
            WakeReason::Tick => {
                stage_loop.on_tick();
                side.on_tick(stage_loop.stage, monotonic_ns());
            }
            WakeReason::Warm => {
                // off the chain's path: the next sample is not due yet
                if between.take() {
                    side.between_steps(stage_loop.stage, monotonic_ns());
                }
                if let Some(scratch) = scratch.as_mut() {
                    stage_loop.warm(scratch);
                }
            }
        }
        Control::Continue
    });

    stage_loop.finish(proc, exit, own_counters)?;
    drop(side);
    drop(input);
    drop(node);
    Ok(())
}

/// The process's input service and its first output service, from the
/// topology table.
fn stage_services(proc: &Process) -> anyhow::Result<(&'static str, &'static str)> {
    let (Some(&input_service), Some(&output_service)) =
        (proc.spec().inputs.first(), proc.spec().outputs.first())
    else {
        anyhow::bail!(
            "{} has no input or no output in the topology table",
            proc.name()
        );
    };
    Ok((input_service, output_service))
}

impl StageCounters {
    /// All zero, for process `process` started with `epoch`.
    fn new(process: &'static str, epoch: u32) -> Self {
        StageCounters {
            process,
            epoch,
            cycles: 0,
            rejected: 0,
            rejected_by_reason: RejectCounts::default(),
            lost: 0,
            input: InputCounters::default(),
            input_silent: 0,
            input_silent_deadlines: 0,
            deadline_misses: 0,
            overruns: 0,
            publish_errors: 0,
            notify_failures: 0,
            receive_errors: 0,
            stats_published: 0,
            warm_ups: 0,
            preloaned_publishes: 0,
            warm_ups_skipped: 0,
            stage: serde_json::Value::Null,
        }
    }
}

/// What [`run_stage`]'s loop works with from wake to wake: the ports, the
/// stage and its `step`, the checks of the input, the counters and the rate
/// limits of the warning lines.
struct StageLoop<'a, S, In, Out, F>
where
    In: Debug + Copy + ZeroCopySend + HasHeader + Validate + 'static,
    Out: Debug + Copy + ZeroCopySend + HasHeader + 'static,
{
    input_service: &'static str,
    input: &'a Input<In>,
    output: Output<Out>,
    stats: StatsPublisher,
    timers: StageTimers,
    /// `wake_age`: the input's age when the stage woke for it, before the
    /// drain and validation that `input_age` (taken after them) includes.
    wake_age: HistId,
    stage: &'a mut S,
    step: F,
    ranges: Ranges,
    deadline_ns: u64,
    tracker: SeqTracker,
    c: StageCounters,
    /// A sample came since the input last went silent.
    live: bool,
    /// A sample flagged as the scenario's last cycle came.
    ended: bool,
    /// The last sample stepped on.
    last: Option<In>,
    /// The last input wake stepped (and published).
    stepped: bool,
    /// What a warm-up takes.
    warm: WarmBudget,
    reject_warn: RateLimited,
    silent_warn: RateLimited,
    io_warn: RateLimited,
}

impl<'a, S, In, Out, F> StageLoop<'a, S, In, Out, F>
where
    In: Debug + Copy + ZeroCopySend + HasHeader + Validate + 'static,
    Out: Debug + Copy + ZeroCopySend + HasHeader + 'static,
    F: FnMut(&mut S, &In, u64) -> Out,
{
    /// Opens the output on `output_service` (with this start's epoch) and
    /// `diag/stats`.
    fn new(
        proc: &Process,
        node: &IpcNode,
        input: &'a Input<In>,
        output_service: &'static str,
        stage: &'a mut S,
        step: F,
    ) -> anyhow::Result<Self> {
        let input_service = input.service();
        let mut output = node.output::<Out>(output_service)?;
        output.set_epoch(proc.epoch());
        let stats = StatsPublisher::new(node, proc.spec())?;
        let mut timers = StageTimers::new()?;
        let wake_age = timers.add("wake_age")?;
        Ok(StageLoop {
            input_service,
            input,
            output,
            stats,
            timers,
            wake_age,
            stage,
            step,
            ranges: Ranges::default(),
            deadline_ns: proc.deadline_ns(),
            tracker: SeqTracker::default(),
            c: StageCounters::new(proc.name(), proc.epoch()),
            live: false,
            ended: false,
            last: None,
            stepped: false,
            warm: WarmBudget::default(),
            reject_warn: RateLimited::default(),
            silent_warn: RateLimited::default(),
            io_warn: RateLimited::default(),
        })
    }

    /// The input was notified: drain it, step on the newest valid sample
    /// (`before` first, with its header), publish the output stamped and
    /// record the timing.
    fn on_input(&mut self, before: impl FnOnce(&mut S, &Header, u64)) {
        let t_wake = monotonic_ns();
        self.stepped = false;
        if let Some(sample) = self.drain(t_wake) {
            let wake_age = age_ns(t_wake, sample.header().origin_ns);
            self.timers.record(self.wake_age, wake_age);
            self.step_and_publish(&sample, before);
            self.stepped = true;
        }
    }

    /// Every queued sample is validated, oldest first ([`Self::admit`]); the
    /// newest valid one is stepped on (a bad sample, e.g. a foreign
    /// publisher's, never hides a good one queued before it). None if no
    /// valid sample was queued, or on a receive error (counted).
    fn drain(&mut self, t_wake: u64) -> Option<In> {
        let input = self.input;
        match input.drain_valid(|sample| self.admit(sample, t_wake)) {
            Ok(sample) => sample,
            Err(e) => {
                self.c.receive_errors += 1;
                if let Some(n) = self.io_warn.hit(monotonic_ns()) {
                    tracing::warn!(count = n, "receive failed: {e}");
                }
                None
            }
        }
    }

    /// Whether `sample`, drained at `t_wake`, passes its payload's
    /// [`Validate`] and the header's [`SeqTracker`]; a rejection is counted
    /// per reason, with at most one warning line per second.
    fn admit(&mut self, sample: &In, t_wake: u64) -> bool {
        let h = *sample.header();
        let checked = sample
            .validate(&self.ranges)
            .and_then(|()| self.tracker.check(&h, t_wake, STALE_AFTER_NS));
        let Err(r) = checked else { return true };
        self.c.rejected_by_reason.count(&r);
        self.c.rejected += 1;
        if let Some(n) = self.reject_warn.hit(t_wake) {
            tracing::warn!(
                service = self.input_service,
                reason = r.name(),
                field = r.field(),
                count = n,
                total = self.c.rejected,
                "input samples rejected (at most one line per second)"
            );
        }
        false
    }

    /// One cycle on a valid `sample`: input age, `step`, compute time,
    /// the stamped publication, output age and deadline miss.
    fn step_and_publish(&mut self, sample: &In, before: impl FnOnce(&mut S, &Header, u64)) {
        let now = monotonic_ns();
        self.live = true;
        self.last = Some(*sample);
        self.ended |= sample.header().flags & FLAG_LAST_CYCLE != 0;
        self.timers.record_arrival(now);
        self.timers.record(
            StageTimers::INPUT_AGE,
            age_ns(now, sample.header().origin_ns),
        );
        before(self.stage, sample.header(), now);
        let out = (self.step)(self.stage, sample, now);
        let t_out = monotonic_ns();
        let compute = t_out.saturating_sub(now);
        self.timers.record(StageTimers::COMPUTE, compute);
        if compute > PERIOD_NS {
            self.c.overruns += 1;
        }
        self.c.cycles += 1;
        match self.output.publish_stamped(out, t_out) {
            Ok(()) | Err(IpcError::Notify { .. }) => {}
            Err(e) => {
                self.c.publish_errors += 1;
                if let Some(n) = self.io_warn.hit(t_out) {
                    tracing::warn!(count = n, "publish failed: {e}");
                }
            }
        }
        let out_age = age_ns(t_out, out.header().origin_ns);
        self.timers.record(StageTimers::OUTPUT_AGE, out_age);
        if out_age > self.deadline_ns {
            self.c.deadline_misses += 1;
        }
    }

    /// The caches warmed for the next sample: `scratch` (a copy of the
    /// stage) stepped on the last sample made the next cycle's, its output
    /// dropped. Nothing is published.
    ///
    /// Unless, by what the recent warm-ups took, it would not end
    /// [`crate::cycle::WARM_GUARD_NS`] before the next tick (the last
    /// sample's `origin_ns` plus a period): the four stages' warm-ups are
    /// due at the same time and run one after another, and one still
    /// running at the tick would hold off this stage's real step until it
    /// ends (the chain ahead pre-empts it, and it resumes when the stage
    /// before this one blocks).
    fn warm(&mut self, scratch: &mut S)
    where
        S: Clone,
    {
        let Some(mut next) = self.last else { return };
        let t0 = monotonic_ns();
        let tick = next.header().origin_ns.saturating_add(PERIOD_NS);
        if !self.warm.fits(t0, tick) {
            self.c.warm_ups_skipped += 1;
            self.output.preloan();
            return;
        }
        scratch.clone_from(self.stage);
        let h = next.header_mut();
        h.cycle = h.cycle.wrapping_add(1);
        h.origin_ns = h.origin_ns.wrapping_add(PERIOD_NS);
        h.seq = h.seq.wrapping_add(1);
        // the drain's checks too, on copies: the next sample's admission
        // finds their code and data in the caches
        let now = monotonic_ns();
        let mut tracker = self.tracker;
        let _ = std::hint::black_box(
            next.validate(&self.ranges)
                .and_then(|()| tracker.check(next.header(), now, STALE_AFTER_NS)),
        );
        let _ = std::hint::black_box((self.step)(scratch, &next, now));
        // the next publish's loan, last: off the path, and its code and
        // data the freshest in the caches when the sample comes
        self.output.preloan();
        self.warm.took(monotonic_ns().saturating_sub(t0));
        self.c.warm_ups += 1;
    }

    /// The input's silence deadline passed.
    fn on_silence(&mut self) {
        if self.ended {
            // The scenario's last cycle went by: the silence is the end
            // of the run (the supervisor stops this process next).
            if self.live {
                self.live = false;
                tracing::info!(
                    service = self.input_service,
                    "input ended after the last cycle"
                );
            }
            return;
        }
        // Before the first sample (and after an upstream restart) the
        // peers appear: connect to them now, not in the first cycle.
        self.input.connect();
        self.output.connect();
        self.c.input_silent_deadlines += 1;
        if self.live {
            self.live = false;
            self.c.input_silent += 1;
            if let Some(n) = self.silent_warn.hit(monotonic_ns()) {
                tracing::warn!(
                    service = self.input_service,
                    count = n,
                    "input silent for {SILENCE_PERIODS} periods"
                );
            }
        }
    }

    /// The housekeeping tick: one `diag/stats` sample.
    fn on_tick(&mut self) {
        let counters = Counters {
            cycles: self.c.cycles,
            rejected: self.c.rejected,
            lost: self.input.counters().lost(),
            deadline_misses: self.c.deadline_misses,
        };
        match self.stats.publish(&counters, &self.timers, monotonic_ns()) {
            Ok(()) | Err(IpcError::Notify { .. }) => self.c.stats_published += 1,
            Err(e) => {
                if let Some(n) = self.io_warn.hit(monotonic_ns()) {
                    tracing::warn!(count = n, "stats publish failed: {e}");
                }
            }
        }
    }

    /// After the loop: the histograms and `NAME.counters.json` (with
    /// `own_counters(stage)` under `"stage"`), then the loop's own outcome
    /// and the last line; drops `diag/stats` and the output.
    fn finish<C>(
        self,
        proc: &Process,
        exit: Result<LoopExit, CycleError>,
        own_counters: C,
    ) -> anyhow::Result<()>
    where
        C: FnOnce(&S) -> serde_json::Value,
    {
        let StageLoop {
            input,
            output,
            stats,
            timers,
            stage,
            mut c,
            ..
        } = self;
        // Outputs first, even if the loop failed: they are what the run leaves.
        crate::alloc_count::freeze();
        c.input = input.counters();
        c.lost = c.input.lost();
        c.notify_failures = output.notify_failures();
        c.preloaned_publishes = output.sent_preloaned();
        c.stage = own_counters(stage);
        let written = proc
            .write_histograms(&timers)
            .and_then(|()| proc.write_counters(&c));
        let exit = exit?;
        written?;
        tracing::info!(
            ?exit,
            cycles = c.cycles,
            rejected = c.rejected,
            lost = c.lost,
            deadline_misses = c.deadline_misses,
            "done"
        );
        drop(stats);
        drop(output);
        Ok(())
    }
}
