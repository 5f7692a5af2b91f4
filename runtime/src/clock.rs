//! The clock of every header: CLOCK_MONOTONIC in nanoseconds, comparable
//! across the processes of one machine.

use iceoryx2_bb_posix::clock::{ClockType, Time};

/// Now on CLOCK_MONOTONIC, in nanoseconds.
///
/// Uses iceoryx2's safe `clock_gettime` wrapper. CLOCK_MONOTONIC cannot fail
/// on Linux; should it ever, this returns 0, which every age computation
/// (`now - origin_ns`, saturating) treats as "no information" rather than
/// panicking. Never allocates.
pub fn monotonic_ns() -> u64 {
    match Time::now_with_clock(ClockType::Monotonic) {
        Ok(t) => t.seconds() * 1_000_000_000 + u64::from(t.nanoseconds()),
        Err(_) => 0,
    }
}

/// How [`sleep_until_ns`] returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    /// The deadline was reached (or had passed already).
    Deadline,
    /// A signal interrupted the sleep before the deadline: check
    /// [`crate::shutdown::shutdown_requested`], then sleep again.
    Interrupted,
}

/// Sleeps until CLOCK_MONOTONIC reaches `deadline_ns` (an *absolute*
/// deadline: `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)` through
/// `nix`'s safe wrapper), so a periodic loop keeps its schedule however long
/// each period's work took. Returns at once if the deadline has passed.
/// Never allocates.
pub fn sleep_until_ns(deadline_ns: u64) -> Wake {
    use nix::sys::time::TimeSpec;
    use nix::time::{clock_nanosleep, ClockId, ClockNanosleepFlags};
    let request = TimeSpec::new(
        (deadline_ns / 1_000_000_000) as libc::time_t,
        (deadline_ns % 1_000_000_000) as libc::c_long,
    );
    match clock_nanosleep(
        ClockId::CLOCK_MONOTONIC,
        ClockNanosleepFlags::TIMER_ABSTIME,
        &request,
    ) {
        Ok(_) => Wake::Deadline,
        Err(nix::errno::Errno::EINTR) => Wake::Interrupted,
        // EINVAL/EFAULT cannot happen with a valid timespec on
        // CLOCK_MONOTONIC; treat anything else as "deadline reached" so a
        // caller's loop cannot spin on an error.
        Err(_) => Wake::Deadline,
    }
}

/// `now - then` in nanoseconds, 0 if `then` lies in the future.
pub fn age_ns(now_ns: u64, then_ns: u64) -> u64 {
    now_ns.saturating_sub(then_ns)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_advances() {
        let a = monotonic_ns();
        std::thread::sleep(std::time::Duration::from_millis(2));
        let b = monotonic_ns();
        assert!(a > 0 && b > a, "{a} {b}");
        assert_eq!(age_ns(a, b), 0);
        assert_eq!(age_ns(b, a), b - a);
    }

    #[test]
    fn absolute_sleep_reaches_its_deadline() {
        let deadline = monotonic_ns() + 2_000_000;
        assert_eq!(sleep_until_ns(deadline), Wake::Deadline);
        assert!(monotonic_ns() >= deadline);
        // a deadline in the past returns at once
        assert_eq!(sleep_until_ns(deadline), Wake::Deadline);
    }
}
