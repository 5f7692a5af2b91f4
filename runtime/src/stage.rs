//! The whole life of a downstream stage process around its pure `step`:
//! [`run_stage`].

use std::fmt::Debug;
use std::time::Duration;

use iceoryx2::prelude::ZeroCopySend;
use serde::Serialize;
use shared_types::{HasHeader, Ranges, SeqTracker, Validate, FLAG_LAST_CYCLE, PERIOD_NS};

use crate::clock::{age_ns, monotonic_ns};
use crate::cycle::{run_loop, Control, LoopSettings, WakeReason};
use crate::ipc::{InputCounters, IpcError};
use crate::process::{Process, RateLimited, RejectCounts};
use crate::stats::{Counters, StatsPublisher};
use crate::timing::StageTimers;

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
    /// The stage's own counters.
    pub stage: serde_json::Value,
}

/// The whole life of a downstream stage process around `step`:
///
/// 1. real-time settings and `NAME.rt.json`;
/// 2. the node, the input on the process's input service of the topology
///    table (control-path buffer), the output on its first output service
///    (with this start's epoch), `diag/stats`, then `NAME.ready`;
/// 3. [`run_loop`] woken by the input, with a silence deadline of
///    [`SILENCE_PERIODS`] periods and the 10 Hz stats tick; per wake:
///    validate every queued sample (payload: [`Validate`]; header: a
///    [`SeqTracker`] for order, epoch and freshness, [`STALE_AFTER_NS`]),
///    `step(stage, &newest_valid, now)`, publish it stamped, record input age,
///    compute time, output age and period, count deadline misses
///    (output age > `processes.NAME.deadline_us`);
/// 4. on SIGTERM/SIGINT: the histograms and `NAME.counters.json` (with
///    `own_counters(stage)` under `"stage"`).
///
/// Rejected samples are counted per reason, with at most one warning line
/// per second. Nothing in the per-cycle path allocates (the warning line
/// formats, at most once per second).
pub fn run_stage<S, In, Out, F, C>(
    proc: &Process,
    stage: &mut S,
    mut step: F,
    own_counters: C,
) -> anyhow::Result<()>
where
    In: Debug + Copy + ZeroCopySend + HasHeader + Validate + 'static,
    Out: Debug + Copy + ZeroCopySend + HasHeader + 'static,
    F: FnMut(&mut S, &In, u64) -> Out,
    C: FnOnce(&S) -> serde_json::Value,
{
    let (Some(&input_service), Some(&output_service)) =
        (proc.spec().inputs.first(), proc.spec().outputs.first())
    else {
        anyhow::bail!(
            "{} has no input or no output in the topology table",
            proc.name()
        );
    };
    proc.apply_rt()?;

    let node = proc.node()?;
    let input = node.input::<In>(input_service)?;
    let mut output = node.output::<Out>(output_service)?;
    output.set_epoch(proc.epoch());
    let mut stats = StatsPublisher::new(&node, proc.spec())?;
    let mut timers = StageTimers::new()?;
    proc.write_ready()?;
    tracing::info!(
        input = input_service,
        output = output_service,
        epoch = proc.epoch(),
        "ready"
    );

    let ranges = Ranges::default();
    let deadline_ns = proc.deadline_ns();
    let mut tracker = SeqTracker::default();
    let mut c = StageCounters {
        process: proc.name(),
        epoch: proc.epoch(),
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
        stage: serde_json::Value::Null,
    };
    let mut live = false;
    let mut ended = false;
    let mut reject_warn = RateLimited::default();
    let mut silent_warn = RateLimited::default();
    let mut io_warn = RateLimited::default();

    let settings = LoopSettings::new(Duration::from_nanos(SILENCE_PERIODS * PERIOD_NS));
    let exit = run_loop(&[&input], settings, |reason| {
        match reason {
            WakeReason::Input(_) => {
                let t_wake = monotonic_ns();
                // Every queued sample is validated, oldest first; the newest
                // valid one is stepped on (a bad sample, e.g. a foreign
                // publisher's, never hides a good one queued before it).
                let drained = input.drain_valid(|sample| {
                    let h = *sample.header();
                    let checked = sample
                        .validate(&ranges)
                        .and_then(|()| tracker.check(&h, t_wake, STALE_AFTER_NS));
                    let Err(r) = checked else { return true };
                    c.rejected_by_reason.count(&r);
                    c.rejected += 1;
                    if let Some(n) = reject_warn.hit(t_wake) {
                        tracing::warn!(
                            service = input_service,
                            reason = r.name(),
                            field = r.field(),
                            count = n,
                            total = c.rejected,
                            "input samples rejected (at most one line per second)"
                        );
                    }
                    false
                });
                let sample = match drained {
                    Ok(Some(s)) => s,
                    Ok(None) => return Control::Continue,
                    Err(e) => {
                        c.receive_errors += 1;
                        if let Some(n) = io_warn.hit(monotonic_ns()) {
                            tracing::warn!(count = n, "receive failed: {e}");
                        }
                        return Control::Continue;
                    }
                };
                let now = monotonic_ns();
                live = true;
                ended |= sample.header().flags & FLAG_LAST_CYCLE != 0;
                timers.record_arrival(now);
                timers.record(
                    StageTimers::INPUT_AGE,
                    age_ns(now, sample.header().origin_ns),
                );
                let out = step(stage, &sample, now);
                let t_out = monotonic_ns();
                let compute = t_out.saturating_sub(now);
                timers.record(StageTimers::COMPUTE, compute);
                if compute > PERIOD_NS {
                    c.overruns += 1;
                }
                c.cycles += 1;
                match output.publish_stamped(out, t_out) {
                    Ok(()) | Err(IpcError::Notify { .. }) => {}
                    Err(e) => {
                        c.publish_errors += 1;
                        if let Some(n) = io_warn.hit(t_out) {
                            tracing::warn!(count = n, "publish failed: {e}");
                        }
                    }
                }
                let out_age = age_ns(t_out, out.header().origin_ns);
                timers.record(StageTimers::OUTPUT_AGE, out_age);
                if out_age > deadline_ns {
                    c.deadline_misses += 1;
                }
            }
            WakeReason::Deadline(_) if ended => {
                // The scenario's last cycle went by: the silence is the end
                // of the run (the supervisor stops this process next).
                if live {
                    live = false;
                    tracing::info!(service = input_service, "input ended after the last cycle");
                }
            }
            WakeReason::Deadline(_) => {
                c.input_silent_deadlines += 1;
                if live {
                    live = false;
                    c.input_silent += 1;
                    if let Some(n) = silent_warn.hit(monotonic_ns()) {
                        tracing::warn!(
                            service = input_service,
                            count = n,
                            "input silent for {SILENCE_PERIODS} periods"
                        );
                    }
                }
            }
            WakeReason::Tick => {
                let counters = Counters {
                    cycles: c.cycles,
                    rejected: c.rejected,
                    lost: input.counters().lost(),
                    deadline_misses: c.deadline_misses,
                };
                match stats.publish(&counters, &timers, monotonic_ns()) {
                    Ok(()) | Err(IpcError::Notify { .. }) => c.stats_published += 1,
                    Err(e) => {
                        if let Some(n) = io_warn.hit(monotonic_ns()) {
                            tracing::warn!(count = n, "stats publish failed: {e}");
                        }
                    }
                }
            }
        }
        Control::Continue
    });

    // Outputs first, even if the loop failed: they are what the run leaves.
    crate::alloc_count::freeze();
    c.input = input.counters();
    c.lost = c.input.lost();
    c.notify_failures = output.notify_failures();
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
    drop(input);
    drop(node);
    Ok(())
}
