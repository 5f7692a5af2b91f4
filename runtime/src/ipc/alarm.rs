//! A per-thread POSIX timer that bounds a blocking `sem_wait`.
//!
//! A [`super::Transport`] listener waits in `sem_wait`, which has no
//! timeout on CLOCK_MONOTONIC (iceoryx2-bb-posix's `timed_wait` on that
//! clock is an adaptive sleep loop, not a blocking wait). So a waiting
//! thread arms its own timer (`timer_create` with `SIGEV_THREAD_ID`) at
//! the absolute deadline: the timer's signal, caught by a handler that
//! does nothing, interrupts `sem_wait` with `EINTR` at the deadline, to the
//! resolution of a high-resolution timer.
//!
//! - The signal is `SIGRTMIN + 3`, delivered to the arming thread only.
//!   The handler is installed without `SA_RESTART`: with it, the kernel
//!   restarts the interrupted `futex` wait inside `sem_wait` and the wait
//!   never ends. The alarm is disarmed as soon as the wait it bounds is
//!   over (by [`crate::ipc::wait_on_until`] at its deadline, by
//!   [`crate::ipc::serve_on_until`] when served), so it does not land in
//!   other system calls; a served clock instead leaves it at its next
//!   wait's deadline, beyond its sleep to the next tick, so that the wait
//!   after its next publish sets nothing.
//! - A signal that fires between the caller's last look at the clock and
//!   its entry into `sem_wait` would be lost; the timer therefore repeats
//!   every [`BACKSTOP_NS`] after the deadline until it is armed again or
//!   disarmed, so such a wait ends at most that much late.
//! - Re-arming costs one `timer_settime(2)`; [`arm_by`] skips it while the
//!   armed expiry is still ahead of the wanted one by at least
//!   [`REARM_SLACK_NS`] (a stage's silence deadline moves 1 ms with every
//!   sample: it re-arms one cycle in four, and its timer never fires while
//!   samples come).

use std::cell::Cell;
use std::sync::Once;

/// Repeat period of an expired alarm that was not re-armed.
pub const BACKSTOP_NS: u64 = 1_000_000;
/// An armed expiry earlier than the wanted one is kept while it is at
/// least this far in the future.
pub const REARM_SLACK_NS: u64 = 1_000_000;

/// The alarm's signal: the fourth real-time signal (glibc keeps the first
/// two for itself).
fn signal() -> libc::c_int {
    libc::SIGRTMIN() + 3
}

extern "C" fn on_alarm(_: libc::c_int) {}

static INSTALL: Once = Once::new();

#[allow(unsafe_code)]
fn install_handler() {
    INSTALL.call_once(|| {
        // SAFETY: a zeroed sigaction with a valid handler and no flags
        // (no SA_RESTART: see the module's notes); the handler is
        // async-signal-safe (it does nothing).
        unsafe {
            let mut sa: libc::sigaction = std::mem::zeroed();
            sa.sa_sigaction = on_alarm as *const () as libc::sighandler_t;
            sa.sa_flags = 0;
            libc::sigemptyset(&mut sa.sa_mask);
            libc::sigaction(signal(), &sa, std::ptr::null_mut());
        }
    });
}

/// This thread's timer: created on first use, deleted when the thread
/// ends (a timer left behind would signal whatever thread later gets the
/// same thread id).
struct Timer {
    id: Cell<Option<libc::timer_t>>,
    /// CLOCK_MONOTONIC ns of the armed expiry, 0 when disarmed.
    armed_at: Cell<u64>,
    /// `timer_settime` calls made so far.
    sets: Cell<u64>,
}

impl Drop for Timer {
    #[allow(unsafe_code)]
    fn drop(&mut self) {
        if let Some(id) = self.id.get() {
            // SAFETY: the timer this thread created and nothing else uses.
            unsafe { libc::timer_delete(id) };
        }
    }
}

thread_local! {
    static TIMER: Timer = const {
        Timer {
            id: Cell::new(None),
            armed_at: Cell::new(0),
            sets: Cell::new(0),
        }
    };
}

/// The id of this thread's timer, created on first use.
#[allow(unsafe_code)]
fn timer_id(t: &Timer) -> Result<libc::timer_t, i32> {
    if let Some(id) = t.id.get() {
        return Ok(id);
    }
    install_handler();
    // SAFETY: a zeroed sigevent with the fields Linux reads for
    // SIGEV_THREAD_ID; `id` is written by timer_create on success.
    let id = unsafe {
        let mut sev: libc::sigevent = std::mem::zeroed();
        sev.sigev_notify = libc::SIGEV_THREAD_ID;
        sev.sigev_signo = signal();
        sev.sigev_notify_thread_id = libc::gettid();
        let mut id: libc::timer_t = std::mem::zeroed();
        if libc::timer_create(libc::CLOCK_MONOTONIC, &mut sev, &mut id) != 0 {
            return Err(errno());
        }
        id
    };
    t.id.set(Some(id));
    Ok(id)
}

fn errno() -> i32 {
    std::io::Error::last_os_error().raw_os_error().unwrap_or(0)
}

fn timespec(ns: u64) -> libc::timespec {
    libc::timespec {
        tv_sec: (ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (ns % 1_000_000_000) as libc::c_long,
    }
}

#[allow(unsafe_code)]
fn set(t: &Timer, at_ns: u64) -> Result<(), i32> {
    let id = timer_id(t)?;
    let spec = libc::itimerspec {
        it_interval: timespec(if at_ns == 0 { 0 } else { BACKSTOP_NS }),
        it_value: timespec(at_ns),
    };
    // SAFETY: the thread's own live timer and a valid itimerspec.
    let r = unsafe { libc::timer_settime(id, libc::TIMER_ABSTIME, &spec, std::ptr::null_mut()) };
    t.sets.set(t.sets.get() + 1);
    if r != 0 {
        return Err(errno());
    }
    t.armed_at.set(at_ns);
    Ok(())
}

/// Makes sure this thread's alarm fires at `deadline_ns` (CLOCK_MONOTONIC)
/// or earlier, but not before `now_ns + REARM_SLACK_NS` unless
/// `deadline_ns` itself is sooner. An early alarm is a spurious `EINTR`
/// the caller waits again after. Errors are errnos of `timer_create` /
/// `timer_settime`.
pub fn arm_by(deadline_ns: u64, now_ns: u64) -> Result<(), i32> {
    TIMER.with(|t| {
        let armed = t.armed_at.get();
        let early_enough =
            armed != 0 && armed <= deadline_ns && armed >= now_ns.saturating_add(REARM_SLACK_NS);
        let exact = armed == deadline_ns && deadline_ns > now_ns;
        if early_enough || exact {
            return Ok(());
        }
        set(t, deadline_ns.max(1))
    })
}

/// Stops this thread's alarm (nothing to do if it has none or it is not
/// armed).
pub fn disarm() -> Result<(), i32> {
    TIMER.with(|t| {
        if t.armed_at.get() == 0 {
            return Ok(());
        }
        set(t, 0)
    })
}

/// Where this thread's alarm is armed (CLOCK_MONOTONIC ns; 0: disarmed),
/// and how many times it has been set so far (each one `timer_settime`
/// system call).
pub fn state() -> (u64, u64) {
    TIMER.with(|t| (t.armed_at.get(), t.sets.get()))
}

/// Disarms this thread's alarm when dropped: a loop that ends keeps no
/// alarm that would interrupt the system calls of whatever comes after it
/// (writing the histograms, say).
#[derive(Debug, Default)]
pub struct DisarmOnDrop;

impl Drop for DisarmOnDrop {
    fn drop(&mut self) {
        let _ = disarm();
    }
}
