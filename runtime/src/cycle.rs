//! The WaitSet loop every downstream stage runs.
//!
//! [`run_loop`] blocks in one iceoryx2 WaitSet on the listeners of its
//! inputs, each attached with a deadline (a silent input wakes the loop with
//! [`WakeReason::Deadline`]), plus an optional interval for housekeeping
//! ([`WakeReason::Tick`], e.g. 10 Hz stats). It never busy-waits: before the
//! callback runs for an input, the loop consumes that input's listener
//! events, so the WaitSet cannot wake again for the same notification
//! (leaving them unconsumed is what makes a WaitSet spin, cf. iceoryx2 issue
//! #1680). It returns on SIGINT / SIGTERM, on [`Control::Stop`], or when
//! [`crate::shutdown::request_shutdown`] was called.

use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::{ipc, CallbackProgression, WaitSetAttachmentId, WaitSetBuilder};
use iceoryx2::waitset::{WaitSetGuard, WaitSetRunResult};

use crate::ipc::{IpcError, Wakeable};

/// Why the loop woke up. Indices are positions in the `inputs` slice given
/// to [`run_loop`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WakeReason {
    /// Input `i` was notified (its listener events are already consumed;
    /// call its `drain_latest`).
    Input(usize),
    /// Input `i` has been silent for the loop's deadline (repeats every
    /// deadline while it stays silent).
    Deadline(usize),
    /// The housekeeping interval elapsed.
    Tick,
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
}

impl LoopSettings {
    /// `deadline` per input and a 10 Hz housekeeping tick.
    pub fn new(deadline: Duration) -> Self {
        LoopSettings {
            deadline,
            housekeeping: Some(Duration::from_millis(100)),
        }
    }
}

/// Errors of the loop.
#[derive(Debug, thiserror::Error)]
pub enum CycleError {
    /// The WaitSet could not be created.
    #[error("cannot create the WaitSet: {0}")]
    Create(String),
    /// An input or the interval could not be attached.
    #[error("cannot attach {what} to the WaitSet: {reason}")]
    Attach {
        /// The service name or "housekeeping interval".
        what: &'static str,
        /// iceoryx2's reason.
        reason: String,
    },
    /// Nothing to wait on: no inputs and no housekeeping interval.
    #[error("run_loop needs at least one input or a housekeeping interval")]
    NothingToWaitOn,
    /// The wait itself failed.
    #[error("WaitSet wait failed: {0}")]
    Wait(String),
    /// Consuming an input's events failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
}

/// Runs the WaitSet loop until shutdown or [`Control::Stop`].
///
/// `on_wake` is called once per wake reason; it drains the input named by
/// [`WakeReason::Input`], computes, publishes and records. Several reasons
/// can arrive in one wake-up (e.g. a tick and an input).
///
/// With exactly one input (every stage of the control path) the loop waits
/// on that input's listener directly (`ppoll` on its socket, bounded by
/// the next deadline or tick): the same wake reasons and deadline
/// semantics, and no allocation per wake. With several inputs (the
/// recorder) it uses an iceoryx2 WaitSet; set-up allocates, and so does
/// iceoryx2 0.10's `wait_and_process_once` (it collects the triggered file
/// descriptors into small `Vec`s on every wake-up).
pub fn run_loop<F>(
    inputs: &[&dyn Wakeable],
    settings: LoopSettings,
    mut on_wake: F,
) -> Result<LoopExit, CycleError>
where
    F: FnMut(WakeReason) -> Control,
{
    if inputs.is_empty() && settings.housekeeping.is_none() {
        return Err(CycleError::NothingToWaitOn);
    }
    if let [input] = inputs {
        return single_input_loop(*input, settings, on_wake);
    }
    let waitset = WaitSetBuilder::new()
        .create::<ipc::Service>()
        .map_err(|e| CycleError::Create(format!("{e:?}")))?;

    let mut guards: Vec<WaitSetGuard<'_, '_, ipc::Service>> = Vec::with_capacity(inputs.len());
    for input in inputs {
        let guard = waitset
            .attach_deadline(listener_of(*input)?, settings.deadline)
            .map_err(|e| CycleError::Attach {
                what: input.wake_service(),
                reason: format!("{e:?}"),
            })?;
        guards.push(guard);
    }
    let tick = match settings.housekeeping {
        Some(period) => Some(
            waitset
                .attach_interval(period)
                .map_err(|e| CycleError::Attach {
                    what: "housekeeping interval",
                    reason: format!("{e:?}"),
                })?,
        ),
        None => None,
    };

    let mut stop = false;
    let mut failure: Option<IpcError> = None;
    loop {
        if crate::shutdown::shutdown_requested_no_consume() {
            return Ok(LoopExit::Shutdown);
        }
        let mut dispatch = |id: WaitSetAttachmentId<ipc::Service>| -> CallbackProgression {
            let reason = classify(&id, &guards, tick.as_ref());
            let Some(reason) = reason else {
                return CallbackProgression::Continue;
            };
            if let WakeReason::Input(i) = reason {
                if let Err(e) = inputs[i].consume_wake_events() {
                    failure = Some(e);
                    return CallbackProgression::Stop;
                }
            }
            match on_wake(reason) {
                Control::Continue => CallbackProgression::Continue,
                Control::Stop => {
                    stop = true;
                    CallbackProgression::Stop
                }
            }
        };
        let result = waitset.wait_and_process_once(&mut dispatch);
        if let Some(e) = failure.take() {
            return Err(CycleError::Ipc(e));
        }
        if stop {
            return Ok(LoopExit::Stopped);
        }
        match result {
            Ok(WaitSetRunResult::AllEventsHandled) | Ok(WaitSetRunResult::StopRequest) => {}
            Ok(WaitSetRunResult::TerminationRequest) => {
                crate::shutdown::latch();
                return Ok(LoopExit::Shutdown);
            }
            Ok(WaitSetRunResult::Interrupt) => {
                // Any EINTR lands here, e.g. SIGCONT after a SIGSTOP: only a
                // termination signal ends the loop.
                if crate::shutdown::interrupted_by_termination() {
                    return Ok(LoopExit::Shutdown);
                }
            }
            Err(e) => return Err(CycleError::Wait(format!("{e:?}"))),
        }
    }
}

/// The shortest wait handed to `timed_wait`: a zero timeout would block
/// forever on iceoryx2's socket-based listener (`SO_RCVTIMEO` 0).
const MIN_WAIT_NS: u64 = 20_000;

/// [`run_loop`] for one input without a WaitSet: `ppoll` on the input's
/// listener until its next silence deadline or the next
/// housekeeping tick, whichever is first. A notification wakes
/// [`WakeReason::Input`] (its events are consumed by the wait itself) and
/// restarts the input's deadline; a silent input wakes
/// [`WakeReason::Deadline`] once per `settings.deadline`; ticks keep their
/// own schedule (a late tick is not repeated). Never allocates, never
/// busy-waits.
fn single_input_loop<F>(
    input: &dyn Wakeable,
    settings: LoopSettings,
    mut on_wake: F,
) -> Result<LoopExit, CycleError>
where
    F: FnMut(WakeReason) -> Control,
{
    use crate::clock::monotonic_ns;
    use crate::ipc::Waited;

    let listener = listener_of(input)?;
    let deadline_ns = (settings.deadline.as_nanos() as u64).max(MIN_WAIT_NS);
    let tick_ns = settings
        .housekeeping
        .map(|p| (p.as_nanos() as u64).max(MIN_WAIT_NS));
    let start = monotonic_ns();
    let mut next_deadline = start + deadline_ns;
    let mut next_tick = tick_ns.map(|p| start + p);
    loop {
        if crate::shutdown::shutdown_requested() {
            return Ok(LoopExit::Shutdown);
        }
        let now = monotonic_ns();
        if let (Some(t), Some(p)) = (next_tick, tick_ns) {
            if now >= t {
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
            if on_wake(WakeReason::Deadline(0)) == Control::Stop {
                return Ok(LoopExit::Stopped);
            }
        }
        let wake_at = next_tick.map_or(next_deadline, |t| t.min(next_deadline));
        // `ppoll` on the listener's socket, then one non-blocking drain of
        // its events: 2–3 system calls a wake. `Listener::timed_wait` takes
        // 9 (SO_RCVTIMEO, the blocking receive, then a non-blocking drain
        // that switches the socket's flags back and forth) and rounds its
        // timeout up to whole jiffies.
        match crate::ipc::wait_any_until(&[Some(listener)], wake_at) {
            Waited::Deadline => {}
            Waited::Notified => {
                input.consume_wake_events().map_err(CycleError::Ipc)?;
                next_deadline = monotonic_ns() + deadline_ns;
                if on_wake(WakeReason::Input(0)) == Control::Stop {
                    return Ok(LoopExit::Stopped);
                }
            }
            Waited::Interrupted => {
                // SIGCONT after SIGSTOP interrupts the wait too: only a
                // termination signal ends the loop.
                if crate::shutdown::interrupted_by_termination() {
                    return Ok(LoopExit::Shutdown);
                }
            }
            Waited::Failed(errno) => {
                return Err(CycleError::Ipc(IpcError::Listen {
                    service: input.wake_service(),
                    reason: format!("ppoll failed: errno {errno}"),
                }))
            }
        }
    }
}

/// The listener to wait on; a polled input has none.
fn listener_of(input: &dyn Wakeable) -> Result<&Listener<ipc::Service>, CycleError> {
    input.wake_listener().ok_or_else(|| CycleError::Attach {
        what: input.wake_service(),
        reason: "a polled input (no listener) cannot be waited on".into(),
    })
}

fn classify(
    id: &WaitSetAttachmentId<ipc::Service>,
    guards: &[WaitSetGuard<'_, '_, ipc::Service>],
    tick: Option<&WaitSetGuard<'_, '_, ipc::Service>>,
) -> Option<WakeReason> {
    if let Some(t) = tick {
        if id.has_event_from(t) {
            return Some(WakeReason::Tick);
        }
    }
    for (i, g) in guards.iter().enumerate() {
        if id.has_event_from(g) {
            return Some(WakeReason::Input(i));
        }
        if id.has_missed_deadline(g) {
            return Some(WakeReason::Deadline(i));
        }
    }
    None
}
