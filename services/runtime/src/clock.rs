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
}
