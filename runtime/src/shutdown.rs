//! Clean shutdown on SIGINT / SIGTERM.
//!
//! iceoryx2 installs (on first use of its `SignalHandler`) a handler that
//! records the last signal received. Its `SignalHandler::termination_requested()` *consumes* the recorded
//! signal, so two readers would race: this module latches the request in a
//! process-wide flag so that every part of the process (a stage's loop, the
//! clock's loop, a helper thread) sees it, and sees it for good.

use std::sync::atomic::{AtomicBool, Ordering};

use iceoryx2_bb_posix::signal::{NonFatalFetchableSignal, SignalHandler};

static SHUTDOWN: AtomicBool = AtomicBool::new(false);

/// Installs iceoryx2's signal capture for SIGINT and SIGTERM now (it is
/// otherwise installed lazily, and a signal before that would kill the
/// process without cleanup). Idempotent; [`crate::ipc::IpcNode::new`] calls it.
///
/// Note: iceoryx2's capture also takes over SIGQUIT, SIGTSTP, SIGCONT,
/// SIGUSR1 and a few others (they are recorded, not acted upon).
pub fn install() {
    // The first access to the SignalHandler singleton registers the capture
    // handlers. A signal recorded before (impossible without the handler) is
    // not lost: termination_requested() would see it, so check that instead.
    if SignalHandler::termination_requested() {
        SHUTDOWN.store(true, Ordering::SeqCst);
    }
}

/// True once SIGINT or SIGTERM was received (or [`request_shutdown`] was
/// called). Latched: stays true. Never blocks, never allocates.
pub fn shutdown_requested() -> bool {
    if SHUTDOWN.load(Ordering::Relaxed) {
        return true;
    }
    if SignalHandler::termination_requested() {
        SHUTDOWN.store(true, Ordering::SeqCst);
        return true;
    }
    false
}

/// Requests shutdown from inside the process (a fatal condition, a test).
/// Loops notice it at their next wake-up.
pub fn request_shutdown() {
    SHUTDOWN.store(true, Ordering::SeqCst);
}

/// Called by a loop whose wait was interrupted by a signal:
/// returns true if the interruption was a termination request (and latches
/// it), false for any other signal (SIGCONT after SIGSTOP interrupts
/// the wait too, and must not end the process).
pub(crate) fn interrupted_by_termination() -> bool {
    match SignalHandler::last_signal() {
        Some(NonFatalFetchableSignal::Interrupt) | Some(NonFatalFetchableSignal::Terminate) => {
            SHUTDOWN.store(true, Ordering::SeqCst);
            true
        }
        _ => SHUTDOWN.load(Ordering::Relaxed),
    }
}
