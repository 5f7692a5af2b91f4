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
        let s = TorqueCmd { header: h, torque_p: a, theta: b, theta_d: c, omega_d: a, s1: b, s2: c, controller: 1, _pad: 0 };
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
            gyro_bias_o: a3(25), accel_bias_diff_p: a3(28), theta_o_var: a3(34),
            fk_residual_m: v[24], fk_iterations: 3, sensor_faults: 0, sensor_fault_count: 0,
            heading_aided: 0,
        };
        if e.validate(&Ranges::default()).is_ok() {
            prop_assert!(e.theta.iter().chain(&e.omega_p).chain(&e.alpha_o).all(|x| x.is_finite()));
            prop_assert!(e.gyro_bias_o.iter().chain(&e.accel_bias_diff_p).chain(&e.theta_o_var).all(|x| x.is_finite()));
        }
        let s = SenseSample {
            header: h, gyro_p: a3(25), accel_p: a3(28), gyro_o: a3(31), accel_o: a3(34),
            cable_len: [v[37], v[38], v[39], v[0]], valid: CH_ALL, _pad: 0,
        };
        if s.validate(&Ranges::default()).is_ok() {
            prop_assert!(s.cable_len.iter().all(|&l| l > 0.0 && l.is_finite()));
        }
    }

    /// The order tracker never panics; within an epoch it accepts a
    /// sequence number that does not increase only as a resynchronisation;
    /// it never switches epoch while the current one is live. (Few epochs,
    /// small sequence numbers and origins near `now`, so that every branch
    /// is taken; the arbitrary headers above cover the rest.)
    #[test]
    fn seq_tracker(
        steps in proptest::collection::vec((0u32..3, 0u64..20, 0u64..12_000_000, 0u64..8_000_000), 1..60),
        start in 20_000_000u64..u64::MAX / 2,
        age in prop_oneof![Just(0u64), 1u64..10_000_000],
    ) {
        let mut t = SeqTracker::default();
        let mut last: Option<(u32, u64, u64)> = None;
        let mut now = start;
        for &(epoch, seq, back, dt) in &steps {
            now += dt;
            let origin_ns = now - back;
            let h = Header { seq, cycle: seq, origin_ns, stamp_ns: origin_ns, epoch, flags: 0 };
            let resyncs = t.resyncs;
            if t.check(&h, now, age).is_ok() {
                prop_assert!(age == 0 || back <= age);
                if let Some((e, s, at)) = last {
                    prop_assert!(h.epoch != e || h.seq > s || t.resyncs == resyncs + 1);
                    prop_assert!(h.epoch == e || origin_ns.saturating_sub(at) >= EPOCH_TAKEOVER_NS);
                }
                last = Some((h.epoch, h.seq, origin_ns));
            }
        }
    }
}
