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
/// 0.02° after 3 s; it beats GFTSMC and SMC on the same disturbance; the
/// tensions stay inside [10, 200] N on every cycle.
#[test]
fn digftsmc_meets_the_paper_and_beats_the_others() {
    let (_, rows_d, d) = run(&["sensors.ideal=true", "controller.kind=digftsmc"]);
    for (axis, e) in d.error_deg.max_abs_after_3s.iter().enumerate() {
        assert!(*e < 0.02, "axis {axis}: max error {e}° after 3 s");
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

/// With the default, noisy sensors DIGFTSMC still tracks within a few
/// hundredths of a degree (the figure is reported in the README).
#[test]
fn digftsmc_tracks_with_noisy_sensors() {
    let (_, rows, m) = run(&[]);
    for e in m.error_deg.max_abs_after_3s {
        assert!(e < 0.05, "max error {e}° after 3 s with noisy sensors");
    }
    assert_tensions_inside(&rows, 10.0, 200.0, "noisy");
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
/// far more than the paper's 0.64-0.75 % (`docs/model.md` R13); the documented
/// option `reference.shaping = "min-jerk"` gives a step under 1 % overshoot
/// and 2 % settling under 0.6 s on every axis.
#[test]
fn step_response_paper_design_and_shaped() {
    let (_, _, paper) = run(&["sensors.ideal=true", "reference.scenario=step"]);
    let p = paper.step.expect("step metrics");
    assert!(
        p.overshoot_pct.iter().any(|&o| o > 1.0),
        "paper design overshoot {:?}",
        p.overshoot_pct
    );
    let (_, rows, shaped) = run(&[
        "sensors.ideal=true",
        "reference.scenario=step",
        "reference.shaping=min-jerk",
    ]);
    let s = shaped.step.expect("step metrics");
    for axis in 0..3 {
        assert!(
            s.overshoot_pct[axis] < 1.0,
            "axis {axis}: overshoot {}%",
            s.overshoot_pct[axis]
        );
        assert!(
            s.settling_2pct_s[axis] < 0.6,
            "axis {axis}: settling {} s",
            s.settling_2pct_s[axis]
        );
    }
    assert_tensions_inside(&rows, 10.0, 200.0, "shaped step");
}

/// world-hold: the camera holds its attitude in {S} while the catamaran rolls
/// and pitches by degrees.
#[test]
fn world_hold_cancels_the_catamaran() {
    let (_, rows, m) = run(&["sensors.ideal=true", "reference.scenario=world-hold"]);
    let roll_max = rows
        .iter()
        .map(|r| r.cat_roll_deg.abs())
        .fold(0.0, f64::max);
    assert!(roll_max > 2.5, "the catamaran must roll ({roll_max}°)");
    for e in m.world_error_deg.max_abs_after_3s {
        assert!(e < 0.02, "camera error in the world frame {e}°");
    }
}
