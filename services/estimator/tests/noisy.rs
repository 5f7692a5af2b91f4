//! (2) Noisy sensors: the EKF beats forward kinematics alone, finds the
//! gyro bias, and its rate beats the raw gyro's.

mod common;

use common::{Noise, Trajectory, DT};
use estimator::{EstimatorConfig, EstimatorStage};
use nalgebra::Vector3;
use platform::deg;
use platform::kinematics::{forward_kinematics, FkOptions};
use platform::params::PlatformParams;
use platform::rotation::rotation;
use platform::sensors::SensorSpecs;
use shared_types::{FLAGS_FATAL, FLAG_EST_INIT, PERIOD_NS};

fn specs(bias: Vector3<f64>) -> SensorSpecs {
    let mut s = SensorSpecs::default();
    s.platform_gyro.bias = [bias.x, bias.y, bias.z];
    // the test's carrier gyro is unbiased (there is no carrier-bias estimate)
    s.carrier_gyro.bias = [0.0; 3];
    s
}

struct Run {
    rms_ekf: f64,
    rms_fk: f64,
    rms_w_ekf: f64,
    rms_w_raw: f64,
    rms_w_floor: f64,
    bias_settle_s: Option<f64>,
    final_bias: Vector3<f64>,
    mean_var: f64,
}

fn run(seed: u64, bias: Vector3<f64>, seconds: f64) -> Run {
    let traj = Trajectory::new();
    let mut noise = Noise::new(seed, bias);
    let mut est = EstimatorStage::new(
        &EstimatorConfig::default(),
        &PlatformParams::default(),
        &specs(bias),
        1,
    )
    .unwrap();
    let n = (seconds / DT) as u64;
    let t0 = (2.0 / DT) as u64;
    let (mut se, mut sf, mut sw, mut swr, mut swf, mut cnt, mut var) =
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    let mut fk_theta = Vector3::zeros();
    let mut settled_since: Option<u64> = None;
    let mut final_bias = Vector3::zeros();
    for k in 0..n {
        let (mut s, tr) = traj.sample(k);
        noise.apply(&mut s);
        let e = est.step(&s, k * PERIOD_NS);
        assert_eq!(
            e.header.flags & (FLAGS_FATAL | FLAG_EST_INIT),
            0,
            "cycle {k}"
        );
        let fk = forward_kinematics(&traj.geom, &s.cable_len, &fk_theta, &FkOptions::default());
        assert!(fk.converged);
        fk_theta = fk.theta;
        let b = Vector3::from(e.gyro_bias_p);
        let ok = (0..3).all(|i| (b[i] - bias[i]).abs() <= 0.2 * bias[i].abs());
        settled_since = match (ok, settled_since) {
            (true, None) => Some(k),
            (true, s) => s,
            (false, _) => None,
        };
        final_bias = b;
        if k >= t0 {
            se += (Vector3::from(e.theta) - tr.theta).norm_squared();
            sf += (fk.theta - tr.theta).norm_squared();
            sw += (Vector3::from(e.omega_p) - tr.omega_p).norm_squared();
            // the raw gyro's rate, without a bias estimate: the platform
            // gyro less the carrier's rate, at the estimated attitude
            let r_est = rotation(&Vector3::from(e.theta));
            let raw = Vector3::from(s.gyro_p) - r_est.transpose() * Vector3::from(s.gyro_o);
            swr += (raw - tr.omega_p).norm_squared();
            // the same with the true bias removed: the gyro noise alone
            swf += (raw - bias - tr.omega_p).norm_squared();
            var += e.theta_var.iter().sum::<f64>();
            cnt += 1.0;
        }
    }
    Run {
        rms_ekf: (se / cnt).sqrt(),
        rms_fk: (sf / cnt).sqrt(),
        rms_w_ekf: (sw / cnt).sqrt(),
        rms_w_raw: (swr / cnt).sqrt(),
        rms_w_floor: (swf / cnt).sqrt(),
        bias_settle_s: settled_since.map(|k| k as f64 * DT),
        final_bias,
        mean_var: var / cnt,
    }
}

#[test]
fn noisy_sensors_beat_fk_and_find_the_bias() {
    let bias = Vector3::new(deg(0.05), deg(-0.05), deg(0.05));
    for seed in [1u64, 2, 3] {
        let r = run(seed, bias, 12.0);
        eprintln!(
            "seed {seed}: attitude RMS (t > 2 s) EKF {:.3e}° vs FK-only {:.3e}° \
             (predicted σ {:.3e}°); rate RMS {:.3e}°/s (raw gyro {:.3e}°/s, \
             noise floor {:.3e}°/s); bias settles (±20 %) at {:?} s; \
             final bias {:.4?}°/s (true {:.4?})",
            r.rms_ekf.to_degrees(),
            r.rms_fk.to_degrees(),
            r.mean_var.sqrt().to_degrees(),
            r.rms_w_ekf.to_degrees(),
            r.rms_w_raw.to_degrees(),
            r.rms_w_floor.to_degrees(),
            r.bias_settle_s,
            r.final_bias.map(f64::to_degrees),
            bias.map(f64::to_degrees),
        );
        // measured 1.67e-4° (the filter's own σ 1.73e-4°)
        assert!(r.rms_ekf < deg(5e-4), "EKF RMS {}°", r.rms_ekf.to_degrees());
        assert!(
            r.rms_ekf < r.rms_fk,
            "EKF {} not below FK {}",
            r.rms_ekf,
            r.rms_fk
        );
        // The EKF's rate (the gyro minus its bias estimate) is better than
        // the raw gyro's: measured 0.975-0.977 of its RMS error. The gyro
        // noise (0.39°/s RMS, the floor: the raw rate less the true bias)
        // dominates both; what the bias estimate removes is the bias. The
        // raw rate carries all of the 0.087°/s; the EKF's leaves
        // 0.0023-0.0038°/s of it (√(RMS² − floor²)).
        assert!(
            r.rms_w_ekf < 0.99 * r.rms_w_raw,
            "EKF rate RMS {}°/s not below the raw gyro's {}°/s",
            r.rms_w_ekf.to_degrees(),
            r.rms_w_raw.to_degrees()
        );
        let left = |rms: f64| (rms.powi(2) - r.rms_w_floor.powi(2)).max(0.0).sqrt();
        assert!(
            left(r.rms_w_ekf) < 0.1 * bias.norm() && left(r.rms_w_raw) > 0.9 * bias.norm(),
            "bias left in the rate: EKF {}°/s, raw {}°/s, of {}°/s",
            left(r.rms_w_ekf).to_degrees(),
            left(r.rms_w_raw).to_degrees(),
            bias.norm().to_degrees()
        );
        let settle = r.bias_settle_s.expect("bias never settled within 20 %");
        assert!(settle <= 10.0, "bias settled only at {settle} s");
    }
}
