//! The difference of the two accelerometers' biases: what tells a stale
//! calibration and a sensor that jumped (`carrier_ekf`'s module docs say
//! why their common part is not estimated).

use nalgebra::{Matrix3, Vector3};

use crate::carrier_ekf::lever;

/// The difference of the two accelerometers' biases, `b_ap − Rᵀ b_ao` (in
/// {P}, m/s²): what is left of the platform accelerometer's reading once
/// the carrier's, carried through R and the lever arms, is taken away,
/// through a first-order low-pass of time constant `tau_s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AccelDifference {
    tau_s: f64,
    d: Vector3<f64>,
    /// Readings so far: until τ's worth of them the estimate is their
    /// plain mean.
    n: u64,
}

impl AccelDifference {
    pub fn new(tau_s: f64) -> Self {
        AccelDifference {
            tau_s,
            d: Vector3::zeros(),
            n: 0,
        }
    }

    /// The estimate (m/s², in {P}).
    pub fn value(&self) -> Vector3<f64> {
        self.d
    }

    /// One pair of readings: `f_p` (platform, in {P}) and `f_o` (carrier,
    /// in {O}, mounted at `c`), with R ({P} → {O}), the rate and angular
    /// acceleration of {O} and the joint centre `p`; `learn: false` leaves
    /// the estimate as it is (the two disagree: one of them jumped).
    /// Returns this pair's difference less the estimate (None for a
    /// non-finite one).
    #[allow(clippy::too_many_arguments)]
    pub fn step(
        &mut self,
        f_p: &Vector3<f64>,
        f_o: &Vector3<f64>,
        r: &Matrix3<f64>,
        omega: &Vector3<f64>,
        alpha: &Vector3<f64>,
        c: &Vector3<f64>,
        p: &Vector3<f64>,
        dt: f64,
        learn: bool,
    ) -> Option<Vector3<f64>> {
        let at_p = f_o - lever(omega, alpha, c) + lever(omega, alpha, p);
        let x = f_p - r.transpose() * at_p;
        if !x.iter().all(|v| v.is_finite()) {
            return None;
        }
        let residual = x - self.d;
        if learn {
            self.n = self.n.saturating_add(1);
            let k = crate::carrier::lp_gain(dt, self.tau_s).max(1.0 / self.n as f64);
            self.d += (x - self.d) * k;
        }
        Some(residual)
    }

    /// Pairs of readings learnt from so far.
    pub fn count(&self) -> u64 {
        self.n
    }
}
