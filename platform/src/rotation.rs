//! Z-Y-X Euler angles, rotation matrices and the Euler-rate map J_p.

use nalgebra::{Matrix3, Vector3};

/// The sines and cosines of θ = [α, β, γ], taken once for every matrix of
/// one attitude: each `sin_cos` is a call into the C library that the
/// compiler does not share between functions, and a filter's step builds
/// R, J_p, J_p⁻¹ and their derivatives at the same attitude. The matrices
/// are the same numbers as the free functions' ([`rotation`], [`jp`], ...).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EulerTrig {
    /// sin α.
    pub sa: f64,
    /// cos α.
    pub ca: f64,
    /// sin β.
    pub sb: f64,
    /// cos β.
    pub cb: f64,
    /// sin γ.
    pub sg: f64,
    /// cos γ.
    pub cg: f64,
}

impl EulerTrig {
    /// The sines and cosines of `theta`.
    #[inline]
    pub fn of(theta: &Vector3<f64>) -> Self {
        let (sa, ca) = theta.x.sin_cos();
        let (sb, cb) = theta.y.sin_cos();
        let (sg, cg) = theta.z.sin_cos();
        EulerTrig {
            sa,
            ca,
            sb,
            cb,
            sg,
            cg,
        }
    }

    /// `R = Rz(γ) Ry(β) Rx(α)` (Eq. 1, `docs/model.md` R1).
    #[inline]
    pub fn rotation(&self) -> Matrix3<f64> {
        let EulerTrig {
            sa,
            ca,
            sb,
            cb,
            sg,
            cg,
        } = *self;
        Matrix3::new(
            cg * cb,
            cg * sb * sa - sg * ca,
            cg * sb * ca + sg * sa,
            sg * cb,
            sg * sb * sa + cg * ca,
            sg * sb * ca - cg * sa,
            -sb,
            cb * sa,
            cb * ca,
        )
    }

    /// J_p: θ̇ = J_p(θ) ω_p, with ω_p the body rate in {P} (Eq. 6).
    #[inline]
    pub fn jp(&self) -> Matrix3<f64> {
        let (sa, ca, sb, cb) = (self.sa, self.ca, self.sb, self.cb);
        let tb = sb / cb;
        Matrix3::new(1.0, sa * tb, ca * tb, 0.0, ca, -sa, 0.0, sa / cb, ca / cb)
    }

    /// J_p⁻¹: ω_p = J_p⁻¹(θ) θ̇ (closed form, valid for all θ).
    #[inline]
    pub fn jp_inv(&self) -> Matrix3<f64> {
        let (sa, ca, sb, cb) = (self.sa, self.ca, self.sb, self.cb);
        Matrix3::new(1.0, 0.0, -sb, 0.0, ca, sa * cb, 0.0, -sa, ca * cb)
    }

    /// d/dt J_p⁻¹(θ) along θ̇.
    #[inline]
    pub fn jp_inv_dot(&self, theta_dot: &Vector3<f64>) -> Matrix3<f64> {
        let (sa, ca, sb, cb) = (self.sa, self.ca, self.sb, self.cb);
        let (ad, bd) = (theta_dot.x, theta_dot.y);
        Matrix3::new(
            0.0,
            0.0,
            -cb * bd,
            0.0,
            -sa * ad,
            ca * cb * ad - sa * sb * bd,
            0.0,
            -ca * ad,
            -sa * cb * ad - ca * sb * bd,
        )
    }
}

/// `R = Rz(γ) Ry(β) Rx(α)` for θ = [α, β, γ] (Eq. 1, `docs/model.md` R1).
pub fn rotation(theta: &Vector3<f64>) -> Matrix3<f64> {
    EulerTrig::of(theta).rotation()
}

/// The Z-Y-X Euler angles of a rotation matrix (β in [-π/2, π/2]).
pub fn euler_from_rotation(r: &Matrix3<f64>) -> Vector3<f64> {
    let sb = (-r[(2, 0)]).clamp(-1.0, 1.0);
    let beta = sb.asin();
    let alpha = r[(2, 1)].atan2(r[(2, 2)]);
    let gamma = r[(1, 0)].atan2(r[(0, 0)]);
    Vector3::new(alpha, beta, gamma)
}

/// J_p: θ̇ = J_p(θ) ω_p, with ω_p the body rate in {P} (Eq. 6).
pub fn jp(theta: &Vector3<f64>) -> Matrix3<f64> {
    EulerTrig::of(theta).jp()
}

/// J_p⁻¹: ω_p = J_p⁻¹(θ) θ̇ (closed form, valid for all θ).
pub fn jp_inv(theta: &Vector3<f64>) -> Matrix3<f64> {
    EulerTrig::of(theta).jp_inv()
}

/// d/dt J_p⁻¹(θ) along θ̇.
pub fn jp_inv_dot(theta: &Vector3<f64>, theta_dot: &Vector3<f64>) -> Matrix3<f64> {
    EulerTrig::of(theta).jp_inv_dot(theta_dot)
}

/// Body rate and body angular acceleration from Euler rates:
/// ω = J_p⁻¹ θ̇ and ω̇ = J̇_p⁻¹ θ̇ + J_p⁻¹ θ̈ (`docs/model.md` R12).
pub fn body_rate_and_accel(
    theta: &Vector3<f64>,
    theta_dot: &Vector3<f64>,
    theta_ddot: &Vector3<f64>,
) -> (Vector3<f64>, Vector3<f64>) {
    let t = EulerTrig::of(theta);
    let ji = t.jp_inv();
    let omega = ji * theta_dot;
    let omega_dot = t.jp_inv_dot(theta_dot) * theta_dot + ji * theta_ddot;
    (omega, omega_dot)
}

/// Euler rates and accelerations from a body rate and its derivative:
/// θ̇ = J_p ω and θ̈ = J_p (ω̇ − J̇_p⁻¹ θ̇).
pub fn euler_rate_and_accel(
    theta: &Vector3<f64>,
    omega: &Vector3<f64>,
    omega_dot: &Vector3<f64>,
) -> (Vector3<f64>, Vector3<f64>) {
    let t = EulerTrig::of(theta);
    let j = t.jp();
    let theta_dot = j * omega;
    let theta_ddot = j * (omega_dot - t.jp_inv_dot(&theta_dot) * theta_dot);
    (theta_dot, theta_ddot)
}

/// An angle wrapped to (−π, π] (0 for a non-finite one).
pub fn wrap_pi(a: f64) -> f64 {
    use core::f64::consts::PI;
    if !a.is_finite() {
        return 0.0;
    }
    let mut x = a % (2.0 * PI);
    if x > PI {
        x -= 2.0 * PI;
    } else if x <= -PI {
        x += 2.0 * PI;
    }
    x
}

/// The skew-symmetric cross-product matrix `[v]×`.
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    fn angles() -> impl Strategy<Value = Vector3<f64>> {
        (-1.2f64..1.2, -1.2f64..1.2, -3.0f64..3.0).prop_map(|(a, b, c)| Vector3::new(a, b, c))
    }

    proptest! {
        #[test]
        fn rotation_is_orthonormal_and_round_trips(th in angles()) {
            let r = rotation(&th);
            assert_relative_eq!(r.transpose() * r, Matrix3::identity(), epsilon = 1e-12);
            assert_relative_eq!(r.determinant(), 1.0, epsilon = 1e-12);
            assert_relative_eq!(euler_from_rotation(&r), th, epsilon = 1e-9);
        }

        /// J_p against the rotation derivative: Ṙ = R [ω_p]× with θ̇ = J_p ω_p.
        #[test]
        fn jp_matches_rotation_derivative(th in angles(), w in (-2.0f64..2.0, -2.0f64..2.0, -2.0f64..2.0)) {
            let omega = Vector3::new(w.0, w.1, w.2);
            let h = 1e-6;
            let thd = jp(&th) * omega;
            let rdot = (rotation(&(th + thd * h)) - rotation(&(th - thd * h))) / (2.0 * h);
            assert_relative_eq!(rdot, rotation(&th) * skew(&omega), epsilon = 1e-7);
            assert_relative_eq!(jp(&th) * jp_inv(&th), Matrix3::identity(), epsilon = 1e-10);
        }

        #[test]
        fn jp_inv_dot_matches_finite_difference(th in angles(), d in (-2.0f64..2.0, -2.0f64..2.0, -2.0f64..2.0)) {
            let thd = Vector3::new(d.0, d.1, d.2);
            let h = 1e-6;
            let fd = (jp_inv(&(th + thd * h)) - jp_inv(&(th - thd * h))) / (2.0 * h);
            assert_relative_eq!(fd, jp_inv_dot(&th, &thd), epsilon = 1e-7);
        }

        #[test]
        fn rate_maps_are_inverse(th in angles(), d in (-2.0f64..2.0, -2.0f64..2.0, -2.0f64..2.0), dd in (-5.0f64..5.0, -5.0f64..5.0, -5.0f64..5.0)) {
            let thd = Vector3::new(d.0, d.1, d.2);
            let thdd = Vector3::new(dd.0, dd.1, dd.2);
            let (w, wd) = body_rate_and_accel(&th, &thd, &thdd);
            let (thd2, thdd2) = euler_rate_and_accel(&th, &w, &wd);
            assert_relative_eq!(thd2, thd, epsilon = 1e-9);
            assert_relative_eq!(thdd2, thdd, epsilon = 1e-8);
        }
    }
}
