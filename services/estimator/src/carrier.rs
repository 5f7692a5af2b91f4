//! The carrier (catamaran) rate, angular acceleration and specific force
//! from the carrier IMU (its attitude and the biases are
//! [`crate::carrier_ekf`]'s).
//!
//! - `omega_o` is the carrier gyro as read (the caller removes the
//!   estimated bias; the derivative is taken of the raw reading, so that a
//!   moving bias estimate never enters `alpha_o`).
//! - `alpha_o`: from a noisy gyro, a steady-state α-β tracker ([`Tracker`],
//!   the Kalman filter of a rate whose derivative is a random walk of
//!   intensity `estimator.carrier_jerk_psd`): far less noise than a
//!   difference of noisy readings, and the variance of its error is known,
//!   which the carrier filter needs for the lever arms. From an exact gyro,
//!   the 3-point backward difference (2-point at a start), written for
//!   unequal steps.
//! - `specific_force_o` is the accelerometer through an optional first-order
//!   low-pass (`estimator.carrier_accel_lp_tau_s`; none when ideal).

use nalgebra::Vector3;

pub use platform::rotation::wrap_pi;

/// Roll and pitch of a specific-force reading, if it has a usable direction.
pub fn tilt_of(f: &Vector3<f64>) -> Option<(f64, f64)> {
    let h = (f.y * f.y + f.z * f.z).sqrt();
    let n = f.norm();
    if n.is_nan() || n <= 1e-6 || !h.is_finite() {
        return None;
    }
    Some((f.y.atan2(f.z), (-f.x).atan2(h)))
}

/// First-order low-pass gain for one step: 1 − e^(−dt/τ) (1 for τ = 0).
pub fn lp_gain(dt: f64, tau: f64) -> f64 {
    if tau > 0.0 {
        1.0 - (-dt / tau).exp()
    } else {
        1.0
    }
}

/// y ← y + k (x − y), exactly x for k = 1.
fn blend(y: &mut Vector3<f64>, x: &Vector3<f64>, k: f64) {
    if k >= 1.0 {
        *y = *x;
    } else {
        *y += (x - *y) * k;
    }
}

/// A steady-state α-β tracker of the rate and its derivative, per axis:
/// the Kalman filter of `ω̇ = α, α̇ = w` (w white, intensity `q`) from rate
/// readings of variance `r` every `dt`, at its steady-state gains.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tracker {
    /// Gain on the rate and on its derivative (per step).
    pub g_rate: f64,
    pub g_alpha: f64,
    /// The steady-state variance of the derivative's estimate ((rad/s²)²).
    pub alpha_var: f64,
}

impl Tracker {
    /// The steady state for `q` (rad²/s⁵), `r` ((rad/s)²) and `dt` (s); None
    /// when they make no filter (r = 0: the rate is exact, difference it).
    pub fn steady(q: f64, r: f64, dt: f64) -> Option<Tracker> {
        if !(q > 0.0 && r > 0.0 && dt > 0.0 && (q * r * dt).is_finite()) {
            return None;
        }
        let (q11, q12, q22) = (q * dt.powi(3) / 3.0, q * dt * dt / 2.0, q * dt);
        let (mut p11, mut p12, mut p22) = (r, 0.0, q);
        let (mut k1, mut k2) = (0.0, 0.0);
        for _ in 0..100_000 {
            // predict with F = [[1, dt], [0, 1]]
            let a11 = p11 + 2.0 * dt * p12 + dt * dt * p22 + q11;
            let a12 = p12 + dt * p22 + q12;
            let a22 = p22 + q22;
            let sv = a11 + r;
            let (n1, n2) = (a11 / sv, a12 / sv);
            p11 = (1.0 - n1) * a11;
            p12 = (1.0 - n1) * a12;
            p22 = a22 - n2 * a12;
            let done = (n1 - k1).abs() < 1e-12 && (n2 - k2).abs() < 1e-9;
            (k1, k2) = (n1, n2);
            if done {
                break;
            }
        }
        (k1.is_finite() && k2.is_finite() && p22.is_finite()).then_some(Tracker {
            g_rate: k1,
            g_alpha: k2,
            alpha_var: p22,
        })
    }
}

/// Settings of the carrier estimate (already resolved against the specs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CarrierSettings {
    /// `alpha_o` from a tracker (a noisy gyro), or None: the 3-point
    /// difference (an exact gyro).
    pub tracker: Option<Tracker>,
    /// Low-pass time constant of `specific_force_o` (s); 0 = none.
    pub force_tau_s: f64,
}

/// What the carrier estimate outputs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CarrierOut {
    pub omega_o: Vector3<f64>,
    pub alpha_o: Vector3<f64>,
    pub specific_force_o: Vector3<f64>,
}

/// The carrier estimator's state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CarrierEstimator {
    s: CarrierSettings,
    /// ω at k−1 and k−2.
    hist: [Vector3<f64>; 2],
    /// Steps (k−1 → k) of the last two samples: h[0] ends at k−1.
    hist_dt: f64,
    /// How many valid history samples there are (0..=2).
    n_hist: u8,
    omega: Vector3<f64>,
    alpha: Vector3<f64>,
    have_alpha: bool,
    /// The tracker's rate.
    tracked: Vector3<f64>,
    force: Vector3<f64>,
    have_force: bool,
}

impl CarrierEstimator {
    /// A carrier estimate at rest, level, with `s`.
    pub fn new(s: CarrierSettings) -> Self {
        CarrierEstimator {
            s,
            hist: [Vector3::zeros(); 2],
            hist_dt: 0.0,
            n_hist: 0,
            omega: Vector3::zeros(),
            alpha: Vector3::zeros(),
            have_alpha: false,
            tracked: Vector3::zeros(),
            force: Vector3::zeros(),
            have_force: false,
        }
    }

    /// The angular acceleration is as good as it gets: the tracker's from
    /// the first reading, the exact gyro's 3-point difference from the
    /// third (the lever arms' accelerations need it).
    pub fn alpha_ready(&self) -> bool {
        self.have_alpha && (self.s.tracker.is_some() || self.n_hist >= 2)
    }

    /// Start the rate's derivative afresh at the next reading (the gyro
    /// was replaced: its step is no angular acceleration).
    pub fn restart_rate(&mut self) {
        self.have_alpha = false;
        self.n_hist = 0;
        self.alpha = Vector3::zeros();
    }

    /// The present output.
    pub fn out(&self) -> CarrierOut {
        CarrierOut {
            omega_o: self.omega,
            alpha_o: self.alpha,
            specific_force_o: self.force,
        }
    }

    /// One step of length `dt` with the carrier gyro and accelerometer
    /// readings, each `None` when invalid (then its outputs are held).
    pub fn step(&mut self, gyro: Option<&Vector3<f64>>, accel: Option<&Vector3<f64>>, dt: f64) {
        // rate and its derivative
        match (gyro, self.s.tracker) {
            (Some(w), Some(t)) => {
                if self.have_alpha {
                    let pred = self.tracked + self.alpha * dt;
                    let e = w - pred;
                    self.tracked = pred + e * t.g_rate;
                    self.alpha += e * t.g_alpha;
                } else {
                    self.tracked = *w;
                    self.alpha = Vector3::zeros();
                    self.have_alpha = true;
                }
                self.n_hist = (self.n_hist + 1).min(2);
                self.omega = *w;
            }
            (Some(w), None) => {
                let raw_alpha = match self.n_hist {
                    0 => None,
                    1 => Some((w - self.hist[0]) / dt),
                    _ => {
                        // quadratic through (t_k, ω_k), (t_k − h1, ω_{k−1}),
                        // (t_k − h1 − h2, ω_{k−2}), differentiated at t_k
                        let (h1, h2) = (dt, self.hist_dt);
                        let c0 = (2.0 * h1 + h2) / (h1 * (h1 + h2));
                        let c1 = (h1 + h2) / (h1 * h2);
                        let c2 = h1 / (h2 * (h1 + h2));
                        Some(w * c0 - self.hist[0] * c1 + self.hist[1] * c2)
                    }
                };
                if let Some(a) = raw_alpha {
                    self.alpha = a;
                    self.have_alpha = true;
                }
                self.hist[1] = self.hist[0];
                self.hist[0] = *w;
                self.hist_dt = dt;
                self.n_hist = (self.n_hist + 1).min(2);
                self.omega = *w;
            }
            (None, _) => {
                // a hole in the rate: restart the difference afterwards
                self.n_hist = 0;
            }
        }
        // specific force
        if let Some(f) = accel {
            if self.have_force {
                blend(&mut self.force, f, lp_gain(dt, self.s.force_tau_s));
            } else {
                self.force = *f;
                self.have_force = true;
            }
        }
        if !self.is_finite() {
            *self = CarrierEstimator::new(self.s);
        }
    }

    fn is_finite(&self) -> bool {
        let f = |v: &Vector3<f64>| v.iter().all(|x| x.is_finite());
        f(&self.omega) && f(&self.alpha) && f(&self.force) && f(&self.hist[0]) && f(&self.hist[1])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use core::f64::consts::PI;

    #[test]
    fn wrap_and_tilt() {
        assert_relative_eq!(wrap_pi(3.0 * PI), PI, epsilon = 1e-12);
        assert_relative_eq!(wrap_pi(-PI), PI, epsilon = 1e-12);
        assert_eq!(wrap_pi(f64::NAN), 0.0);
        let (r, p) = tilt_of(&Vector3::new(0.0, 0.0, 9.8)).unwrap();
        assert_eq!((r, p), (0.0, 0.0));
        assert!(tilt_of(&Vector3::zeros()).is_none());
    }

    /// The 3-point difference is exact for a quadratic rate, even with
    /// unequal steps.
    #[test]
    fn three_point_difference_is_exact_for_quadratics() {
        let s = CarrierSettings {
            tracker: None,
            force_tau_s: 0.0,
        };
        let mut c = CarrierEstimator::new(s);
        let w = |t: f64| Vector3::new(1.0 + 2.0 * t - 3.0 * t * t, 0.5 * t * t, -t);
        let dw = |t: f64| Vector3::new(2.0 - 6.0 * t, t, -1.0);
        let times = [0.0, 0.001, 0.002, 0.004, 0.005, 0.008];
        let mut last = 0.0;
        for (i, &t) in times.iter().enumerate() {
            let dt = if i == 0 { 0.001 } else { t - last };
            c.step(Some(&w(t)), None, dt);
            if i >= 2 {
                assert_relative_eq!(c.out().alpha_o, dw(t), epsilon = 1e-9);
            }
            last = t;
        }
    }
}
