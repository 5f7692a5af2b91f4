//! Cable geometry: cable vectors, unit vectors, lengths, the 4×3 Jacobian
//! (Eq. 15) and the null vector of Jᵀ.

use nalgebra::{Matrix3, Matrix3x4, Matrix4x3, Vector3, Vector4};

use crate::params::PlatformParams;
use crate::v3;

/// The constant anchor geometry, in SI.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geometry {
    /// Base anchors ᵒb_i in {O}.
    pub b_o: [Vector3<f64>; 4],
    /// Platform anchors ᵖa_i in {P}.
    pub a_p: [Vector3<f64>; 4],
    /// Joint centre ᵒp in {O}.
    pub p_o: Vector3<f64>,
}

impl Geometry {
    /// The geometry of a parameter set.
    pub fn new(p: &PlatformParams) -> Self {
        Geometry {
            b_o: p.base_anchors_o_m.map(v3),
            a_p: p.platform_anchors_p_m.map(v3),
            p_o: v3(p.joint_o_m),
        }
    }

    /// Cable state at attitude `r` (the rotation {P}→{O}).
    pub fn cables(&self, r: &Matrix3<f64>) -> Cables {
        let mut c = Cables::default();
        for i in 0..4 {
            let ra = r * self.a_p[i];
            let l = self.b_o[i] - self.p_o - ra; // Eq. 4
            let len = l.norm(); // Eq. 5
            c.ra_o[i] = ra;
            c.l_o[i] = l;
            c.len[i] = len;
            c.u_o[i] = l / len; // Eq. 8
        }
        c
    }
}

/// Cable vectors at one attitude.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Cables {
    /// R ᵖa_i: platform anchors in {O}, relative to P.
    pub ra_o: [Vector3<f64>; 4],
    /// ᵒl_i: cable vectors from platform anchor to base anchor, in {O}.
    pub l_o: [Vector3<f64>; 4],
    /// Cable lengths |ᵒl_i| (m).
    pub len: [f64; 4],
    /// Unit vectors u_i, in {O}: cable i pulls the platform with t_i u_i.
    pub u_o: [Vector3<f64>; 4],
}

impl Cables {
    /// The 4×3 Jacobian of Eq. 15: row i is (R a_i × u_i)ᵀ, so that
    /// l̇ = −J ω_o (Eq. 13) and the cable torque about P in {O} is Jᵀ T.
    pub fn jacobian(&self) -> Matrix4x3<f64> {
        let mut j = Matrix4x3::zeros();
        for i in 0..4 {
            let row = self.ra_o[i].cross(&self.u_o[i]);
            j[(i, 0)] = row.x;
            j[(i, 1)] = row.y;
            j[(i, 2)] = row.z;
        }
        j
    }

    /// The cable lengths as a vector.
    pub fn lengths(&self) -> Vector4<f64> {
        Vector4::from(self.len)
    }
}

/// The cable torque about P in {O}: Σ (R a_i) × t_i u_i = Jᵀ T.
pub fn cable_torque_o(j: &Matrix4x3<f64>, t: &Vector4<f64>) -> Vector3<f64> {
    j.transpose() * t
}

/// A unit null vector n of the 3×4 matrix Jᵀ (Jᵀ n = 0), by cofactors,
/// signed so that its components sum to a non-negative number. With the
/// paper's geometry it is ∝ [1, 1, 1, 1] at home: the platform is
/// force-closed (all cables can be tightened together). Returns the zero
/// vector where Jᵀ loses rank.
pub fn null_vector(j: &Matrix4x3<f64>) -> Vector4<f64> {
    let jt: Matrix3x4<f64> = j.transpose();
    let mut n = Vector4::zeros();
    for k in 0..4 {
        let mut m = Matrix3::zeros();
        let mut col = 0;
        for c in 0..4 {
            if c == k {
                continue;
            }
            for r in 0..3 {
                m[(r, col)] = jt[(r, c)];
            }
            col += 1;
        }
        let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
        n[k] = sign * m.determinant();
    }
    let norm = n.norm();
    if norm.is_nan() || norm <= 1e-15 {
        return Vector4::zeros();
    }
    n /= norm;
    if n.sum() < 0.0 {
        n = -n;
    }
    n
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rotation::{jp_inv, rotation};
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    fn geom() -> Geometry {
        Geometry::new(&PlatformParams::default())
    }

    fn angles() -> impl Strategy<Value = Vector3<f64>> {
        (-0.35f64..0.35, -0.35f64..0.35, -0.35f64..0.35).prop_map(|(a, b, c)| Vector3::new(a, b, c))
    }

    #[test]
    fn home_lengths_and_null_vector() {
        let c = geom().cables(&Matrix3::identity());
        // l_1 = (0.25, 0.05, -0.325): |l| = 0.41307...
        let expected = (0.25f64.powi(2) + 0.05f64.powi(2) + 0.325f64.powi(2)).sqrt();
        for l in c.len {
            assert_relative_eq!(l, expected, epsilon = 1e-12);
        }
        let n = null_vector(&c.jacobian());
        assert_relative_eq!(n, Vector4::repeat(0.5), epsilon = 1e-12);
    }

    proptest! {
        /// Eq. 13 against finite differences of the cable lengths.
        #[test]
        fn jacobian_matches_finite_difference(th in angles(), w in (-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0)) {
            let g = geom();
            let omega_p = Vector3::new(w.0, w.1, w.2);
            let r = rotation(&th);
            let omega_o = r * omega_p;
            let thd = crate::rotation::jp(&th) * omega_p;
            let h = 1e-6;
            let lp = g.cables(&rotation(&(th + thd * h))).lengths();
            let lm = g.cables(&rotation(&(th - thd * h))).lengths();
            let ldot_fd = (lp - lm) / (2.0 * h);
            let j = g.cables(&r).jacobian();
            assert_relative_eq!(ldot_fd, -j * omega_o, epsilon = 1e-8);
            // and the chain rule the forward kinematics uses
            let a = -j * r * jp_inv(&th);
            assert_relative_eq!(a * thd, ldot_fd, epsilon = 1e-8);
        }

        /// The null vector is in the kernel of Jᵀ and force-closed in the workspace.
        #[test]
        fn null_vector_is_kernel_of_jt(th in angles()) {
            let j = geom().cables(&rotation(&th)).jacobian();
            let n = null_vector(&j);
            assert_relative_eq!(n.norm(), 1.0, epsilon = 1e-12);
            assert!((j.transpose() * n).norm() < 1e-12);
            prop_assert!(n.iter().all(|&x| x > 0.0), "not force-closed at {th:?}: {n:?}");
        }
    }
}
