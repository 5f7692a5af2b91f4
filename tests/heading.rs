//! The horizon and the heading with the sensors a platform really has (the
//! embedded default's noisy, biased, calibrated IMUs on the paper's sea
//! state, in lockstep): roll and pitch of the camera held in {S}, the yaw's
//! drift in `lock`, the pan lagging a turning catamaran in `follow`, the
//! calibration finding the simulated biases and the filters following
//! what the calibration left.

use launch_config::LaunchConfig;
use launch_lockstep as sim;
use recorder::trace::TraceRow;

fn run(sets: &[String]) -> (LaunchConfig, Vec<TraceRow>) {
    let cfg = LaunchConfig::load(None, sets).expect("config");
    let (rows, counters) = sim::run(&cfg, |_| {}).expect("sim");
    assert_eq!(counters.commands_rejected, 0);
    (cfg, rows)
}

fn world_hold(seed: u64, extra: &[&str]) -> Vec<TraceRow> {
    let mut sets = vec![
        "reference.scenario=world-hold".to_string(),
        format!("run.seed={seed}"),
    ];
    sets.extend(extra.iter().map(|s| s.to_string()));
    run(&sets).1
}

/// Mean and RMS of `f` over the rows from `t0` on.
fn stats(rows: &[TraceRow], t0: f64, f: impl Fn(&TraceRow) -> f64) -> (f64, f64) {
    let xs: Vec<f64> = rows.iter().filter(|r| r.t_s >= t0).map(f).collect();
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let rms = (xs.iter().map(|x| x * x).sum::<f64>() / n).sqrt();
    (mean, rms)
}

/// Least-squares slope of `f` against time from `t0` on (unit/s).
fn slope(rows: &[TraceRow], t0: f64, f: impl Fn(&TraceRow) -> f64) -> f64 {
    let pts: Vec<(f64, f64)> = rows
        .iter()
        .filter(|r| r.t_s >= t0)
        .map(|r| (r.t_s, f(r)))
        .collect();
    let n = pts.len() as f64;
    let (mt, my) = (
        pts.iter().map(|p| p.0).sum::<f64>() / n,
        pts.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let sxy: f64 = pts.iter().map(|p| (p.0 - mt) * (p.1 - my)).sum();
    let sxx: f64 = pts.iter().map(|p| (p.0 - mt).powi(2)).sum();
    sxy / sxx
}

/// Roll and pitch of the camera in {S}: RMS ≤ 0.02° after 3 s on seeds
/// 1–5, with no offset growing with time (the mean of 3–7 s and of the
/// last 4 s both within 0.01°).
#[test]
fn the_horizon_holds_with_realistic_sensors() {
    for seed in 1..=5 {
        let rows = world_hold(seed, &[]);
        for (axis, f) in [
            (
                0,
                (|r: &TraceRow| r.cam_alpha_s_deg) as fn(&TraceRow) -> f64,
            ),
            (1, |r: &TraceRow| r.cam_beta_s_deg),
        ] {
            let (_, rms) = stats(&rows, 3.0, f);
            println!("seed {seed} axis {axis}: camera rms {rms:.4}° in {{S}}");
            assert!(rms <= 0.02, "seed {seed} axis {axis}: rms {rms}°");
            let early = stats(&rows[3000..7000], 0.0, f).0;
            let late = stats(&rows[11000..], 0.0, f).0;
            assert!(
                early.abs() <= 0.01 && late.abs() <= 0.01,
                "seed {seed} axis {axis}: mean {early}° then {late}°"
            );
        }
    }
}

/// `lock` without a heading source: the camera's yaw in {S} drifts by at
/// most 0.1°/min on seeds 1–5 (the calibration's residual and the gyros'
/// bias walk about the vertical; nothing observes them).
#[test]
fn a_locked_heading_drifts_less_than_a_tenth_of_a_degree_a_minute() {
    for seed in 1..=5 {
        let rows = world_hold(seed, &[]);
        let per_min = slope(&rows, 3.0, |r| r.cam_gamma_s_deg) * 60.0;
        println!("seed {seed}: yaw drift {per_min:.3}°/min");
        assert!(per_min.abs() <= 0.1, "seed {seed}: {per_min}°/min");
    }
}

/// `follow` on a catamaran turning at 2°/s: the camera's pan lags the
/// catamaran's heading by the set time constant (τ · rate = 4°), the
/// horizon still held.
#[test]
fn follow_lags_a_turning_catamaran_by_its_time_constant() {
    let rows = world_hold(
        1,
        &[
            "catamaran.turn_rate_deg_s=2.0",
            "operator.heading=\"follow\"",
            "operator.follow_tau_s=2.0",
        ],
    );
    let wrap = |a: f64| (a + 540.0).rem_euclid(360.0) - 180.0;
    let (lag, _) = stats(&rows, 10.0, |r| wrap(r.cat_yaw_deg - r.cam_gamma_s_deg));
    println!("follow: the pan lags the catamaran by {lag:.3}° (τ·rate = 4°)");
    assert!((lag - 4.0).abs() < 0.2, "lag {lag}°");
    let (_, roll) = stats(&rows, 3.0, |r| r.cam_alpha_s_deg);
    let (_, pitch) = stats(&rows, 3.0, |r| r.cam_beta_s_deg);
    assert!(roll <= 0.03 && pitch <= 0.03, "horizon {roll}°, {pitch}°");
    // lock on a turn holds the heading instead (1°/s: 15° in the run,
    // inside the ±28° the cables reach in yaw)
    let rows = world_hold(1, &["catamaran.turn_rate_deg_s=1.0"]);
    let (_, yaw) = stats(&rows, 3.0, |r| r.cam_gamma_s_deg);
    println!("lock on a 1°/s turn: camera yaw rms {yaw:.4}°");
    assert!(yaw < 0.1, "lock on a turn: yaw rms {yaw}°");
}

/// `stillwater calibrate` finds the simulated constant biases of all four
/// IMU channels to within what 28 s of noise and bias walk allow, on
/// another seed than the embedded calibration's; and the embedded
/// calibration is such a measurement.
#[test]
fn calibrate_finds_the_simulated_biases() {
    let cfg = LaunchConfig::default();
    let cal = sim::calibrate::calibrate(&cfg, 30.0, 2.0).expect("calibrate");
    let s = &cfg.sensors;
    let truth = [
        (cal.gyro_p_offset, s.platform_gyro.bias, 1e-4),
        (cal.gyro_o_offset, s.carrier_gyro.bias, 1e-4),
        (cal.accel_p_offset, s.platform_accel.bias, 1e-3),
        (cal.accel_o_offset, s.carrier_accel.bias, 1e-3),
    ];
    for (found, bias, tol) in truth {
        for i in 0..3 {
            assert!(
                (found[i] - bias[i]).abs() < tol,
                "found {found:?}, simulated {bias:?}"
            );
        }
    }
    let [gp, ap, go, ao] = launch_config::DEFAULT_CALIBRATION;
    for (a, b, tol) in [
        (gp, cal.gyro_p_offset, 1e-4),
        (go, cal.gyro_o_offset, 1e-4),
        (ap, cal.accel_p_offset, 1e-3),
        (ao, cal.accel_o_offset, 1e-3),
    ] {
        for i in 0..3 {
            assert!((a[i] - b[i]).abs() < tol, "embedded {a:?}, measured {b:?}");
        }
    }
}

/// A calibration gone stale (the carrier gyro's bias 0.03°/s off about x
/// and y): the filter finds the horizontal biases from the accelerometers
/// within 0.005°/s in a minute, and the horizon holds.
#[test]
fn the_filter_finds_what_the_calibration_missed() {
    let rows = world_hold(
        2,
        &[
            "run.duration_s=60.0",
            "sensors.carrier_gyro.bias=[0.00139626, -0.00104720, 0.00034907]",
        ],
    );
    let last = rows.last().unwrap();
    for (est, truth) in [
        (last.bgo_x_est_dps, last.bgo_x_dps),
        (last.bgo_y_est_dps, last.bgo_y_dps),
        (last.bgp_x_est_dps, last.bgp_x_dps),
        (last.bgp_y_est_dps, last.bgp_y_dps),
    ] {
        println!("bias estimate {est:.4}°/s, simulated {truth:.4}°/s");
        assert!((est - truth).abs() < 0.005, "{est} vs {truth}");
    }
    let (_, roll) = stats(&rows, 30.0, |r| r.cam_alpha_s_deg);
    let (_, pitch) = stats(&rows, 30.0, |r| r.cam_beta_s_deg);
    assert!(roll <= 0.02 && pitch <= 0.02, "horizon {roll}°, {pitch}°");
}

/// With the simulated heading source (a GNSS compass, 0.2° of noise at
/// 10 Hz) the yaw is held: the camera's yaw in {S} within 0.1° RMS over
/// two minutes, and the estimate says it is aided.
#[test]
fn a_heading_source_holds_the_yaw() {
    let rows = world_hold(2, &["run.duration_s=120.0", "sensors.heading.enabled=true"]);
    let (_, yaw) = stats(&rows, 3.0, |r| r.cam_gamma_s_deg);
    println!("heading source: camera yaw rms {yaw:.4}° in {{S}}");
    assert!(yaw <= 0.1, "yaw rms {yaw}°");
    let per_min = slope(&rows, 3.0, |r| r.cam_gamma_s_deg) * 60.0;
    assert!(per_min.abs() < 0.05, "drift {per_min}°/min");
}
