//! Ideal sensors: the estimate is the truth to numerical precision.

mod common;

use common::{max_abs_diff, Trajectory, DT};
use estimator::{EstimatorConfig, EstimatorStage};
use platform::params::PlatformParams;
use platform::sensors::SensorSpecs;
use shared_types::{
    CH_ALL, CH_ENCODER_0, CH_GYRO_O, CH_GYRO_P, FLAG_DEGRADED, FLAG_EST_INIT,
    FLAG_EST_PREDICT_ONLY, FLAG_FK_POOR, FLAG_SENSOR_FAULT, PERIOD_NS,
};

fn ideal_stage(epoch: u32) -> EstimatorStage {
    let specs = SensorSpecs {
        ideal: true,
        ..SensorSpecs::default()
    };
    EstimatorStage::new(
        &EstimatorConfig::default(),
        &PlatformParams::default(),
        &specs,
        epoch,
    )
    .unwrap()
}

/// (1) and (5): θ, ω_p and the carrier tilt exact every cycle.
#[test]
fn ideal_sensors_give_the_truth_every_cycle() {
    let traj = Trajectory::new();
    let mut est = ideal_stage(7);
    let (mut worst_th, mut worst_w, mut worst_tilt, mut worst_alpha) =
        (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for k in 0..10_000u64 {
        let (s, tr) = traj.sample(k);
        let e = est.step(&s, k * PERIOD_NS + 5000);
        assert_eq!(e.header.seq, k);
        assert_eq!(e.header.epoch, 7);
        assert_eq!(e.header.cycle, k);
        assert_eq!(e.header.origin_ns, s.header.origin_ns);
        assert_eq!(e.header.stamp_ns, k * PERIOD_NS + 5000);
        assert_eq!(e.header.flags, 0, "cycle {k}: flags {:#x}", e.header.flags);
        worst_th = worst_th.max(max_abs_diff(&e.theta, &tr.theta));
        worst_w = worst_w.max(max_abs_diff(&e.omega_p, &tr.omega_p));
        assert_eq!(e.gyro_bias_p, [0.0; 3]);
        // carrier: rate as measured, tilt exact, force exact
        assert_eq!(e.omega_o, s.gyro_o);
        assert_eq!(e.specific_force_o, s.accel_o);
        let tilt = (e.theta_o[0] - tr.theta_o.x)
            .abs()
            .max((e.theta_o[1] - tr.theta_o.y).abs());
        if k >= 2 {
            // exact once the angular acceleration is (the lever arm of the
            // carrier IMU needs it)
            worst_tilt = worst_tilt.max(tilt);
            // the 3-point difference is O(dt²)
            worst_alpha = worst_alpha.max(max_abs_diff(&e.alpha_o, &tr.alpha_o));
        }
        assert!(e.theta_var.iter().all(|v| (0.0..1e-12).contains(v)));
        assert!(e.fk_residual_m < 1e-12);
    }
    eprintln!(
        "ideal: max |θ̂−θ| = {worst_th:.2e} rad, max |ω̂−ω| = {worst_w:.2e} rad/s, \
         max tilt error = {worst_tilt:.2e} rad, max |α̂_o−α_o| = {worst_alpha:.2e} rad/s²"
    );
    assert!(worst_th < 1e-9, "{worst_th}");
    assert!(worst_w < 1e-9, "{worst_w}");
    // the carrier IMU's lever arm (0.62 m) is removed with the 3-point
    // difference's α, exact to O(dt²): the tilt is exact to that
    assert!(worst_tilt < 1e-5, "{worst_tilt}");
    assert!(worst_alpha < 1e-3, "{worst_alpha}");
}

/// (4): a fresh estimator fed mid-trajectory data is right in its first
/// cycle (bumpless start from the present data).
#[test]
fn restarted_estimator_converges_in_its_first_cycle() {
    let traj = Trajectory::new();
    let mut first = ideal_stage(1);
    for k in 0..3000u64 {
        first.step(&traj.sample(k).0, k * PERIOD_NS);
    }
    for start in [3000u64, 4321, 7777] {
        let mut est = ideal_stage(2);
        for k in start..start + 100 {
            let (s, tr) = traj.sample(k);
            let e = est.step(&s, k * PERIOD_NS);
            assert!(max_abs_diff(&e.theta, &tr.theta) < 1e-9, "cycle {k}");
            assert!(max_abs_diff(&e.omega_p, &tr.omega_p) < 1e-9, "cycle {k}");
            // carrier roll and pitch too, from the third cycle (the lever
            // arm of the carrier IMU needs the angular acceleration)
            if k >= start + 2 {
                assert!((e.theta_o[0] - tr.theta_o.x).abs() < 1e-5, "cycle {k}");
                assert!((e.theta_o[1] - tr.theta_o.y).abs() < 1e-5, "cycle {k}");
            }
            assert_eq!(e.header.flags, 0, "cycle {k}");
            assert_eq!(e.header.seq, k - start);
        }
    }
}

/// A skipped cycle is a 2 ms step: still exact, and α_o stays right.
#[test]
fn skipped_cycles_are_longer_steps() {
    let traj = Trajectory::new();
    let mut est = ideal_stage(1);
    let mut k = 0u64;
    let mut n = 0;
    while k < 5000 {
        let (s, tr) = traj.sample(k);
        let e = est.step(&s, k * PERIOD_NS);
        assert!(max_abs_diff(&e.theta, &tr.theta) < 1e-9);
        assert!(max_abs_diff(&e.omega_p, &tr.omega_p) < 1e-9);
        if n >= 2 {
            assert!(max_abs_diff(&e.alpha_o, &tr.alpha_o) < 1e-3, "cycle {k}");
        }
        k += if n % 3 == 0 { 2 } else { 1 };
        n += 1;
    }
}

/// Before any valid encoder reading the output says "not initialised";
/// the first valid one initialises.
#[test]
fn init_flag_until_the_first_fk() {
    let traj = Trajectory::new();
    let mut est = ideal_stage(1);
    for k in 0..10u64 {
        let (mut s, _) = traj.sample(k);
        s.valid &= !(CH_ENCODER_0 << 2);
        let e = est.step(&s, k * PERIOD_NS);
        assert_ne!(e.header.flags & FLAG_EST_INIT, 0);
        assert_ne!(e.header.flags & FLAG_EST_PREDICT_ONLY, 0);
        assert!(!est.is_initialised());
    }
    let (s, tr) = traj.sample(10);
    let e = est.step(&s, 10 * PERIOD_NS);
    assert_eq!(e.header.flags, 0);
    assert!(max_abs_diff(&e.theta, &tr.theta) < 1e-9);
}

/// One encoder lost: the other three cables still give the attitude,
/// exactly, and the estimate says which is out. Two lost: prediction only,
/// then degraded after max_predict_cycles; back to exact on their return.
#[test]
fn encoder_outage_predicts_then_degrades() {
    let traj = Trajectory::new();
    let mut est = ideal_stage(1);
    let max = EstimatorConfig::default().max_predict_cycles as u64;
    for k in 0..1000u64 {
        est.step(&traj.sample(k).0, k * PERIOD_NS);
    }
    for k in 1000..1100u64 {
        let (mut s, tr) = traj.sample(k);
        s.valid = CH_ALL & !(CH_ENCODER_0 << 2);
        let e = est.step(&s, k * PERIOD_NS);
        assert_eq!(e.header.flags & (FLAG_EST_PREDICT_ONLY | FLAG_DEGRADED), 0);
        assert_ne!(e.header.flags & FLAG_SENSOR_FAULT, 0);
        assert_eq!(e.sensor_faults, CH_ENCODER_0 << 2);
        assert!(max_abs_diff(&e.theta, &tr.theta) < 1e-9, "cycle {k}");
    }
    let mut worst = 0.0f64;
    for (i, k) in (1100..1200u64).enumerate() {
        let (mut s, tr) = traj.sample(k);
        s.valid = CH_ALL & !CH_ENCODER_0 & !(CH_ENCODER_0 << 1);
        let e = est.step(&s, k * PERIOD_NS);
        let f = e.header.flags;
        assert_ne!(f & FLAG_EST_PREDICT_ONLY, 0);
        assert_eq!(f & FLAG_FK_POOR, 0, "FK did not run");
        assert_eq!(f & FLAG_DEGRADED != 0, i as u64 + 1 > max, "cycle {i}");
        if i < 50 {
            worst = worst.max(max_abs_diff(&e.theta, &tr.theta));
        }
        // the rate is still measured
        assert!(max_abs_diff(&e.omega_p, &tr.omega_p) < 1e-6);
    }
    eprintln!("gyro-only prediction over 50 ms: max |θ̂−θ| = {worst:.2e} rad");
    assert!(worst < 1e-6);
    let (s, tr) = traj.sample(1200);
    let e = est.step(&s, 1200 * PERIOD_NS);
    assert_eq!(e.header.flags, 0);
    assert_eq!(e.sensor_faults, 0);
    // one onset of the first, one of the two
    assert_eq!(e.sensor_fault_count, 3);
    assert!(max_abs_diff(&e.theta, &tr.theta) < 1e-9);
}

/// Encoder lengths that no attitude explains: FK is poor, no update.
#[test]
fn impossible_lengths_are_flagged_fk_poor() {
    let traj = Trajectory::new();
    let mut est = ideal_stage(1);
    for k in 0..100u64 {
        est.step(&traj.sample(k).0, k * PERIOD_NS);
    }
    let (mut s, tr) = traj.sample(100);
    s.cable_len = [0.1, 0.9, 0.1, 0.9];
    let e = est.step(&s, 100 * PERIOD_NS);
    assert_ne!(e.header.flags & FLAG_FK_POOR, 0);
    assert_ne!(e.header.flags & FLAG_EST_PREDICT_ONLY, 0);
    assert!(max_abs_diff(&e.theta, &tr.theta) < 1e-6);
}

/// Platform gyro lost: ω_p from the encoders' own rate, θ still from FK,
/// not degraded. Both gyros lost: degraded after max_predict_cycles (no
/// rate of the carrier is left).
#[test]
fn gyro_outage_takes_the_rate_from_the_encoders() {
    let traj = Trajectory::new();
    let mut est = ideal_stage(1);
    let max = EstimatorConfig::default().max_predict_cycles as u64;
    for k in 0..500u64 {
        est.step(&traj.sample(k).0, k * PERIOD_NS);
    }
    let mut worst = 0.0f64;
    for k in 500..600u64 {
        let (mut s, tr) = traj.sample(k);
        s.valid = CH_ALL & !CH_GYRO_P;
        s.gyro_p = [f64::NAN; 3];
        let e = est.step(&s, k * PERIOD_NS);
        worst = worst.max(max_abs_diff(&e.omega_p, &tr.omega_p));
        assert!(max_abs_diff(&e.theta, &tr.theta) < 1e-9);
        assert_eq!(e.header.flags & FLAG_DEGRADED, 0);
        assert_eq!(e.sensor_faults, CH_GYRO_P);
    }
    eprintln!("the encoders' rate: max |ω̂−ω| = {worst:.2e} rad/s");
    assert!(worst < 1e-3, "{worst}");
    for (i, k) in (600..700u64).enumerate() {
        let (mut s, tr) = traj.sample(k);
        s.valid = CH_ALL & !CH_GYRO_P & !CH_GYRO_O;
        let e = est.step(&s, k * PERIOD_NS);
        assert!(max_abs_diff(&e.theta, &tr.theta) < 1e-9);
        assert_eq!(e.header.flags & FLAG_DEGRADED != 0, i as u64 + 1 > max);
    }
    let (s, tr) = traj.sample(700);
    let e = est.step(&s, 700 * PERIOD_NS);
    assert_eq!(e.header.flags, 0);
    assert!(max_abs_diff(&e.omega_p, &tr.omega_p) < 1e-9);
    let _ = DT;
}
