//! Forward kinematics: the attitude from four measured cable lengths, by
//! Gauss-Newton from the last estimate.

use nalgebra::{Matrix3, Matrix4x3, Vector3, Vector4};

use crate::geometry::Geometry;
use crate::rotation::{jp_inv, rotation};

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
    let r = rotation(theta);
    let c = geom.cables(&r);
    let a = -(c.jacobian() * r * jp_inv(theta));
    (c.lengths(), a)
}

/// Solve for θ with `|l_i(θ)| = lengths_i`, starting from `theta0`.
/// Never panics; a non-finite input yields `converged == false`.
pub fn forward_kinematics(
    geom: &Geometry,
    lengths: &[f64; 4],
    theta0: &Vector3<f64>,
    opts: &FkOptions,
) -> FkResult {
    let target = Vector4::from(*lengths);
    let mut theta = if theta0.iter().all(|x| x.is_finite()) {
        *theta0
    } else {
        Vector3::zeros()
    };
    let mut iterations = 0;
    let mut step_ok = false;
    let mut sensitivity = Matrix3::zeros();
    let mut residual = Vector4::repeat(f64::NAN);
    while iterations < opts.max_iterations {
        iterations += 1;
        let (len, a) = length_jacobian(geom, &theta);
        residual = len - target;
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
            let (len, _) = length_jacobian(geom, &theta);
            residual = len - target;
            step_ok = true;
            break;
        }
    }
    let residual_rms = (residual.norm_squared() / 4.0).sqrt();
    let converged = step_ok && residual_rms.is_finite() && residual_rms <= opts.residual_tolerance;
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
    use approx::assert_relative_eq;
    use proptest::prelude::*;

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

        /// Garbage in: no panic, flagged.
        #[test]
        fn garbage_is_flagged(l in proptest::array::uniform4(proptest::num::f64::ANY)) {
            let g = Geometry::new(&PlatformParams::default());
            let fk = forward_kinematics(&g, &l, &Vector3::zeros(), &FkOptions::default());
            let consistent = g.cables(&rotation(&fk.theta)).len;
            if fk.converged {
                for i in 0..4 { prop_assert!((consistent[i] - l[i]).abs() < 1e-3); }
            }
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
