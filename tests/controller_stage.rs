//! The controller stage in the closed loop of the lockstep simulator: what
//! the README and `docs/model.md` R13 say of its start, its restart and its
//! refusals.
//!
//! - A controller that starts with the run (its first estimate of cycle 0,
//!   or of a cycle in the start window when the stack lost the first
//!   samples) runs the paper's integrals: a lost first sample does not
//!   change the transient.
//! - A controller started mid-run (a restart) starts from its surfaces at
//!   s = 0, and its first torque is close to the one the running controller
//!   commands on the same estimate.
//! - An invalid estimate, a fatally flagged one, or one that is not newer
//!   than the last, is answered with `FLAG_DEGRADED` and the last good
//!   torque, and the controller carries on with the next good one.
//! - The standby chain's controller, tracking the primary's surfaces,
//!   takes the loop over with the primary's torque; it takes only fresh,
//!   valid surfaces of its own law (`docs/redundancy.md`).

use controller::{ControllerStage, START_WINDOW_CYCLES};
use launch_config::LaunchConfig;
use launch_lockstep::Chain;
use shared_types::hardware::{Hardware, Tick};
use shared_types::{EstState, TorqueCmd, FLAG_DEGRADED, FLAG_NON_FINITE, PERIOD_NS};

fn config(sets: &[&str]) -> LaunchConfig {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    LaunchConfig::load(None, &sets).expect("config")
}

fn new_controller(cfg: &LaunchConfig) -> ControllerStage {
    ControllerStage::new(&cfg.controller, &cfg.reference, &cfg.platform, 2).expect("controller")
}

/// A cycle in which nothing reaches the controller: the drives hold their
/// set-points (the stack lost the sample).
fn idle_cycle(chain: &mut Chain) {
    let t = chain.hw.time_ns();
    let _ = chain.hw.read(Tick {
        cycle: t / PERIOD_NS,
        now_ns: t,
    });
    chain.hw.hold_until(t + PERIOD_NS);
}

fn max_diff(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    (0..3).map(|i| (a[i] - b[i]).abs()).fold(0.0, f64::max)
}

/// The run whose controller never saw the estimate of cycle 0 (the stack
/// lost the first sample at start-up; the drives hold their initial
/// tensions for that cycle) follows the run that saw it: both start with
/// the paper's integrals. Before the start window existed, such a run
/// started at s = 0 and its transient differed by over 5°.
#[test]
fn a_lost_first_sample_does_not_change_the_transient() {
    let cfg = config(&["run.duration_s=1", "sensors.ideal=true"]);
    let mut full = Chain::new(&cfg).expect("chain");
    let mut late = Chain::new(&cfg).expect("chain");
    let mut late_ctrl = new_controller(&cfg);
    full.cycle();
    idle_cycle(&mut late);
    let mut worst = 0.0f64;
    for k in 1..1000u64 {
        let a = full.cycle();
        let b = late.cycle_with(|_, est, t| late_ctrl.step(est, t));
        if k == 1 {
            // The paper's start: s1 = θ_e ≠ 0, not the restart's s = 0.
            let [s1, _] = late_ctrl.surfaces();
            assert!(
                s1.norm() > 1e-3,
                "the first estimate of cycle 1 restarted the surfaces: s1 = {s1:?}"
            );
        }
        worst = worst.max(max_diff(&a.actual(), &b.actual()));
    }
    println!("a lost first sample: trajectories differ by at most {worst:.4}°");
    assert!(worst < 0.1, "trajectories differ by {worst}°");
}

/// A controller started mid-run (cycle 2000, the platform tracking the
/// sine) starts from s = 0, its first torque is within the torque the
/// running controller commands, and handed the loop it moves the platform
/// as the running one would have, to a few thousandths of a degree.
#[test]
fn a_restarted_controller_starts_at_zero_surface_close_to_the_running_torque() {
    let cfg = config(&["run.duration_s=3", "sensors.ideal=true"]);
    // Two identical runs: one keeps its controller, one gets a new one.
    let mut kept = Chain::new(&cfg).expect("chain");
    let mut restarted = Chain::new(&cfg).expect("chain");
    // The running torque's largest magnitude and its largest change from
    // one cycle to the next while it tracks (the second before the restart).
    let (mut scale, mut step_max, mut prev) = (0.0f64, 0.0f64, [0.0; 3]);
    for k in 0..2000 {
        kept.cycle();
        let m = restarted.cycle().torque();
        if k >= 1000 {
            step_max = step_max.max(max_diff(&m, &prev));
            scale = m.iter().map(|x| x.abs()).fold(scale, f64::max);
        }
        prev = m;
    }
    // The new controller's first torque drives; the old one's is computed
    // on the same estimate for comparison.
    let mut fresh = new_controller(&cfg);
    let (mut running, mut first) = (TorqueCmd::default(), TorqueCmd::default());
    let row = restarted.cycle_with(|own, est, t| {
        running = own.step(est, t);
        first = fresh.step(est, t);
        first
    });
    kept.cycle();
    assert!((row.t_s * 1e3).round() as u64 >= START_WINDOW_CYCLES);
    assert_eq!(first.header.flags & FLAG_DEGRADED, 0);
    let [s1, s2] = fresh.surfaces();
    assert!(
        s1.norm() < 1e-9 && s2.norm() < 1e-9,
        "a restart starts at s = 0: s1 {s1:?}, s2 {s2:?}"
    );
    let d = max_diff(&first.torque_p, &running.torque_p);
    println!(
        "restart at t = {} s: torque {:?} vs running {:?}: |Δ| {d:.4} N·m \
         (in the second before: up to {scale:.4} N·m, changing by up to {step_max:.4} N·m a cycle)",
        row.t_s, first.torque_p, running.torque_p
    );
    // The new controller does not know the integral terms the old one had
    // built up against the disturbance (s = 0 drops them), so its first
    // torque differs by them: within what the running controller commanded,
    // not a jump beyond it.
    assert!(
        d < scale,
        "restart torque {:?} vs running {:?}",
        first.torque_p,
        running.torque_p
    );

    // The new controller takes over the loop: the platform moves as it
    // would have with the old one, and keeps tracking.
    let (mut worst_bump, mut worst_err) = (0.0f64, 0.0f64);
    for _ in 0..999 {
        let a = restarted.cycle_with(|_, est, t| fresh.step(est, t));
        let b = kept.cycle();
        worst_bump = worst_bump.max(max_diff(&a.actual(), &b.actual()));
        worst_err = worst_err.max(max_diff(&a.actual(), &a.desired()));
    }
    println!(
        "after the restart: {worst_bump:.4}° from the run that kept its controller, \
         tracking error at most {worst_err:.4}°"
    );
    assert!(
        worst_bump < 0.05,
        "the restart moved the platform by {worst_bump}°"
    );
    assert!(
        worst_err < 0.2,
        "tracking error after the restart {worst_err}°"
    );
}

/// A good estimate of cycle `k` at the start attitude.
fn good_estimate(k: u64) -> EstState {
    let mut e = EstState::default();
    e.header.cycle = k;
    e.header.seq = k;
    e.header.origin_ns = k * PERIOD_NS;
    e.header.stamp_ns = k * PERIOD_NS;
    e
}

#[test]
fn invalid_and_repeated_estimates_are_degraded_with_the_last_good_torque() {
    let cfg = config(&[]);
    let mut c = new_controller(&cfg);
    let mut last = [0.0; 3];
    for k in 0..5 {
        let out = c.step(&good_estimate(k), k * PERIOD_NS);
        assert_eq!(out.header.flags & FLAG_DEGRADED, 0, "cycle {k}");
        last = out.torque_p;
    }
    assert!(last.iter().any(|m| *m != 0.0), "a torque to hold: {last:?}");

    let mut non_finite = good_estimate(5);
    non_finite.theta[1] = f64::NAN;
    let mut out_of_range = good_estimate(5);
    out_of_range.omega_p[0] = 1e6;
    let mut flagged = good_estimate(5);
    flagged.header.flags |= FLAG_DEGRADED;
    let repeated = good_estimate(4);
    let older = good_estimate(2);
    let cases = [
        ("non-finite", non_finite),
        ("out of range", out_of_range),
        ("fatally flagged", flagged),
        ("repeated", repeated),
        ("older", older),
    ];
    for (i, (what, est)) in cases.iter().enumerate() {
        let out = c.step(est, 5 * PERIOD_NS);
        assert_ne!(out.header.flags & FLAG_DEGRADED, 0, "{what}: not degraded");
        assert_eq!(out.torque_p, last, "{what}: not the last good torque");
        assert_eq!(c.rejected(), i as u64 + 1, "{what}: not counted");
    }
    // The next good estimate is controlled again, from where it was.
    let out = c.step(&good_estimate(5), 5 * PERIOD_NS);
    assert_eq!(out.header.flags & FLAG_DEGRADED, 0);
    assert_eq!(out.header.flags & FLAG_NON_FINITE, 0);
    assert!(
        max_diff(&out.torque_p, &last) < 0.5 * last.iter().map(|m| m.abs()).fold(0.0, f64::max)
    );
}

/// The standby chain's controller, stepped on the same estimates while the
/// primary's acts (it tracks) and seeing the primary's torque samples,
/// takes the loop over with the primary's torque: its surfaces start where
/// the primary's were, so the integral terms against the disturbance carry
/// over. Tracking at s = 0 instead (the other chain's surfaces unknown)
/// drops them, and the first torque differs by as much as a restart's.
#[test]
fn a_tracking_standby_controller_takes_over_with_the_running_torque() {
    use shared_types::FLAG_STANDBY_SERVES;
    let cfg = config(&["run.duration_s=4", "sensors.ideal=true"]);
    let mut run = Chain::new(&cfg).expect("chain");
    let mut kept = Chain::new(&cfg).expect("chain");
    let mut with_peer = new_controller(&cfg);
    let mut at_zero = new_controller(&cfg);
    with_peer.set_standby(true);
    at_zero.set_standby(true);
    // 2 s: the primary acts, both standbys track (the estimates do not
    // say the standby serves); one of them sees the primary's torque.
    for _ in 0..2000 {
        kept.cycle();
        run.cycle_with(|own, est, t| {
            let m = own.step(est, t);
            with_peer.step(est, t);
            at_zero.step(est, t);
            with_peer.observe_peer(&m);
            m
        });
    }
    assert_eq!(with_peer.tracking_cycles(), (2000, 1999));
    assert_eq!(at_zero.tracking_cycles(), (2000, 0));
    // The primary is gone: the standby's chain serves (the drives say so
    // from the next estimate on).
    let serves = |est: &EstState| {
        let mut e = *est;
        e.header.flags |= FLAG_STANDBY_SERVES;
        e
    };
    let (mut running, mut taken, mut zero) = Default::default();
    run.cycle_with(|own, est, t| {
        running = own.step(est, t);
        zero = at_zero.step(&serves(est), t);
        taken = with_peer.step(&serves(est), t);
        taken
    });
    kept.cycle();
    let (d_peer, d_zero) = (
        max_diff(&taken.torque_p, &running.torque_p),
        max_diff(&zero.torque_p, &running.torque_p),
    );
    println!("take-over torque vs the running one: {d_peer:.5} N·m tracking the surfaces, {d_zero:.5} N·m at s = 0");
    assert!(d_peer < 0.1 * d_zero, "{d_peer} vs {d_zero}");
    // It keeps the loop where the primary would have had it.
    let mut worst = 0.0f64;
    for _ in 0..1000 {
        let a = run.cycle_with(|_, est, t| with_peer.step(&serves(est), t));
        let b = kept.cycle();
        worst = worst.max(max_diff(&a.actual(), &b.actual()));
    }
    println!("after the take-over: within {worst:.5}° of the primary's run");
    assert!(worst < 0.005, "{worst}°");
    assert_eq!(with_peer.tracking_cycles().0, 2000, "it stopped tracking");
}

/// What a tracking controller takes from the other chain: valid surfaces of
/// the same law within two cycles of its estimate. A non-finite, degraded
/// or far-off sample is not taken (it tracks at s = 0 instead), and none of
/// them makes it misbehave.
#[test]
fn a_tracking_controller_takes_only_fresh_valid_surfaces() {
    let cfg = config(&["run.duration_s=1", "sensors.ideal=true"]);
    let mut run = Chain::new(&cfg).expect("chain");
    let mut standby = new_controller(&cfg);
    standby.set_standby(true);
    let mut last = TorqueCmd::default();
    for _ in 0..100 {
        run.cycle_with(|own, est, t| {
            last = own.step(est, t);
            last
        });
    }
    let offer = |standby: &mut ControllerStage, run: &mut Chain, peer: TorqueCmd| {
        let before = standby.tracking_cycles();
        run.cycle_with(|own, est, t| {
            standby.observe_peer(&peer);
            let m = standby.step(est, t);
            assert_eq!(m.header.flags & FLAG_DEGRADED, 0);
            assert!(m.torque_p.iter().all(|x| x.is_finite()));
            own.step(est, t)
        });
        let after = standby.tracking_cycles();
        (after.0 - before.0, after.1 - before.1)
    };
    // fresh and valid: its surfaces are taken
    let mut fresh = last;
    fresh.header.cycle += 1;
    assert_eq!(offer(&mut standby, &mut run, fresh), (1, 1));
    let mut bad = fresh;
    bad.header.cycle += 1;
    bad.s2[1] = f64::NAN;
    let mut degraded = fresh;
    degraded.header.cycle += 2;
    degraded.header.flags |= FLAG_DEGRADED;
    let mut far = fresh;
    far.header.cycle += 1000;
    let mut other_law = fresh;
    other_law.header.cycle += 4;
    other_law.controller += 1;
    let mut fresh_again = fresh;
    fresh_again.header.cycle += 5;
    // Offered at the estimates of cycles 101–105: the bad and the degraded
    // one are refused, and the surfaces of cycle 100 serve two cycles more;
    // the far one is taken but too far from the estimate to track; the
    // other law's is refused; a fresh one is tracked again.
    let taken: Vec<(u64, u64)> = [bad, degraded, far, other_law, fresh_again]
        .into_iter()
        .map(|p| offer(&mut standby, &mut run, p))
        .collect();
    assert_eq!(taken, [(1, 1), (1, 1), (1, 0), (1, 0), (1, 1)], "{taken:?}");
}
