//! Property tests of the validators: any values at all (NaN, ±inf, huge,
//! arbitrary bit patterns) never panic, and whatever is accepted is finite
//! and in range.

use proptest::prelude::*;
use shared_types::*;

fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        proptest::num::f64::ANY,
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        -1e3f64..1e3,
        any::<u64>().prop_map(f64::from_bits),
    ]
}

fn header() -> impl Strategy<Value = Header> {
    (
        any::<u64>(),
        any::<u64>(),
        any::<u64>(),
        any::<u64>(),
        any::<u32>(),
        any::<u32>(),
    )
        .prop_map(|(seq, cycle, origin_ns, stamp_ns, epoch, flags)| Header {
            seq,
            cycle,
            origin_ns,
            stamp_ns,
            epoch,
            flags,
        })
}

proptest! {
    #[test]
    fn winch_commands(h in header(), t in proptest::array::uniform4(any_f64()), m in proptest::array::uniform3(any_f64()), l in any_f64()) {
        let c = WinchCmd { header: h, tension: t, torque_p: m, lambda: l };
        let r = Ranges::default();
        if c.validate(&r).is_ok() {
            prop_assert!(c.tension.iter().all(|x| x.is_finite() && (0.0..=r.tension_max).contains(x)));
            prop_assert!(c.torque_p.iter().all(|x| x.is_finite()));
        }
    }

    #[test]
    fn torque_commands(h in header(), a in proptest::array::uniform3(any_f64()), b in proptest::array::uniform3(any_f64()), c in proptest::array::uniform3(any_f64())) {
        let s = TorqueCmd { header: h, torque_p: a, theta: b, theta_d: c, omega_d: a, controller: 1, _pad: 0 };
        if s.validate(&Ranges::default()).is_ok() {
            prop_assert!(s.torque_p.iter().chain(&s.theta).chain(&s.theta_d).all(|x| x.is_finite()));
        }
    }

    #[test]
    fn estimates_and_sensor_samples(h in header(), v in proptest::collection::vec(any_f64(), 40)) {
        let a3 = |i: usize| [v[i], v[i + 1], v[i + 2]];
        let e = EstState {
            header: h, theta: a3(0), omega_p: a3(3), gyro_bias_p: a3(6), theta_var: a3(9),
            theta_o: a3(12), omega_o: a3(15), alpha_o: a3(18), specific_force_o: a3(21),
            fk_residual_m: v[24], fk_iterations: 3, _pad: 0,
        };
        if e.validate(&Ranges::default()).is_ok() {
            prop_assert!(e.theta.iter().chain(&e.omega_p).chain(&e.alpha_o).all(|x| x.is_finite()));
        }
        let s = SenseSample {
            header: h, gyro_p: a3(25), accel_p: a3(28), gyro_o: a3(31), accel_o: a3(34),
            cable_len: [v[37], v[38], v[39], v[0]], valid: CH_ALL, _pad: 0,
        };
        if s.validate(&Ranges::default()).is_ok() {
            prop_assert!(s.cable_len.iter().all(|&l| l > 0.0 && l.is_finite()));
        }
    }

    /// The order tracker never panics and never accepts a repeat within an epoch.
    #[test]
    fn seq_tracker(hs in proptest::collection::vec(header(), 1..50), now in any::<u64>(), age in any::<u64>()) {
        let mut t = SeqTracker::default();
        let mut last: Option<(u32, u64)> = None;
        for h in &hs {
            if t.check(h, now, age).is_ok() {
                if let Some((e, s)) = last {
                    prop_assert!(h.epoch != e || h.seq > s);
                }
                last = Some((h.epoch, h.seq));
            }
        }
    }
}
