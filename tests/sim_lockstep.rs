//! The lockstep simulator on the embedded default: the paper's claims, the
//! comparison of the three controllers, the tension bounds, determinism,
//! and the step response with and without shaping.

use launch_config::LaunchConfig;
use launch_lockstep as sim;
use launch_report::metrics::{self, Metrics};
use recorder::trace::TraceRow;

fn run(sets: &[&str]) -> (LaunchConfig, Vec<TraceRow>, Metrics) {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    let cfg = LaunchConfig::load(None, &sets).expect("config");
    let (rows, counters) = sim::run(&cfg, |_| {}).expect("sim");
    assert_eq!(counters.cycles, 15_000);
    assert_eq!(
        counters.commands_rejected, 0,
        "the hardware refused a command"
    );
    let m = metrics::of_launch(&rows, &cfg, 0.0, counters.cycles);
    (cfg, rows, m)
}

fn assert_tensions_inside(rows: &[TraceRow], lo: f64, hi: f64, what: &str) {
    for r in rows {
        for t in r.tensions() {
            assert!(
                (lo..=hi).contains(&t),
                "{what}: tension {t} N at t = {} s",
                r.t_s
            );
        }
    }
}

/// The paper's claim: with ideal sensors DIGFTSMC keeps every axis within
/// 0.02° after 3 s (the README: 0.0019°, 0.0095°, 0.0012°, asserted within
/// twice that); it beats GFTSMC and SMC on the same disturbance; the
/// tensions stay inside [10, 200] N on every cycle.
#[test]
fn digftsmc_meets_the_paper_and_beats_the_others() {
    let (_, rows_d, d) = run(&["sensors.ideal=true", "controller.kind=digftsmc"]);
    let readme = [0.0019, 0.0095, 0.0012];
    for (axis, e) in d.error_deg.max_abs_after_3s.iter().enumerate() {
        assert!(
            *e < 0.02 && *e < 2.0 * readme[axis],
            "axis {axis}: max error {e}° after 3 s (README {}°)",
            readme[axis]
        );
    }
    assert_tensions_inside(&rows_d, 10.0, 200.0, "digftsmc");
    for kind in ["gftsmc", "smc"] {
        let set = format!("controller.kind={kind}");
        let (_, rows, m) = run(&["sensors.ideal=true", &set]);
        assert_tensions_inside(&rows, 10.0, 200.0, kind);
        for axis in 0..3 {
            assert!(
                d.error_deg.max_abs_after_3s[axis] < m.error_deg.max_abs_after_3s[axis],
                "axis {axis}: digftsmc {} vs {kind} {}",
                d.error_deg.max_abs_after_3s[axis],
                m.error_deg.max_abs_after_3s[axis]
            );
            assert!(d.error_deg.rms_after_3s[axis] < m.error_deg.rms_after_3s[axis]);
        }
    }
    // With ideal sensors the estimator returns the true state.
    for e in d.estimate_error_deg.max_abs {
        assert!(e < 1e-6, "estimate error {e}°");
    }
}

/// With the default, noisy sensors DIGFTSMC still holds the paper's 0.02°
/// on every axis, at the README's figures (max |error| after 3 s 0.0026°,
/// 0.0106°, 0.0021°; asserted within 2× of each).
#[test]
fn digftsmc_tracks_with_noisy_sensors() {
    const README_DEG: [f64; 3] = [0.0026, 0.0106, 0.0021];
    let (_, rows, m) = run(&[]);
    for (axis, (&e, readme)) in m
        .error_deg
        .max_abs_after_3s
        .iter()
        .zip(README_DEG)
        .enumerate()
    {
        assert!(
            e < 0.02 && e < 2.0 * readme,
            "axis {axis}: max error {e}° after 3 s with noisy sensors (README {readme}°)"
        );
    }
    assert_tensions_inside(&rows, 10.0, 200.0, "noisy");
}

/// The literal `sign` switching (`controller.switching=sign`) chatters:
/// README "chatters at 0.25° instead" (default sensors), `docs/model.md` R10
/// "a limit cycle of tenths of a degree (about 0.25° with DIGFTSMC), even
/// without waves". Measured 0.258°, 0.257°, 0.204° (default sensors) and
/// 0.237°, 0.229°, 0.186° (ideal sensors, no waves).
#[test]
fn sign_switching_chatters_at_a_quarter_degree() {
    for sets in [
        &["controller.switching=sign"][..],
        &[
            "controller.switching=sign",
            "sensors.ideal=true",
            "waves.gain=0",
        ][..],
    ] {
        let (_, rows, m) = run(sets);
        let e = m.error_deg.max_abs_after_3s;
        let largest = e.iter().copied().fold(0.0, f64::max);
        assert!(
            (0.2..=0.3).contains(&largest),
            "{sets:?}: largest max error {largest}° after 3 s, README about 0.25°"
        );
        for (axis, (max, rms)) in e.iter().zip(m.error_deg.rms_after_3s).enumerate() {
            // a limit cycle on every axis, not one excursion: the RMS is
            // a large share of the peak (measured 0.10-0.11°)
            assert!(
                *max > 0.15 && rms > 0.05,
                "{sets:?}: axis {axis}: max {max}°, RMS {rms}° after 3 s"
            );
        }
        assert_tensions_inside(&rows, 10.0, 200.0, "sign");
    }
}

/// Same launch file and seed: a bit-identical trace. Another seed: another one.
#[test]
fn lockstep_is_deterministic() {
    let sets = ["run.duration_s=2".to_string()];
    let cfg = LaunchConfig::load(None, &sets).unwrap();
    let (a, _) = sim::run(&cfg, |_| {}).unwrap();
    let (b, _) = sim::run(&cfg, |_| {}).unwrap();
    assert_eq!(a.len(), 2000);
    for (x, y) in a.iter().zip(&b) {
        let (vx, vy) = (x.values(), y.values());
        for i in 0..vx.len() {
            assert_eq!(
                vx[i].to_bits(),
                vy[i].to_bits(),
                "column {i} at t = {}",
                x.t_s
            );
        }
        assert_eq!(x.flags, y.flags);
    }
    let cfg2 = LaunchConfig::load(None, &["run.duration_s=2".into(), "run.seed=2".into()]).unwrap();
    let (c, _) = sim::run(&cfg2, |_| {}).unwrap();
    assert!(
        a.iter().zip(&c).any(|(x, y)| x.mex_nm != y.mex_nm),
        "the seed must change the waves"
    );
}

/// The paper's step design, started as printed (integrals from 0), overshoots
/// far more than the paper's 0.64-0.75 % (`docs/model.md` R13): the README
/// states 27.0 %, 8.5 %, 29.0 % and 2 % settling in 0.87, 0.73, 0.89 s. The
/// documented option `reference.shaping = "min-jerk"` gives a step under 1 %
/// overshoot and 2 % settling under 0.6 s on every axis (README: 0.04 %,
/// 0.19 %, 0.02 %, 0.35 s on every axis).
#[test]
fn step_response_paper_design_and_shaped() {
    let (_, _, paper) = run(&["sensors.ideal=true", "reference.scenario=step"]);
    let p = paper.step.expect("step metrics");
    let readme_pct = [27.0, 8.5, 29.0];
    let readme_s = [0.87, 0.73, 0.89];
    for axis in 0..3 {
        assert!(
            (p.overshoot_pct[axis] - readme_pct[axis]).abs() < 2.0,
            "axis {axis}: paper design overshoot {}%, README {}%",
            p.overshoot_pct[axis],
            readme_pct[axis]
        );
        assert!(
            (p.settling_2pct_s[axis] - readme_s[axis]).abs() < 0.05,
            "axis {axis}: paper design settling {} s, README {} s",
            p.settling_2pct_s[axis],
            readme_s[axis]
        );
    }
    let (_, rows, shaped) = run(&[
        "sensors.ideal=true",
        "reference.scenario=step",
        "reference.shaping=min-jerk",
    ]);
    assert_shaped_step(&shaped, [0.04, 0.19, 0.02], "ideal sensors");
    assert_tensions_inside(&rows, 10.0, 200.0, "shaped step");
}

/// The README's shaped step "with or without sensor noise": with the
/// default sensors 0.05 %, 0.21 %, 0.04 % overshoot, below 1 % and 0.6 s
/// settling on every axis.
#[test]
fn shaped_step_with_noisy_sensors() {
    let (_, rows, shaped) = run(&["reference.scenario=step", "reference.shaping=min-jerk"]);
    assert_shaped_step(&shaped, [0.05, 0.21, 0.04], "default sensors");
    assert_tensions_inside(&rows, 10.0, 200.0, "shaped step, noisy");
}

/// The shaped step's claims: below 1 % overshoot and under 0.6 s to settle
/// within 2 % on every axis, each overshoot within 0.1 percentage point of
/// the README's figure and the settling time within 0.05 s of its 0.35 s.
fn assert_shaped_step(m: &Metrics, readme_pct: [f64; 3], what: &str) {
    let s = m.step.as_ref().expect("step metrics");
    for (axis, readme) in readme_pct.into_iter().enumerate() {
        let (o, t) = (s.overshoot_pct[axis], s.settling_2pct_s[axis]);
        assert!(
            o < 1.0 && (o - readme).abs() < 0.1,
            "{what}: axis {axis}: overshoot {o}%, README {readme}%"
        );
        assert!(
            t < 0.6 && (t - 0.35).abs() < 0.05,
            "{what}: axis {axis}: settling {t} s, README 0.35 s"
        );
    }
}

/// world-hold: the camera holds its attitude in {S} while the catamaran rolls
/// and pitches by degrees (the README: 0.0019°, 0.0095°, 0.0011° after 3 s
/// with ideal sensors, asserted within twice that).
#[test]
fn world_hold_cancels_the_catamaran() {
    let (_, rows, m) = run(&["sensors.ideal=true", "reference.scenario=world-hold"]);
    let roll_max = rows
        .iter()
        .map(|r| r.cat_roll_deg.abs())
        .fold(0.0, f64::max);
    assert!(roll_max > 2.5, "the catamaran must roll ({roll_max}°)");
    let readme = [0.0019, 0.0095, 0.0011];
    for (axis, e) in m.world_error_deg.max_abs_after_3s.iter().enumerate() {
        assert!(
            *e < 2.0 * readme[axis],
            "axis {axis}: camera error in the world frame {e}° (README {}°)",
            readme[axis]
        );
    }
}
