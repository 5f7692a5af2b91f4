//! (3) Garbage in: never a panic, never a non-finite number out.

mod common;

use common::Trajectory;
use estimator::{EstimatorConfig, EstimatorStage};
use platform::params::PlatformParams;
use platform::sensors::SensorSpecs;
use proptest::prelude::*;
use shared_types::{EstState, Header, SenseSample, FLAG_DEGRADED, PERIOD_NS};

fn all_finite(e: &EstState) -> bool {
    let arrays = [
        e.theta,
        e.omega_p,
        e.gyro_bias_p,
        e.theta_var,
        e.theta_o,
        e.omega_o,
        e.alpha_o,
        e.specific_force_o,
    ];
    arrays.iter().flatten().all(|x| x.is_finite()) && e.fk_residual_m.is_finite()
}

fn any3() -> impl Strategy<Value = [f64; 3]> {
    proptest::array::uniform3(proptest::num::f64::ANY)
}

/// A field value: arbitrary bits, or something special, or plausible.
fn val() -> impl Strategy<Value = f64> {
    prop_oneof![
        proptest::num::f64::ANY,
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(0.0),
        Just(1e300),
        -40.0f64..40.0,
        0.3f64..0.5,
    ]
}

fn sample() -> impl Strategy<Value = SenseSample> {
    (
        (any::<u64>(), any::<u64>(), any::<u32>(), any::<u32>()),
        (any3(), any3(), any3(), any3()),
        proptest::array::uniform4(val()),
        (
            proptest::array::uniform3(val()),
            proptest::array::uniform3(val()),
        ),
        any::<u32>(),
    )
        .prop_map(
            |((seq, cycle, epoch, flags), (gp, ap, go, ao), len, (gp2, go2), valid)| SenseSample {
                header: Header {
                    seq,
                    cycle,
                    origin_ns: seq,
                    stamp_ns: cycle,
                    epoch,
                    flags,
                },
                gyro_p: if valid & 0x100 != 0 { gp2 } else { gp },
                accel_p: ap,
                gyro_o: if valid & 0x200 != 0 { go2 } else { go },
                accel_o: ao,
                cable_len: len,
                valid,
                _pad: 0,
            },
        )
}

fn specs(ideal: bool) -> SensorSpecs {
    SensorSpecs {
        ideal,
        ..SensorSpecs::default()
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    /// From a cold start, garbage only.
    #[test]
    fn garbage_from_cold_start(samples in proptest::collection::vec(sample(), 1..40), ideal in any::<bool>()) {
        let mut est = EstimatorStage::new(&EstimatorConfig::default(), &PlatformParams::default(), &specs(ideal), 3).unwrap();
        for (i, s) in samples.iter().enumerate() {
            let e = est.step(s, i as u64);
            prop_assert!(all_finite(&e), "{e:?}");
        }
    }

    /// Garbage interleaved with a good trajectory, after initialisation:
    /// no panic, finite, and the estimate recovers to the truth.
    #[test]
    fn garbage_mid_trajectory(garbage in proptest::collection::vec((sample(), any::<bool>()), 1..30), ideal in any::<bool>()) {
        let traj = Trajectory::new();
        let mut est = EstimatorStage::new(&EstimatorConfig::default(), &PlatformParams::default(), &specs(ideal), 3).unwrap();
        let mut k = 0u64;
        for _ in 0..20 {
            let e = est.step(&traj.sample(k).0, k * PERIOD_NS);
            prop_assert!(all_finite(&e));
            k += 1;
        }
        for (g, keep_header) in &garbage {
            let mut s = *g;
            if *keep_header {
                s.header = traj.sample(k).0.header;
            }
            let e = est.step(&s, k * PERIOD_NS);
            prop_assert!(all_finite(&e), "{e:?}");
            k += 1;
        }
        // good data again: with ideal sensors back on the truth at once
        // (a wild cycle number may have made the filter think a long gap
        // passed; FK still pins θ)
        for _ in 0..5 {
            let (s, tr) = traj.sample(k);
            let e = est.step(&s, k * PERIOD_NS);
            prop_assert!(all_finite(&e));
            if ideal {
                for i in 0..3 {
                    prop_assert!((e.theta[i] - tr.theta[i]).abs() < 1e-9, "{e:?} vs {tr:?}");
                }
                prop_assert_eq!(e.header.flags & FLAG_DEGRADED, 0);
            }
            k += 1;
        }
    }
}
