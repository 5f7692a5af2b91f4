use super::*;
use approx::assert_relative_eq;
use proptest::prelude::*;
use shared_types::{Header, FLAG_STUCK};

const T_MIN: f64 = 10.0;
const T_MAX: f64 = 200.0;

fn stage(method: Method) -> AllocatorStage {
    AllocatorStage::new(&AllocatorConfig { method }, &PlatformParams::default(), 7).unwrap()
}

fn jac(theta: &Vector3<f64>) -> (Matrix3<f64>, Matrix4x3<f64>) {
    let r = rotation(theta);
    let j = Geometry::new(&PlatformParams::default())
        .cables(&r)
        .jacobian();
    (r, j)
}

fn cmd(theta: Vector3<f64>, torque_p: Vector3<f64>) -> TorqueCmd {
    TorqueCmd {
        header: Header {
            seq: 3,
            cycle: 11,
            origin_ns: 1000,
            stamp_ns: 1100,
            epoch: 2,
            flags: 0,
        },
        torque_p: a3(&torque_p),
        theta: a3(&theta),
        ..Default::default()
    }
}

fn in_bounds(t: &[f64; 4]) -> bool {
    t.iter()
        .all(|&x| x.is_finite() && (T_MIN..=T_MAX).contains(&x))
}

/// The largest bound violation of `t` (0 when feasible).
fn violation(t: &Vector4<f64>) -> f64 {
    t.iter()
        .map(|&x| (T_MIN - x).max(x - T_MAX).max(0.0))
        .fold(0.0, f64::max)
}

fn attitude() -> impl Strategy<Value = Vector3<f64>> {
    let a = 20f64.to_radians();
    (-a..a, -a..a, -a..a).prop_map(|(x, y, z)| Vector3::new(x, y, z))
}

fn feasible_tensions() -> impl Strategy<Value = Vector4<f64>> {
    let r = (T_MIN + 1.0)..(T_MAX - 1.0);
    (r.clone(), r.clone(), r.clone(), r).prop_map(|(a, b, c, d)| Vector4::new(a, b, c, d))
}

fn any3() -> impl Strategy<Value = [f64; 3]> {
    proptest::array::uniform3(proptest::num::f64::ANY)
}

#[test]
fn config_defaults_and_serde() {
    assert_eq!(AllocatorConfig::default().method, Method::NullSpace);
    let c: AllocatorConfig = toml::from_str("method = \"eq52\"").unwrap();
    assert_eq!(c.method, Method::Eq52);
    let c: AllocatorConfig = toml::from_str("method = \"null-space\"").unwrap();
    assert_eq!(c.method, Method::NullSpace);
    let c: AllocatorConfig = toml::from_str("").unwrap();
    assert_eq!(c, AllocatorConfig::default());
    assert!(toml::from_str::<AllocatorConfig>("method = \"qp\"").is_err());
    assert!(toml::from_str::<AllocatorConfig>("methd = \"eq52\"").is_err());
    let back = toml::to_string(&AllocatorConfig {
        method: Method::Eq52,
    })
    .unwrap();
    assert!(back.contains("\"eq52\""), "{back}");
}

#[test]
fn bad_platform_params_are_refused_with_their_key() {
    let p = PlatformParams {
        tension_max_n: 5.0,
        ..Default::default()
    };
    let e = AllocatorStage::new(&AllocatorConfig::default(), &p, 0).unwrap_err();
    let ConfigError::Param(pe) = e;
    assert_eq!(pe.key, "platform.tension_max_n");
    // anchors that are not force-closed: every platform anchor at the joint
    let p = PlatformParams {
        platform_anchors_p_m: [[0.0; 3]; 4],
        ..Default::default()
    };
    let ConfigError::Param(pe) =
        AllocatorStage::new(&AllocatorConfig::default(), &p, 0).unwrap_err();
    assert_eq!(pe.key, "platform.platform_anchors_p_m");
}

#[test]
fn zero_torque_at_home_is_the_pretension() {
    let s = stage(Method::NullSpace);
    let (_, j) = jac(&Vector3::zeros());
    let a = s.allocate(&j, &Vector3::zeros());
    assert_relative_eq!(a.tension, Vector4::repeat(105.0), epsilon = 1e-9);
    assert_eq!(a.lambda, 0.0);
    assert!(!a.saturated);
}

/// The frame convention: the controller's torque is in {P}, the cable
/// torque Jᵀ T is in {O}. With a rotated platform the two differ, and the
/// output's torque_p must be the requested one.
#[test]
fn torque_frames_are_consistent() {
    let mut s = stage(Method::NullSpace);
    let theta = Vector3::new(0.0, 0.0, 15f64.to_radians());
    let (r, j) = jac(&theta);
    let want_p = Vector3::new(2.0, 0.0, 0.0);
    let out = s.step(&cmd(theta, want_p), 5);
    let t = Vector4::from(out.tension);
    assert_relative_eq!(r.transpose() * (j.transpose() * t), want_p, epsilon = 1e-9);
    assert_relative_eq!(v3(out.torque_p), want_p, epsilon = 1e-9);
    // and it is not the same as reading the torque in {O}
    assert!((j.transpose() * t - want_p).norm() > 0.1);
}

#[test]
fn eq52_infeasible_but_null_space_feasible() {
    // At home n ∝ [1,1,1,1]: T_true = [11, 11, 11, 199] has mean below T_s,
    // so Eq. 52 (the minimum-norm correction from T_s) lifts it by 47 N and
    // cable 4 exceeds T_max; the null-space method recovers a feasible set.
    let (_, j) = jac(&Vector3::zeros());
    let t_true = Vector4::new(11.0, 11.0, 11.0, 199.0);
    let tau = j.transpose() * t_true;

    let ns = stage(Method::NullSpace);
    let t52 = ns.eq52(&j, &tau).unwrap();
    assert!(t52[3] > T_MAX, "{t52:?}");
    let a = ns.allocate(&j, &tau);
    assert!(!a.saturated);
    assert!(a.lambda < 0.0);
    assert!(in_bounds(&a.tension.into()));
    assert_relative_eq!(j.transpose() * a.tension, tau, epsilon = 1e-9);

    let e = stage(Method::Eq52);
    let a = e.allocate(&j, &tau);
    assert!(a.saturated);
    assert_eq!(a.lambda, 0.0);
    assert_eq!(a.tension[3], T_MAX);
    assert!(in_bounds(&a.tension.into()));
}

#[test]
fn infeasible_demand_is_flagged_bounded_and_counted() {
    let mut s = stage(Method::NullSpace);
    let theta = Vector3::new(0.05, -0.1, 0.02);
    let out = s.step(&cmd(theta, Vector3::new(150.0, -80.0, 120.0)), 9);
    assert_ne!(out.header.flags & FLAG_TENSION_SATURATED, 0);
    assert_eq!(out.header.flags & FLAG_DEGRADED, 0);
    assert!(in_bounds(&out.tension));
    assert!(out.lambda.is_finite() && out.torque_p.iter().all(|x| x.is_finite()));
    assert_eq!(s.saturated_count(), 1);
    assert_eq!(s.rejected_count(), 0);
    // a feasible one afterwards is not flagged and not counted
    let out = s.step(&cmd(theta, Vector3::new(1.0, 0.0, 0.0)), 10);
    assert_eq!(out.header.flags & FLAG_TENSION_SATURATED, 0);
    assert_eq!(s.saturated_count(), 1);
}

#[test]
fn eq52_method_reproduces_the_formula() {
    let s = stage(Method::Eq52);
    let theta = Vector3::new(0.1, -0.05, 0.2);
    let (_, j) = jac(&theta);
    let tau = Vector3::new(1.5, -0.7, 2.0);
    // independent: T_s + pinv(Jᵀ) (τ − Jᵀ T_s), via the SVD
    let ts = Vector4::repeat(0.5 * (T_MIN + T_MAX));
    let pinv = j.transpose().pseudo_inverse(1e-12).unwrap();
    let expect = ts + pinv * (tau - j.transpose() * ts);
    let a = s.allocate(&j, &tau);
    assert!(!a.saturated);
    assert_eq!(a.lambda, 0.0);
    assert_relative_eq!(a.tension, expect, epsilon = 1e-9);
    assert_relative_eq!(j.transpose() * a.tension, tau, epsilon = 1e-9);
    // Eq. 52 is the minimum-norm correction: orthogonal to the null vector
    assert!(((a.tension - ts).dot(&null_vector(&j))).abs() < 1e-9);
}

#[test]
fn invalid_input_holds_the_last_good_command_degraded() {
    let mut s = stage(Method::NullSpace);
    let theta = Vector3::new(0.1, 0.0, 0.0);

    // nothing good yet: the pre-tension
    let mut bad = cmd(theta, Vector3::new(f64::NAN, 0.0, 0.0));
    let out = s.step(&bad, 1);
    assert_eq!(out.tension, [105.0; 4]);
    assert_ne!(out.header.flags & FLAG_DEGRADED, 0);
    assert_eq!(s.rejected_count(), 1);

    let good = s.step(&cmd(theta, Vector3::new(3.0, 1.0, -2.0)), 2);
    assert_eq!(
        good.header.flags & (FLAG_DEGRADED | FLAG_TENSION_SATURATED),
        0
    );

    // each kind of bad input: held, degraded, counted
    let mut cases = Vec::new();
    cases.push(bad);
    bad = cmd(theta, Vector3::new(500.0, 0.0, 0.0)); // out of range
    cases.push(bad);
    bad = cmd(Vector3::new(2.0, 0.0, 0.0), Vector3::new(1.0, 0.0, 0.0)); // attitude > 80°
    cases.push(bad);
    bad = cmd(theta, Vector3::new(1.0, 0.0, 0.0));
    bad.omega_d[1] = f64::INFINITY; // non-finite in a field the allocator does not use
    cases.push(bad);
    // FLAG_DEGRADED is the one fatal flag: a channel-level flag such as
    // FLAG_NON_FINITE travels downstream for information only.
    bad = cmd(theta, Vector3::new(1.0, 0.0, 0.0));
    bad.header.flags = FLAG_DEGRADED;
    cases.push(bad);
    for (k, c) in cases.iter().enumerate() {
        let out = s.step(c, 3 + k as u64);
        assert_eq!(out.tension, good.tension, "case {k}");
        assert_eq!(out.torque_p, good.torque_p, "case {k}");
        assert_eq!(out.lambda, good.lambda, "case {k}");
        assert_ne!(out.header.flags & FLAG_DEGRADED, 0, "case {k}");
    }
    assert_eq!(s.rejected_count(), 1 + cases.len() as u64);
    assert_eq!(s.saturated_count(), 0);

    // a non-fatal upstream flag is carried, not rejected
    let mut ok = cmd(theta, Vector3::new(1.0, 0.0, 0.0));
    ok.header.flags = FLAG_STUCK;
    let out = s.step(&ok, 100);
    assert_eq!(out.header.flags, FLAG_STUCK);
}

#[test]
fn header_is_derived_with_own_seq_and_epoch() {
    let mut s = stage(Method::NullSpace);
    for k in 0..3u64 {
        let out = s.step(&cmd(Vector3::zeros(), Vector3::zeros()), 5000 + k);
        assert_eq!(out.header.seq, k);
        assert_eq!(out.header.epoch, 7);
        assert_eq!(out.header.stamp_ns, 5000 + k);
        assert_eq!(out.header.cycle, 11);
        assert_eq!(out.header.origin_ns, 1000);
    }
    // rejected inputs still produce an output with the next seq
    let out = s.step(
        &cmd(Vector3::zeros(), Vector3::new(f64::NAN, 0.0, 0.0)),
        6000,
    );
    assert_eq!(out.header.seq, 3);
    assert_eq!(s.next_seq(), 4);
}

proptest! {
    /// Random attitude within ±20°, a demand known to be feasible: it is met
    /// exactly within the bounds, without saturation, by both the pure
    /// function and the stage.
    #[test]
    fn feasible_demands_are_met(theta in attitude(), t_true in feasible_tensions()) {
        let (r, j) = jac(&theta);
        let tau_o = j.transpose() * t_true;
        let s = stage(Method::NullSpace);
        let a = s.allocate(&j, &tau_o);
        prop_assert!(!a.saturated);
        prop_assert!(in_bounds(&a.tension.into()), "{:?}", a.tension);
        let err = (j.transpose() * a.tension - tau_o).norm();
        prop_assert!(err <= 1e-9 * tau_o.norm().max(1.0), "torque error {err}");

        let mut s = stage(Method::NullSpace);
        let torque_p = r.transpose() * tau_o;
        let out = s.step(&cmd(theta, torque_p), 1);
        prop_assert_eq!(out.header.flags, 0);
        prop_assert!(in_bounds(&out.tension));
        let t = Vector4::from(out.tension);
        let err_p = (r.transpose() * (j.transpose() * t) - torque_p).norm();
        prop_assert!(err_p <= 1e-9 * torque_p.norm().max(1.0), "torque error {err_p}");
        prop_assert!((v3(out.torque_p) - torque_p).norm() <= 1e-9 * torque_p.norm().max(1.0));
        prop_assert_eq!(s.saturated_count(), 0);
    }

    /// When Eq. 52 already lies within the bounds the null-space method is Eq. 52.
    #[test]
    fn lambda_is_zero_when_eq52_is_feasible(theta in attitude(), t_true in feasible_tensions()) {
        let (_, j) = jac(&theta);
        let tau_o = j.transpose() * t_true;
        let s = stage(Method::NullSpace);
        let t52 = s.eq52(&j, &tau_o).unwrap();
        let a = s.allocate(&j, &tau_o);
        if violation(&t52) == 0.0 {
            prop_assert_eq!(a.lambda, 0.0);
            prop_assert_eq!(a.tension, t52);
        } else {
            // otherwise λ is the smallest correction: any smaller |λ| is infeasible
            prop_assert!(a.lambda != 0.0);
            let smaller = t52 + null_vector(&j) * (a.lambda * (1.0 - 1e-6));
            prop_assert!(violation(&smaller) > 0.0);
        }
    }

    /// Infeasible demands: flagged, within bounds, and the λ minimises the
    /// largest violation (checked against a fine grid search).
    #[test]
    fn infeasible_demands_minimise_the_violation(
        theta in attitude(),
        tau in (-150.0f64..150.0, -150.0f64..150.0, -150.0f64..150.0),
    ) {
        let (_, j) = jac(&theta);
        let tau_o = Vector3::new(tau.0, tau.1, tau.2);
        let s = stage(Method::NullSpace);
        let a = s.allocate(&j, &tau_o);
        prop_assert!(in_bounds(&a.tension.into()));
        let t52 = s.eq52(&j, &tau_o).unwrap();
        let n = null_vector(&j);
        let best = violation(&(t52 + n * a.lambda));
        if a.saturated {
            prop_assert!(best > 0.0);
        } else {
            prop_assert!(best < 1e-9);
            let err = (j.transpose() * a.tension - tau_o).norm();
            prop_assert!(err <= 1e-9 * tau_o.norm().max(1.0));
        }
        let span = 4.0 * (t52.amax() + T_MAX);
        for k in 0..=2000 {
            let l = -span + 2.0 * span * k as f64 / 2000.0;
            let v = violation(&(t52 + n * l));
            prop_assert!(best <= v + 1e-9 * (1.0 + v), "λ={} gives {} < {} at λ={}", l, v, best, a.lambda);
        }
    }

    /// Garbage in every field: never a panic, always a finite command within bounds.
    #[test]
    fn garbage_never_panics(
        torque_p in any3(), theta in any3(), theta_d in any3(), omega_d in any3(),
        flags in any::<u32>(), seq in any::<u64>(), now in any::<u64>(),
        method in prop_oneof![Just(Method::NullSpace), Just(Method::Eq52)],
    ) {
        let mut s = stage(method);
        let c = TorqueCmd {
            header: Header { seq, cycle: seq, origin_ns: now, stamp_ns: seq, epoch: flags, flags },
            torque_p, theta, theta_d, omega_d, s1: theta_d, s2: omega_d, controller: flags, _pad: 0,
        };
        for k in 0..2 {
            let out = s.step(&c, now.wrapping_add(k));
            prop_assert!(in_bounds(&out.tension), "{:?}", out.tension);
            prop_assert!(out.torque_p.iter().all(|x| x.is_finite()));
            prop_assert!(out.lambda.is_finite());
        }
        // the pure function too, on garbage Jacobians and torques
        let j = Matrix4x3::from_iterator(theta.iter().chain(&torque_p).chain(&theta_d).chain(&omega_d).copied());
        let a = s.allocate(&j, &v3(torque_p));
        prop_assert!(in_bounds(&a.tension.into()));
        prop_assert!(a.lambda.is_finite());
    }

    /// Any finite command the validator lets through (up to 80°, ±200 N·m)
    /// gives a finite command within bounds.
    #[test]
    fn extreme_valid_inputs_stay_bounded(
        theta in proptest::array::uniform3(-1.39f64..1.39),
        torque_p in proptest::array::uniform3(-200.0f64..200.0),
        method in prop_oneof![Just(Method::NullSpace), Just(Method::Eq52)],
    ) {
        let mut s = stage(method);
        let out = s.step(&cmd(v3(theta), v3(torque_p)), 1);
        prop_assert!(in_bounds(&out.tension));
        prop_assert!(out.torque_p.iter().all(|x| x.is_finite()));
        prop_assert!(out.lambda.is_finite());
    }
}
