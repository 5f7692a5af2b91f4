//! The carrier (catamaran) estimate from the carrier IMU alone: its rate,
//! angular acceleration, specific force and attitude in {S}.
//!
//! - `omega_o` is the carrier gyro as it is: there is no carrier-gyro bias
//!   estimate (nothing observes it; a carrier-gyro bias therefore shows up
//!   in the platform filter's bias estimate as `b_p − Rᵀ b_o`).
//! - `alpha_o` is the 3-point backward difference of the gyro (2-point at a
//!   start), written for unequal steps, then an optional first-order
//!   low-pass (`estimator.carrier_accel_tau_s`; none for an ideal gyro).
//! - `specific_force_o` is the accelerometer through an optional first-order
//!   low-pass (`estimator.carrier_accel_lp_tau_s`; none when ideal).
//! - `theta_o`: roll and pitch by a complementary filter of the gyro
//!   (θ̇_o = J_p(θ_o) ω_o) and the accelerometer tilt (roll = atan2(f_y, f_z),
//!   pitch = atan2(−f_x, √(f_y² + f_z²))) with time constant
//!   `estimator.carrier_tilt_tau_s`; an ideal accelerometer is trusted fully.
//!   The tilt reading assumes the specific force is vertical in {S} (true
//!   for heave; horizontal surge/sway accelerations would tilt it, which the
//!   complementary filter's time constant attenuates). Yaw is integrated
//!   gyro only, from 0: nothing observes it.

use core::f64::consts::PI;

use nalgebra::Vector3;
use platform::rotation::jp;

/// Largest |pitch| kept (rad): J_p stays finite.
const PITCH_LIMIT: f64 = PI / 2.0 - 1e-6;

/// Wrap an angle to (−π, π].
pub fn wrap_pi(a: f64) -> f64 {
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

/// Settings of the carrier estimate (already resolved against the specs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CarrierSettings {
    /// Low-pass time constant of `alpha_o` (s); 0 = none.
    pub alpha_tau_s: f64,
    /// Low-pass time constant of `specific_force_o` (s); 0 = none.
    pub force_tau_s: f64,
    /// Complementary-filter time constant (s); 0 = accelerometer only.
    pub tilt_tau_s: f64,
}

/// What the carrier estimate outputs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CarrierOut {
    pub theta_o: Vector3<f64>,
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
    force: Vector3<f64>,
    have_force: bool,
    theta: Vector3<f64>,
    have_tilt: bool,
    /// A rate was ever received (the held rate is meaningful).
    have_omega: bool,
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
            force: Vector3::zeros(),
            have_force: false,
            theta: Vector3::zeros(),
            have_tilt: false,
            have_omega: false,
        }
    }

    /// The present output.
    pub fn out(&self) -> CarrierOut {
        CarrierOut {
            theta_o: self.theta,
            omega_o: self.omega,
            alpha_o: self.alpha,
            specific_force_o: self.force,
        }
    }

    /// One step of length `dt` with the carrier gyro and accelerometer
    /// readings, each `None` when invalid (then its outputs are held).
    pub fn step(&mut self, gyro: Option<&Vector3<f64>>, accel: Option<&Vector3<f64>>, dt: f64) {
        let prev_omega = self.omega;
        let prev_valid = self.n_hist > 0;
        let had_omega = self.have_omega;
        // rate and its derivative
        match gyro {
            Some(w) => {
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
                    if self.have_alpha {
                        blend(&mut self.alpha, &a, lp_gain(dt, self.s.alpha_tau_s));
                    } else {
                        self.alpha = a;
                        self.have_alpha = true;
                    }
                }
                self.hist[1] = self.hist[0];
                self.hist[0] = *w;
                self.hist_dt = dt;
                self.n_hist = (self.n_hist + 1).min(2);
                self.omega = *w;
                self.have_omega = true;
            }
            None => {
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
        // attitude: gyro prediction over the step that ends now (trapezoidal
        // rate; the held rate while the gyro is invalid), then the tilt
        if had_omega {
            let w = if gyro.is_some() && prev_valid {
                (self.omega + prev_omega) * 0.5
            } else {
                self.omega
            };
            self.theta += jp(&self.theta) * w * dt;
        }
        if let Some((roll, pitch)) = accel.and_then(tilt_of) {
            let k = if self.have_tilt {
                lp_gain(dt, self.s.tilt_tau_s)
            } else {
                1.0
            };
            self.theta.x += k * wrap_pi(roll - self.theta.x);
            self.theta.y += k * (pitch - self.theta.y);
            self.have_tilt = true;
        }
        self.theta.x = wrap_pi(self.theta.x);
        self.theta.y = if self.theta.y.is_finite() {
            self.theta.y.clamp(-PITCH_LIMIT, PITCH_LIMIT)
        } else {
            0.0
        };
        self.theta.z = wrap_pi(self.theta.z);
        if !self.is_finite() {
            *self = CarrierEstimator::new(self.s);
        }
    }

    fn is_finite(&self) -> bool {
        let f = |v: &Vector3<f64>| v.iter().all(|x| x.is_finite());
        f(&self.omega)
            && f(&self.alpha)
            && f(&self.force)
            && f(&self.theta)
            && f(&self.hist[0])
            && f(&self.hist[1])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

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
            alpha_tau_s: 0.0,
            force_tau_s: 0.0,
            tilt_tau_s: 0.0,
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
