//! The Cholesky factor of a 3×3 symmetric positive-definite matrix, in
//! closed form.
//!
//! Both filters' innovation covariances S are 3×3 (the forward-kinematics
//! attitude, an accelerometer's three axes), and each update solves with S
//! for the innovation and for the gain's three or six columns. nalgebra's
//! `Cholesky` is generic over the size and walks every solve through
//! dynamically sized views: it took a seventh of the estimator's step (a
//! profile of a replayed scenario, `docs/BENCHMARKS.md`). This is the same
//! factorisation, `S = L Lᵀ` from the lower triangle, written out.

use nalgebra::{Matrix3, SMatrix};

/// `S = L Lᵀ`, L lower triangular with a positive diagonal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Chol3 {
    /// L's lower triangle below the diagonal: l10; l20 l21.
    l10: f64,
    l20: f64,
    l21: f64,
    /// The reciprocals of L's diagonal (a solve multiplies by them: six
    /// divisions a column would cost more than the rest of it).
    i00: f64,
    i11: f64,
    i22: f64,
}

impl Chol3 {
    /// The factor of `s` (its lower triangle is read), or `None` unless
    /// `s` is positive definite with finite entries (a pivot that is not
    /// positive, or not a number, refuses it, as nalgebra's does).
    pub fn new(s: &Matrix3<f64>) -> Option<Self> {
        let pivot = |d: f64| (d > 0.0 && d.is_finite()).then(|| d.sqrt());
        let l00 = pivot(s[(0, 0)])?;
        let l10 = s[(1, 0)] / l00;
        let l20 = s[(2, 0)] / l00;
        let l11 = pivot(s[(1, 1)] - l10 * l10)?;
        let l21 = (s[(2, 1)] - l20 * l10) / l11;
        let l22 = pivot(s[(2, 2)] - l20 * l20 - l21 * l21)?;
        let c = Chol3 {
            l10,
            l20,
            l21,
            i00: 1.0 / l00,
            i11: 1.0 / l11,
            i22: 1.0 / l22,
        };
        (l10.is_finite() && l20.is_finite() && l21.is_finite()).then_some(c)
    }

    /// `X` with `S X = B`, column by column: `L y = b`, then `Lᵀ x = y`.
    pub fn solve<const C: usize>(&self, b: &SMatrix<f64, 3, C>) -> SMatrix<f64, 3, C> {
        let Chol3 {
            l10,
            l20,
            l21,
            i00,
            i11,
            i22,
        } = *self;
        let mut x = *b;
        for c in 0..C {
            let y0 = b[(0, c)] * i00;
            let y1 = (b[(1, c)] - l10 * y0) * i11;
            let y2 = (b[(2, c)] - l20 * y0 - l21 * y1) * i22;
            let x2 = y2 * i22;
            let x1 = (y1 - l21 * x2) * i11;
            let x0 = (y0 - (l10 * x1 + l20 * x2)) * i00;
            x[(0, c)] = x0;
            x[(1, c)] = x1;
            x[(2, c)] = x2;
        }
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Cholesky, Matrix3x6, Vector3};
    use proptest::prelude::*;

    fn close(a: f64, b: f64, scale: f64) -> bool {
        (a - b).abs() <= 1e-9 * scale.max(1.0)
    }

    proptest! {
        /// On any S = A Aᵀ + εI (positive definite, condition up to about
        /// 1e8) the factor and its solves are nalgebra's.
        #[test]
        fn solves_as_nalgebra_does(
            a in proptest::array::uniform9(-10.0f64..10.0),
            eps in 1e-6f64..1.0,
            b in proptest::array::uniform18(-100.0f64..100.0),
        ) {
            let a = Matrix3::from_row_slice(&a);
            let s = a * a.transpose() + Matrix3::identity() * eps;
            let ours = Chol3::new(&s).expect("positive definite");
            let theirs = Cholesky::new(s).expect("positive definite");
            let b = Matrix3x6::from_row_slice(&b);
            let (x, y) = (ours.solve(&b), theirs.solve(&b));
            let scale = y.amax() * 1e2;
            for (p, q) in x.iter().zip(y.iter()) {
                prop_assert!(close(*p, *q, scale), "{p} against {q}");
            }
            // S X = B
            let r = s * x - b;
            prop_assert!(r.amax() <= 1e-6 * b.amax().max(1.0) * s.amax().max(1.0) / eps.min(1.0));
            let v = Vector3::new(b[(0, 0)], b[(1, 0)], b[(2, 0)]);
            let (xv, yv) = (ours.solve(&v), theirs.solve(&v));
            prop_assert!((xv - yv).amax() <= 1e-9 * yv.amax().max(1.0) * 1e2);
        }

        /// What nalgebra refuses (not positive definite, not a number),
        /// this refuses; nothing here panics.
        #[test]
        fn refuses_what_is_not_positive_definite(
            s in proptest::array::uniform9(prop_oneof![
                -10.0f64..10.0,
                Just(0.0),
                Just(f64::NAN),
                Just(f64::INFINITY),
            ]),
        ) {
            let s = Matrix3::from_row_slice(&s);
            let ours = Chol3::new(&s);
            let lower_finite = (0..3).all(|i| (0..=i).all(|j| s[(i, j)].is_finite()));
            if lower_finite {
                prop_assert_eq!(ours.is_some(), Cholesky::new(s).is_some(), "{}", s);
            } else {
                prop_assert!(ours.is_none(), "{}", s);
            }
        }
    }

    #[test]
    fn the_identity_and_a_known_factor() {
        let c = Chol3::new(&Matrix3::identity()).unwrap();
        let b = Vector3::new(1.0, -2.0, 3.0);
        assert_eq!(c.solve(&b), b);
        // S = L Lᵀ with L = [2 0 0; 1 3 0; -1 2 4]
        let l = Matrix3::new(2.0, 0.0, 0.0, 1.0, 3.0, 0.0, -1.0, 2.0, 4.0);
        let s = l * l.transpose();
        let c = Chol3::new(&s).unwrap();
        assert_eq!([c.l10, c.l20, c.l21], [1.0, -1.0, 2.0]);
        assert_eq!([c.i00, c.i11, c.i22], [0.5, 1.0 / 3.0, 0.25]);
        let x = Vector3::new(0.5, -1.0, 2.0);
        assert!((c.solve(&(s * x)) - x).amax() < 1e-14);
        assert!(Chol3::new(&Matrix3::new(1.0, 2.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 1.0)).is_none());
    }
}
