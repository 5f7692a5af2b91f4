//! The clock of every header: CLOCK_MONOTONIC in nanoseconds, comparable
//! across the processes of one machine.

use iceoryx2_bb_posix::clock::{ClockType, Time};
use shared_types::PERIOD_NS;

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

/// Where every 1 kHz clock of the stack and of the bench ticks: this long
/// past each whole millisecond of CLOCK_MONOTONIC ([`first_tick_after`]).
///
/// Linux runs its scheduler tick on multiples of its tick period
/// (`1 s / CONFIG_HZ`, aligned to the period since boot; every CPU at the
/// same instant unless booted with `skew_tick=1`). With HZ = 100, 250 or
/// 1000 that period is a whole number of milliseconds, so the kernel's
/// tick then falls this far into a cycle, in the middle of the slack: the
/// chain has answered the tick within about 0.1 ms, the hardware's plant
/// has moved on, and the stages' warm-ups come 0.2 ms before the next
/// tick. A clock started at an arbitrary phase puts the kernel's tick
/// inside the chain's 0.1 ms in about one run in ten: then every fourth
/// cycle (HZ = 250) or every cycle (HZ = 1000) carries the tick's
/// interrupt and its soft interrupts (docs/BENCHMARKS.md, "The kernel's
/// tick kept out of the chain's cycle").
pub const TICK_PHASE_NS: u64 = 500_000;

/// The first tick of a 1 kHz loop started at `now_ns`: at least one period
/// ahead (a clean start for its first cycle), less than two, and
/// [`TICK_PHASE_NS`] past a whole period of CLOCK_MONOTONIC.
pub fn first_tick_after(now_ns: u64) -> u64 {
    let earliest = now_ns.saturating_add(PERIOD_NS);
    let t = earliest - earliest % PERIOD_NS + TICK_PHASE_NS;
    if t >= earliest {
        t
    } else {
        t.saturating_add(PERIOD_NS)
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
    fn the_first_tick_is_a_period_ahead_at_the_phase() {
        let ms = PERIOD_NS;
        for now in [
            0,
            1,
            7 * ms,
            7 * ms + TICK_PHASE_NS - 1,
            7 * ms + TICK_PHASE_NS,
            7 * ms + TICK_PHASE_NS + 1,
            8 * ms - 1,
            123_456_789_012_345,
        ] {
            let t = first_tick_after(now);
            assert_eq!(t % ms, TICK_PHASE_NS, "now {now}: {t}");
            assert!(t >= now + ms && t < now + 2 * ms, "now {now}: {t}");
        }
        // exactly a period ahead when that is on the phase already
        assert_eq!(
            first_tick_after(7 * ms + TICK_PHASE_NS),
            8 * ms + TICK_PHASE_NS
        );
        // no overflow at the end of the clock
        assert!(first_tick_after(u64::MAX - 3 * ms) >= u64::MAX - 2 * ms);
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
