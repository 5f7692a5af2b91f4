//! Forward kinematics: the attitude from four measured cable lengths, by
//! Gauss-Newton from the last estimate.

use nalgebra::{Matrix3, Matrix4x3, Vector3, Vector4};

use crate::geometry::Geometry;
use crate::rotation::{rotation, EulerTrig};

/// Options of the forward-kinematics solver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FkOptions {
    /// Maximum Gauss-Newton iterations.
    pub max_iterations: u32,
    /// Stop when the step is smaller than this (rad).
    pub step_tolerance: f64,
    /// A solution whose RMS length residual exceeds this is flagged poor (m).
    pub residual_tolerance: f64,
}

impl Default for FkOptions {
    fn default() -> Self {
        FkOptions {
            max_iterations: 12,
            step_tolerance: 1e-13,
            residual_tolerance: 1e-4,
        }
    }
}

/// The result of forward kinematics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FkResult {
    /// Attitude of {P} relative to {O} (rad).
    pub theta: Vector3<f64>,
    /// RMS residual of the cable lengths at `theta` (m).
    pub residual_rms: f64,
    /// Iterations used.
    pub iterations: u32,
    /// The step tolerance was reached and the residual is within tolerance.
    pub converged: bool,
    /// (AᵀA)⁻¹ at the solution, with A = ∂l/∂θ: times the length variance it
    /// is the attitude covariance of the solution (rad² per m²).
    pub sensitivity: Matrix3<f64>,
}

/// ∂l/∂θ at θ: −J R J_p⁻¹ (from l̇ = −J ω_o, ω_o = R ω_p, ω_p = J_p⁻¹ θ̇).
pub fn length_jacobian(geom: &Geometry, theta: &Vector3<f64>) -> (Vector4<f64>, Matrix4x3<f64>) {
    length_jacobian_of(geom, &EulerTrig::of(theta))
}

/// [`length_jacobian`] at the attitude whose sines and cosines are `t`.
fn length_jacobian_of(geom: &Geometry, t: &EulerTrig) -> (Vector4<f64>, Matrix4x3<f64>) {
    let r = t.rotation();
    let c = geom.cables(&r);
    let a = -(c.jacobian() * r * t.jp_inv());
    (c.lengths(), a)
}

/// The cable lengths at θ alone ([`length_jacobian`]'s first half, the
/// same numbers).
fn lengths_at(geom: &Geometry, theta: &Vector3<f64>) -> Vector4<f64> {
    geom.cables(&rotation(theta)).lengths()
}

/// The cable lengths and ∂l/∂θ at one attitude ([`length_jacobian`]),
/// kept: a check against the predicted lengths and the forward kinematics
/// started from the same attitude ([`forward_kinematics_from`]) evaluate
/// them once.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LengthJacobian {
    /// The attitude (rad).
    pub theta: Vector3<f64>,
    /// The cable lengths there (m).
    pub len: Vector4<f64>,
    /// ∂l/∂θ there (m/rad).
    pub a: Matrix4x3<f64>,
}

impl LengthJacobian {
    /// [`length_jacobian`] at `theta`.
    pub fn at(geom: &Geometry, theta: &Vector3<f64>) -> Self {
        Self::at_trig(geom, theta, &EulerTrig::of(theta))
    }

    /// [`Self::at`] with the sines and cosines of `theta` already taken
    /// (`trig`, [`EulerTrig::of`]`(theta)`: a filter keeps them with its
    /// estimate).
    pub fn at_trig(geom: &Geometry, theta: &Vector3<f64>, trig: &EulerTrig) -> Self {
        let (len, a) = length_jacobian_of(geom, trig);
        LengthJacobian {
            theta: *theta,
            len,
            a,
        }
    }
}

/// Solve for θ with `|l_i(θ)| = lengths_i`, starting from `theta0`.
/// Never panics; a non-finite input yields `converged == false`.
pub fn forward_kinematics(
    geom: &Geometry,
    lengths: &[f64; 4],
    theta0: &Vector3<f64>,
    opts: &FkOptions,
) -> FkResult {
    forward_kinematics_of(geom, lengths, [true; 4], theta0, opts)
}

/// [`forward_kinematics`] from the cables `used` alone (the others' lengths
/// are ignored): three cables still determine the three angles, without
/// the fourth's redundancy (the residual of three is ~0 at the solution).
/// Fewer than three never converge.
pub fn forward_kinematics_of(
    geom: &Geometry,
    lengths: &[f64; 4],
    used: [bool; 4],
    theta0: &Vector3<f64>,
    opts: &FkOptions,
) -> FkResult {
    let theta0 = if theta0.iter().all(|x| x.is_finite()) {
        *theta0
    } else {
        Vector3::zeros()
    };
    forward_kinematics_from(
        geom,
        lengths,
        used,
        &LengthJacobian::at(geom, &theta0),
        opts,
    )
}

/// [`forward_kinematics_of`] started from `start.theta`, with the lengths
/// and ∂l/∂θ there already evaluated (`start`, from
/// [`LengthJacobian::at`]): the same iterations, one evaluation fewer.
pub fn forward_kinematics_from(
    geom: &Geometry,
    lengths: &[f64; 4],
    used: [bool; 4],
    start: &LengthJacobian,
    opts: &FkOptions,
) -> FkResult {
    if !start.theta.iter().all(|x| x.is_finite()) {
        return forward_kinematics_of(geom, lengths, used, &Vector3::zeros(), opts);
    }
    let n_used = used.iter().filter(|u| **u).count();
    let mask = Vector4::from(used.map(|u| if u { 1.0 } else { 0.0 }));
    let target = Vector4::from(*lengths).component_mul(&mask);
    let mut theta = start.theta;
    let (mut len, mut a) = (start.len, start.a);
    let mut iterations = 0;
    let mut step_ok = false;
    let mut sensitivity = Matrix3::zeros();
    let mut residual = Vector4::repeat(f64::NAN);
    while iterations < opts.max_iterations {
        iterations += 1;
        residual = len.component_mul(&mask) - target;
        for (i, u) in used.iter().enumerate() {
            if !u {
                a.row_mut(i).fill(0.0);
            }
        }
        let ata = a.transpose() * a;
        let Some(inv) = ata.try_inverse() else { break };
        sensitivity = inv;
        let step = -(inv * (a.transpose() * residual));
        if !step.iter().all(|x| x.is_finite()) {
            break;
        }
        // Keep each step inside a trust region of 0.2 rad: the workspace is
        // a few tens of degrees and a wild step would leave it.
        let n = step.norm();
        let step = if n > 0.2 { step * (0.2 / n) } else { step };
        theta += step;
        if n < opts.step_tolerance {
            step_ok = true;
            break;
        }
        // Quadratic convergence: once the step is this small the next one is
        // below rounding, so take the residual at the new point and stop.
        if n < 1e-9 {
            residual = lengths_at(geom, &theta).component_mul(&mask) - target;
            step_ok = true;
            break;
        }
        (len, a) = length_jacobian(geom, &theta);
    }
    let residual_rms = (residual.norm_squared() / n_used.max(1) as f64).sqrt();
    let converged = n_used >= 3
        && step_ok
        && residual_rms.is_finite()
        && residual_rms <= opts.residual_tolerance;
    FkResult {
        theta,
        residual_rms,
        iterations,
        converged,
        sensitivity,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::PlatformParams;

    /// Any three cables find the attitude; the fourth's length is then
    /// ignored, however wrong; two cables never converge.
    #[test]
    fn three_cables_determine_the_attitude() {
        let g = Geometry::new(&PlatformParams::default());
        let truth = Vector3::new(0.1, -0.05, 0.2);
        let mut len = g.cables(&rotation(&truth)).len;
        let all = forward_kinematics(&g, &len, &Vector3::zeros(), &FkOptions::default());
        for out in 0..4 {
            len[out] += 0.01;
            let mut used = [true; 4];
            used[out] = false;
            let fk =
                forward_kinematics_of(&g, &len, used, &Vector3::zeros(), &FkOptions::default());
            assert!(fk.converged, "without cable {out}: {fk:?}");
            assert!((fk.theta - truth).amax() < 1e-9, "without cable {out}");
            // less redundancy: the solution is less certain
            assert!(fk.sensitivity.trace() > all.sensitivity.trace());
            len[out] -= 0.01;
        }
        let fk = forward_kinematics_of(
            &g,
            &len,
            [true, true, false, false],
            &Vector3::zeros(),
            &FkOptions::default(),
        );
        assert!(!fk.converged);
    }
    use approx::assert_relative_eq;
    use proptest::prelude::*;
    use proptest::test_runner::TestCaseError;
    use std::cell::Cell;

    proptest! {
        /// Recovers random attitudes of the workspace from a nearby start.
        #[test]
        fn recovers_random_attitudes(a in -0.3f64..0.3, b in -0.3f64..0.3, c in -0.3f64..0.3,
                                     da in -0.05f64..0.05, db in -0.05f64..0.05, dc in -0.05f64..0.05) {
            let g = Geometry::new(&PlatformParams::default());
            let truth = Vector3::new(a, b, c);
            let len = g.cables(&rotation(&truth)).len;
            let start = truth + Vector3::new(da, db, dc);
            let fk = forward_kinematics(&g, &len, &start, &FkOptions::default());
            prop_assert!(fk.converged, "{fk:?}");
            assert_relative_eq!(fk.theta, truth, epsilon = 1e-10);
            prop_assert!(fk.iterations <= 8);
        }

        /// From home, too (the cold start of an estimator).
        #[test]
        fn recovers_from_home(a in -0.2f64..0.2, b in -0.2f64..0.2, c in -0.2f64..0.2) {
            let g = Geometry::new(&PlatformParams::default());
            let truth = Vector3::new(a, b, c);
            let len = g.cables(&rotation(&truth)).len;
            let fk = forward_kinematics(&g, &len, &Vector3::zeros(), &FkOptions::default());
            prop_assert!(fk.converged, "{fk:?}");
            assert_relative_eq!(fk.theta, truth, epsilon = 1e-10);
        }

        /// Started from lengths already evaluated at the start, the solver
        /// gives exactly what it gives from the start alone, with any
        /// cable left out (and with all four).
        #[test]
        fn from_an_evaluated_start_is_the_same_solution(
            a in -0.3f64..0.3, b in -0.3f64..0.3, c in -0.3f64..0.3,
            da in -0.05f64..0.05, db in -0.05f64..0.05, dc in -0.05f64..0.05,
            noise in -1e-4f64..1e-4, out in 0usize..5, max_iterations in 0u32..6,
        ) {
            let g = Geometry::new(&PlatformParams::default());
            let mut len = g.cables(&rotation(&Vector3::new(a, b, c))).len;
            len[0] += noise;
            let start = Vector3::new(a + da, b + db, c + dc);
            let used = [0, 1, 2, 3].map(|i| i != out);
            let opts = FkOptions { max_iterations, ..FkOptions::default() };
            let plain = forward_kinematics_of(&g, &len, used, &start, &opts);
            let from = forward_kinematics_from(&g, &len, used, &LengthJacobian::at(&g, &start), &opts);
            // (as printed: the same numbers to the bit, NaN the residual
            // of no iteration in both)
            prop_assert_eq!(format!("{plain:?}"), format!("{from:?}"));
        }
    }

    /// What the garbage test feeds the solver, and what it must answer.
    #[derive(Debug, Clone, Copy, PartialEq)]
    enum Case {
        /// The lengths of an attitude of the workspace: converged.
        Valid,
        /// Those lengths with at most 10 µm of error on each: converged.
        NearValid,
        /// One cable 2-50 mm off, or every cable 1-50 mm off together (no
        /// attitude has those lengths): flagged.
        Off,
        /// One length non-finite, negative, zero or huge: flagged.
        Absurd,
        /// Four arbitrary f64: flagged or consistent, never a panic.
        Any,
    }

    fn lengths_at(a: f64, b: f64, c: f64) -> [f64; 4] {
        Geometry::new(&PlatformParams::default())
            .cables(&rotation(&Vector3::new(a, b, c)))
            .len
    }

    fn garbage() -> impl Strategy<Value = ([f64; 4], Case)> {
        let attitude =
            (-0.2f64..0.2, -0.2f64..0.2, -0.2f64..0.2).prop_map(|(a, b, c)| lengths_at(a, b, c));
        let sign = prop_oneof![Just(1.0), Just(-1.0)];
        let absurd = prop_oneof![
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(f64::NEG_INFINITY),
            Just(0.0),
            Just(f64::MAX),
            Just(f64::MIN_POSITIVE),
            -1e3f64..-1e-3,
            1e3f64..1e300,
        ];
        prop_oneof![
            attitude.clone().prop_map(|l| (l, Case::Valid)),
            (attitude.clone(), proptest::array::uniform4(-1e-5f64..1e-5))
                .prop_map(|(l, d)| (core::array::from_fn(|i| l[i] + d[i]), Case::NearValid)),
            (attitude.clone(), 0..4usize, 2e-3f64..5e-2, sign.clone()).prop_map(
                |(mut l, i, d, s)| {
                    l[i] += s * d;
                    (l, Case::Off)
                }
            ),
            (attitude.clone(), 1e-3f64..5e-2, sign)
                .prop_map(|(l, d, s)| { (l.map(|x| x + s * d), Case::Off) }),
            (attitude, 0..4usize, absurd).prop_map(|(mut l, i, x)| {
                l[i] = x;
                (l, Case::Absurd)
            }),
            proptest::array::uniform4(proptest::num::f64::ANY).prop_map(|l| (l, Case::Any)),
        ]
    }

    /// Checks one answer; returns whether it converged.
    fn check_flag(l: &[f64; 4], case: Case) -> Result<bool, TestCaseError> {
        let g = Geometry::new(&PlatformParams::default());
        let fk = forward_kinematics(&g, l, &Vector3::zeros(), &FkOptions::default());
        if fk.converged {
            // converged means an attitude whose lengths are these: within
            // the residual tolerance (1e-4 m RMS, so 2e-4 m on any cable)
            prop_assert!(fk.theta.iter().all(|x| x.is_finite()), "{l:?}: {fk:?}");
            let consistent = g.cables(&rotation(&fk.theta)).len;
            for i in 0..4 {
                prop_assert!(
                    (consistent[i] - l[i]).abs() <= 2e-4,
                    "{case:?} {l:?}: converged to {consistent:?}"
                );
            }
        }
        match case {
            Case::Valid | Case::NearValid => {
                prop_assert!(fk.converged, "{case:?} {l:?} not converged: {fk:?}")
            }
            Case::Off | Case::Absurd => {
                prop_assert!(!fk.converged, "{case:?} {l:?} converged: {fk:?}")
            }
            Case::Any => {}
        }
        Ok(fk.converged)
    }

    /// Garbage in: no panic, flagged; what converges is consistent. The
    /// generator covers both answers (valid and near-valid lengths, lengths
    /// slightly off, absurd ones, arbitrary bits), and the test counts that
    /// both branches ran often.
    #[test]
    fn garbage_is_flagged() {
        use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
        let config = Config {
            cases: 512,
            failure_persistence: None,
            ..Config::default()
        };
        let mut runner =
            TestRunner::new_with_rng(config, TestRng::deterministic_rng(RngAlgorithm::ChaCha));
        let (converged, flagged) = (Cell::new(0u32), Cell::new(0u32));
        runner
            .run(&garbage(), |(l, case)| {
                let c = if check_flag(&l, case)? {
                    &converged
                } else {
                    &flagged
                };
                c.set(c.get() + 1);
                Ok(())
            })
            .unwrap();
        let (c, f) = (converged.get(), flagged.get());
        assert!(c >= 100 && f >= 200, "{c} converged, {f} flagged of 512");
    }

    /// A fixed list of near-valid and invalid lengths, each with its flag.
    #[test]
    fn near_valid_and_invalid_lengths_are_told_apart() {
        let home = lengths_at(0.0, 0.0, 0.0);
        let tilted = lengths_at(0.15, -0.1, 0.05);
        let with = |base: [f64; 4], i: usize, x: f64| {
            let mut l = base;
            l[i] = x;
            l
        };
        let add =
            |base: [f64; 4], d: [f64; 4]| -> [f64; 4] { core::array::from_fn(|i| base[i] + d[i]) };
        let cases: Vec<([f64; 4], bool)> = vec![
            (home, true),
            (tilted, true),
            (add(home, [5e-6, -5e-6, 5e-6, -5e-6]), true),
            (add(tilted, [1e-5, 0.0, -1e-5, 0.0]), true),
            (add(home, [5e-3, 0.0, 0.0, 0.0]), false),
            (add(tilted, [0.0, 0.0, -3e-3, 0.0]), false),
            (add(home, [1e-2; 4]), false),
            (add(tilted, [-1e-2; 4]), false),
            (with(home, 0, f64::NAN), false),
            (with(tilted, 1, f64::INFINITY), false),
            (with(home, 2, f64::NEG_INFINITY), false),
            (with(tilted, 3, -home[3]), false),
            (with(home, 0, 0.0), false),
            (with(tilted, 1, 1e6), false),
            (with(home, 2, f64::MAX), false),
            ([f64::NAN; 4], false),
            ([0.1, 0.9, 0.1, 0.9], false),
            ([-1.0; 4], false),
            ([1e300; 4], false),
        ];
        for (l, valid) in cases {
            let case = if valid { Case::NearValid } else { Case::Off };
            check_flag(&l, case).unwrap_or_else(|e| panic!("{e}"));
        }
    }

    #[test]
    fn impossible_lengths_are_not_converged() {
        let g = Geometry::new(&PlatformParams::default());
        let fk = forward_kinematics(
            &g,
            &[0.1, 0.9, 0.1, 0.9],
            &Vector3::zeros(),
            &FkOptions::default(),
        );
        assert!(!fk.converged);
        let fk = forward_kinematics(&g, &[f64::NAN; 4], &Vector3::zeros(), &FkOptions::default());
        assert!(!fk.converged);
    }
}
