//! A stall of the whole control chain in the closed loop of the lockstep
//! simulator (deterministic): the hardware keeps sampling and integrating,
//! no stage runs, no command comes. The drives hold the last tensions,
//! brake after `winch.command_timeout_ms`, and leave the brake soon after
//! the chain is back; the controller saw the brake (`FLAG_BRAKED`) and did
//! not wind up meanwhile. What `docs/model.md` ("After a brake") promises,
//! on the embedded default (the paper's Sim 1 with waves and the catamaran)
//! with ideal sensors, measured on the plant's true attitude:
//!
//! - a 30 ms stall brakes the drives (the timeout is 20 ms);
//! - after the release the error stays within 0.2°;
//! - from 0.3 s after the release it is back under 0.05° for good.

use launch_config::LaunchConfig;
use launch_lockstep::Chain;
use recorder::trace::TraceRow;
use shared_types::FLAG_BRAKED;

/// The largest error after the release (deg).
const AFTER_RELEASE_DEG: f64 = 0.2;
/// Settled: under this error (deg) ...
const SETTLED_DEG: f64 = 0.05;
/// ... from this long after the release (s).
const SETTLE_S: f64 = 0.3;

fn err_deg(r: &TraceRow) -> f64 {
    let (a, d) = (r.actual(), r.desired());
    (0..3).map(|i| (a[i] - d[i]).abs()).fold(0.0, f64::max)
}

fn braked(r: &TraceRow) -> bool {
    r.flags & FLAG_BRAKED != 0
}

/// What a stall of `stall_ms` at `at_s` costs: (brake rows, peak after the
/// release, the last time after the release the error exceeds
/// [`SETTLED_DEG`], as s after the release), over 2 s after the stall.
fn stall(at_s: f64, stall_ms: usize) -> (usize, f64, f64) {
    let cfg = LaunchConfig::load(None, &["sensors.ideal=true".into()]).expect("config");
    let mut chain = Chain::new(&cfg).expect("chain");
    let before: Vec<TraceRow> = (0..(at_s * 1000.0) as usize)
        .map(|_| chain.cycle())
        .collect();
    assert!(before.iter().all(|r| !braked(r)), "braked before the stall");
    for _ in 0..stall_ms {
        chain.stall_cycle();
    }
    let after: Vec<TraceRow> = (0..2000).map(|_| chain.cycle()).collect();
    let brake_rows = after.iter().filter(|r| braked(r)).count();
    let release = after
        .iter()
        .position(|r| !braked(r))
        .expect("the drives leave the brake");
    assert!(
        after[release..].iter().all(|r| !braked(r)),
        "braked again after the release"
    );
    let rel = &after[release..];
    let peak = rel.iter().map(err_deg).fold(0.0, f64::max);
    let last_big = rel
        .iter()
        .rposition(|r| err_deg(r) > SETTLED_DEG)
        .map_or(0.0, |i| rel[i].t_s - rel[0].t_s);
    (brake_rows, peak, last_big)
}

#[test]
fn a_30_ms_stall_of_the_chain_brakes_and_costs_little_after_the_release() {
    for at_s in [4.0, 6.3, 8.7] {
        let (brake_rows, peak, settled_after) = stall(at_s, 30);
        println!(
            "stall of 30 ms at {at_s} s: braked {brake_rows} cycles after the chain came back, \
             peak after the release {peak:.3}°, under {SETTLED_DEG}° from +{settled_after:.3} s"
        );
        assert!(brake_rows > 0, "a 30 ms stall must brake the drives");
        assert!(
            peak <= AFTER_RELEASE_DEG,
            "{peak:.3}° after the release of a stall at {at_s} s (bound {AFTER_RELEASE_DEG}°)"
        );
        assert!(
            settled_after <= SETTLE_S,
            "over {SETTLED_DEG}° {settled_after:.3} s after the release (bound {SETTLE_S} s)"
        );
    }
}

/// A stall shorter than the command timeout does not brake: the drives
/// hold the last tensions, and the chain takes over where it left.
#[test]
fn a_stall_shorter_than_the_timeout_does_not_brake() {
    let (brake_rows, peak, settled_after) = stall(5.0, 15);
    println!("stall of 15 ms: peak {peak:.3}°, settled after {settled_after:.3} s");
    assert_eq!(brake_rows, 0);
    assert!(peak <= AFTER_RELEASE_DEG && settled_after <= SETTLE_S);
}
