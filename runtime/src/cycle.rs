//! The loop every downstream stage runs.
//!
//! [`run_loop`] blocks on the listener of its one input (`sem_wait`,
//! bounded by the thread's alarm, see [`crate::ipc::wait_on_until`]) until
//! a notification, the input's silence deadline ([`WakeReason::Deadline`])
//! or the housekeeping interval ([`WakeReason::Tick`], e.g. 10 Hz stats).
//! It never busy-waits and never allocates. It returns on SIGINT / SIGTERM,
//! on [`Control::Stop`], or when [`crate::shutdown::request_shutdown`] was
//! called.
//!
//! One input per loop: a listener of the stack's [`crate::ipc::Transport`]
//! has no file descriptor, so no WaitSet can gather several. An input
//! without a listener is polled at a phase after each tick instead
//! ([`LoopSettings::poll_phase`], the standby's sensor): the loop sleeps
//! to its next poll and calls [`WakeReason::Input`] then.
//!
//! A stage may warm up before each sample ([`LoopSettings::warm_lead`]):
//! the loop wakes once per sample received, `lead` before the next one is
//! due, with [`WakeReason::Warm`], and the stage steps a scratch copy of
//! itself then, so that the sample finds its code and data in the caches,
//! unless by what its recent warm-ups took it would not end before the
//! tick ([`WarmBudget`]).

use std::time::Duration;

use iceoryx2::port::listener::Listener;
use shared_types::PERIOD_NS;

use crate::ipc::{IpcError, Transport, Wakeable};

/// Why the loop woke up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WakeReason {
    /// The input was notified (call its `drain_latest`).
    Input,
    /// The input has been silent for the loop's deadline (repeats every
    /// deadline while it stays silent).
    Deadline,
    /// The housekeeping interval elapsed.
    Tick,
    /// The next sample is due in [`LoopSettings::warm_lead`]: warm the
    /// caches for it.
    Warm,
}

/// What the callback wants next.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Control {
    /// Keep looping.
    Continue,
    /// Leave the loop ([`LoopExit::Stopped`]).
    Stop,
}

/// Why [`run_loop`] returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LoopExit {
    /// The callback returned [`Control::Stop`].
    Stopped,
    /// SIGINT or SIGTERM was received, or shutdown was requested.
    Shutdown,
}

/// Timing of the loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LoopSettings {
    /// An input silent for this long wakes the loop with
    /// [`WakeReason::Deadline`].
    pub deadline: Duration,
    /// Interval of [`WakeReason::Tick`]; `None` for no housekeeping ticks.
    pub housekeeping: Option<Duration>,
    /// `Some(phase)`: the input is polled (it has no listener), once a
    /// period at `phase` after the `origin_ns` of its newest sample plus
    /// one period ([`PERIOD_NS`]), every [`POLL_RETRY_NS`] while the next
    /// sample is not there yet, and every period once the input has been
    /// silent for [`POLL_SLOW_AFTER_NS`]. `None`: the input's listener
    /// wakes the loop.
    pub poll_phase: Option<Duration>,
    /// `Some(lead)`: wake with [`WakeReason::Warm`] this long before the
    /// next sample is due (the `origin_ns` of the newest plus one period),
    /// once per sample received, when that is still ahead by more than the
    /// shortest wait. `None`: no warm-up.
    pub warm_lead: Option<Duration>,
}

impl LoopSettings {
    /// `deadline` per input and a 10 Hz housekeeping tick.
    pub fn new(deadline: Duration) -> Self {
        LoopSettings {
            deadline,
            housekeeping: Some(Duration::from_millis(100)),
            poll_phase: None,
            warm_lead: None,
        }
    }
}

/// A phase-polled input whose next sample is not there yet is polled again
/// this much later.
pub const POLL_RETRY_NS: u64 = 100_000;
/// A phase-polled input silent this long is polled once a period.
pub const POLL_SLOW_AFTER_NS: u64 = 3 * PERIOD_NS;

/// Errors of the loop.
#[derive(Debug, thiserror::Error)]
pub enum CycleError {
    /// The input has no listener (a polled input cannot be waited on).
    #[error("cannot wait on {0}: a polled input (no listener) cannot be waited on")]
    Polled(&'static str),
    /// The wait or consuming the input's events failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
}

/// Runs the loop until shutdown or [`Control::Stop`].
///
/// `on_wake` is called once per wake reason; on [`WakeReason::Input`] it
/// drains the input, computes, publishes and records. Several reasons can
/// come in one wake-up (a tick and a deadline).
///
/// The loop waits on the input's listener until its next silence deadline
/// or the next housekeeping tick, whichever is first. A notification wakes
/// [`WakeReason::Input`] (its events are consumed by the wait) and restarts
/// the input's deadline; a silent input wakes [`WakeReason::Deadline`] once
/// per `settings.deadline`; ticks keep their own schedule (a late tick is
/// not repeated) but run no sooner than [`TICK_AFTER_INPUT_NS`] after the
/// last sample, when the chain downstream is idle.
pub fn run_loop<F>(
    input: &dyn Wakeable,
    settings: LoopSettings,
    mut on_wake: F,
) -> Result<LoopExit, CycleError>
where
    F: FnMut(WakeReason) -> Control,
{
    use crate::clock::monotonic_ns;
    use crate::ipc::Waited;

    let poll_phase_ns = settings.poll_phase.map(|p| p.as_nanos() as u64);
    let listener = match poll_phase_ns {
        Some(_) => None,
        None => Some(listener_of(input)?),
    };
    let _disarm = crate::ipc::alarm::DisarmOnDrop;
    let deadline_ns = (settings.deadline.as_nanos() as u64).max(MIN_WAIT_NS);
    let tick_ns = settings
        .housekeeping
        .map(|p| (p.as_nanos() as u64).max(MIN_WAIT_NS));
    let start = monotonic_ns();
    let mut next_deadline = start + deadline_ns;
    let mut next_tick = tick_ns.map(|p| start + p);
    // When the last sample was taken: the tick waits for the chain
    // downstream to be done with it.
    let mut last_input = 0u64;
    // A polled input: when to look next, and the newest sample seen.
    let mut next_poll = start;
    let mut seen_origin = input.newest_origin_ns();
    let warm_lead_ns = settings.warm_lead.map(|l| l.as_nanos() as u64);
    let mut next_warm: Option<u64> = None;
    // After a warm-up, where the alarm waits for the next one (a period
    // on) until a sample says when that is: the next warm-up keeps this
    // time if it is at most WARM_KEEP_NS late, so that the alarm is not
    // re-armed after the step, on the chain's path.
    let mut warm_guess: Option<u64> = None;
    // After a sample: the warm-up before the next one, if it is still ahead.
    let warm_after = |now: u64, guess: Option<u64>| -> Option<u64> {
        let lead = warm_lead_ns?;
        let origin = input.newest_origin_ns();
        let at = (origin + PERIOD_NS).checked_sub(lead)?;
        let at = match guess {
            Some(g) if g >= at && g - at <= WARM_KEEP_NS => g,
            _ => at,
        };
        (origin > 0 && at > now + MIN_WAIT_NS).then_some(at)
    };
    loop {
        if crate::shutdown::shutdown_requested() {
            return Ok(LoopExit::Shutdown);
        }
        let mut now = monotonic_ns();
        if let Some(phase) = poll_phase_ns {
            if now >= next_poll {
                if on_wake(WakeReason::Input) == Control::Stop {
                    return Ok(LoopExit::Stopped);
                }
                now = monotonic_ns();
                let origin = input.newest_origin_ns();
                if origin > seen_origin {
                    seen_origin = origin;
                    last_input = now;
                    next_deadline = now + deadline_ns;
                    next_poll = (origin + PERIOD_NS + phase).max(now + MIN_WAIT_NS);
                    next_warm = warm_after(now, warm_guess.take());
                } else if now.saturating_sub(last_input) < POLL_SLOW_AFTER_NS {
                    next_poll = now + POLL_RETRY_NS;
                } else {
                    next_poll = now + PERIOD_NS;
                }
            }
        }
        if let (Some(t), Some(p)) = (next_tick, tick_ns) {
            if now >= t.max(last_input + TICK_AFTER_INPUT_NS) {
                let mut n = t + p;
                if n <= now {
                    n = now + p;
                }
                next_tick = Some(n);
                if on_wake(WakeReason::Tick) == Control::Stop {
                    return Ok(LoopExit::Stopped);
                }
            }
        }
        if now >= next_deadline {
            next_deadline = now + deadline_ns;
            if on_wake(WakeReason::Deadline) == Control::Stop {
                return Ok(LoopExit::Stopped);
            }
        }
        if let Some(w) = next_warm.filter(|&w| now >= w) {
            next_warm = None;
            warm_guess = Some(w + PERIOD_NS);
            if on_wake(WakeReason::Warm) == Control::Stop {
                return Ok(LoopExit::Stopped);
            }
        }
        if warm_guess.is_some_and(|g| now >= g) {
            // no sample came since the last warm-up: none before the next
            warm_guess = None;
        }
        let mut wake_at = next_tick.map_or(next_deadline, |t| {
            t.max(last_input + TICK_AFTER_INPUT_NS).min(next_deadline)
        });
        if poll_phase_ns.is_some() {
            wake_at = wake_at.min(next_poll);
        }
        if let Some(w) = next_warm.or(warm_guess) {
            wake_at = wake_at.min(w);
        }
        // `sem_wait` on the listener's semaphore, bounded by the thread's
        // alarm; the wait consumes the events. With a sample every cycle
        // and no warm-up the alarm is re-armed one cycle in four and never
        // fires; with a warm-up it fires once a cycle, for the warm-up.
        // A polled input sleeps to its next poll (no listener).
        match crate::ipc::wait_on_until(listener, wake_at) {
            Waited::Deadline => {}
            Waited::Notified => {
                // The wait consumed the events; the input's drain consumes
                // those of samples that come meanwhile.
                last_input = monotonic_ns();
                next_deadline = last_input + deadline_ns;
                if on_wake(WakeReason::Input) == Control::Stop {
                    return Ok(LoopExit::Stopped);
                }
                next_warm = warm_after(monotonic_ns(), warm_guess.take());
            }
            Waited::Interrupted => {
                // SIGCONT after SIGSTOP interrupts the wait too, and so
                // does an early alarm: only a termination signal ends the
                // loop.
                if crate::shutdown::interrupted_by_termination() {
                    return Ok(LoopExit::Shutdown);
                }
            }
            Waited::Failed(code) => {
                return Err(CycleError::Ipc(IpcError::Listen {
                    service: input.wake_service(),
                    reason: format!("waiting failed (code {code})"),
                }))
            }
        }
    }
}

/// A warm-up is taken up to this much after its time when that is where
/// the alarm already waits (a period after the last warm-up): the
/// hardware's wake moves a few µs from tick to tick.
pub const WARM_KEEP_NS: u64 = 25_000;

/// The shortest wait: a deadline or a tick closer than this is taken as
/// due.
const MIN_WAIT_NS: u64 = 20_000;

/// A due tick runs no sooner than this after the last sample was taken.
/// The stages of a chain share a CPU under falling priorities: the next
/// stage runs only when this one blocks, so work done right after a
/// cycle delays the whole chain downstream. The tick's work (the 10 Hz
/// stats: percentiles of every histogram, tens of µs) waits until the chain
/// is done with the cycle (about 0.1 ms of the 1 ms period), and its alarm
/// wakes the stage then.
pub const TICK_AFTER_INPUT_NS: u64 = 300_000;

/// The listener to wait on; a polled input has none.
fn listener_of(input: &dyn Wakeable) -> Result<&Listener<Transport>, CycleError> {
    input
        .wake_listener()
        .ok_or_else(|| CycleError::Polled(input.wake_service()))
}

/// A warm-up is stepped only if, by what the recent ones took, it ends at
/// least this long before the next tick: the hardware's wake moves by its
/// jitter (about 12 µs p50) from tick to tick.
pub const WARM_GUARD_NS: u64 = 20_000;

/// What a stage's warm-up takes, and whether the next one fits before the
/// tick: the longest of the recent warm-ups, decaying by a sixteenth at
/// every warm-up wake (stepped or not), so that one slow warm-up leaves
/// out the next few and not all of them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct WarmBudget {
    cost_ns: u64,
}

impl WarmBudget {
    /// At a warm-up wake at `now_ns`: whether a warm-up ends
    /// [`WARM_GUARD_NS`] before `tick_ns`.
    pub fn fits(&mut self, now_ns: u64, tick_ns: u64) -> bool {
        self.cost_ns -= self.cost_ns / 16;
        now_ns.saturating_add(self.cost_ns + WARM_GUARD_NS) <= tick_ns
    }

    /// A warm-up took `ns`.
    pub fn took(&mut self, ns: u64) {
        self.cost_ns = self.cost_ns.max(ns);
    }

    /// What the next warm-up is expected to take (ns).
    pub fn cost_ns(&self) -> u64 {
        self.cost_ns
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const US: u64 = 1_000;

    #[test]
    fn a_warm_up_runs_only_when_it_ends_before_the_tick() {
        let tick = 10_000 * US;
        let mut b = WarmBudget::default();
        // nothing known yet: anything up to the guard fits
        assert!(b.fits(tick - WARM_GUARD_NS, tick));
        assert!(!b.fits(tick - WARM_GUARD_NS + 1, tick));
        b.took(16 * US);
        // 16 µs, a sixteenth less at this wake: 15 µs + the guard
        assert!(b.fits(tick - 35 * US, tick));
        assert_eq!(b.cost_ns(), 15 * US);
        assert!(!b.fits(tick - 34 * US, tick));
    }

    #[test]
    fn one_slow_warm_up_leaves_out_a_few_and_then_they_run_again() {
        let mut b = WarmBudget::default();
        b.took(15 * US);
        // a host stall in the middle of one
        b.took(400 * US);
        // each cycle's warm-up wake is 200 µs before its tick
        let wake = |k: u64| k * 1_000 * US;
        let tick = |k: u64| wake(k) + 200 * US;
        let left_out = (1..200).take_while(|&k| !b.fits(wake(k), tick(k))).count();
        assert!((1..40).contains(&left_out), "{left_out} left out");
        // runs again at once after that, and a normal one takes over
        b.took(15 * US);
        assert!(b.fits(wake(300), tick(300)));
    }
}
