//! The attitude EKF: state x = [θ (3), b (3)], θ the Z-Y-X attitude of {P}
//! relative to {O}, b the platform gyro bias (in {P}).
//!
//! ```text
//! predict   ω_p = g_p − b − R(θ)ᵀ g_o            (g_p, g_o: platform, carrier gyro)
//!           θ̇ = J_p(θ) ω_p integrated over dt (Heun with the readings at
//!           both ends of the step, Euler at a start), b⁺ = b
//!           F   = [[I + dt ∂(J_p ω_p)/∂θ, −dt J_p], [0, I]]
//!           Q   = [[J_p (q_ω dt) J_pᵀ + ε I, 0], [0, q_b dt I]]
//! update    z = θ_FK,  H = [I 0],  R = σ_l² (AᵀA)⁻¹ (A = ∂l/∂θ)
//!           S = H P Hᵀ + R (Cholesky),  K = P Hᵀ S⁻¹,  Joseph form for P
//! ```
//!
//! With ideal sensors R = 0 and the bias covariance is 0, so K = [I; 0]:
//! the update returns θ_FK itself and b stays exactly 0.

use nalgebra::{Matrix3, Matrix3x6, Matrix6, Matrix6x3, Vector3};
use platform::rotation::{skew, EulerTrig};

use crate::chol3::Chol3;

/// The floor added to the attitude block of Q every step (rad²), so that
/// P stays positive definite even with perfect sensors.
pub const Q_FLOOR: f64 = 1e-14;

/// Largest variance any state may reach (rad², (rad/s)²): keeps P finite
/// through arbitrarily long outages.
const P_MAX: f64 = 100.0;

/// Noise figures of the filter, derived from the sensor specs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EkfNoise {
    /// White rate noise power spectral density entering ω_p (rad²/s): the
    /// platform gyro's plus the carrier gyro's noise density squared.
    pub rate_psd: f64,
    /// Per-sample variance of the rate from quantisation ((rad/s)²):
    /// (res_p² + res_o²)/12.
    pub rate_quant_var: f64,
    /// Bias random-walk intensity (rad²/s³): bias_walk².
    pub bias_walk_psd: f64,
    /// Initial bias variance ((rad/s)²).
    pub bias0_var: f64,
    /// Cable-length variance of one encoder reading (m²): noise² + res²/12.
    pub length_var: f64,
    /// Variance of a held rate while the platform gyro is invalid ((rad/s)²).
    pub hold_rate_var: f64,
    /// The bias estimate is clamped to ±this (rad/s).
    pub bias_limit: f64,
    /// The attitude is clamped to ±this per axis (rad).
    pub angle_limit: f64,
}

/// The EKF's state and covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeEkf {
    noise: EkfNoise,
    theta: Vector3<f64>,
    /// The sines and cosines of `theta`, kept with it ([`Self::set_theta`]).
    trig: EulerTrig,
    bias: Vector3<f64>,
    p: Matrix6<f64>,
}

/// ∂(J_p(θ) ω)/∂θ at fixed ω (the γ column is 0).
pub fn d_jp_omega_d_theta(theta: &Vector3<f64>, w: &Vector3<f64>) -> Matrix3<f64> {
    d_jp_omega_d_theta_at(&EulerTrig::of(theta), w)
}

/// [`d_jp_omega_d_theta`] from the attitude's sines and cosines.
pub fn d_jp_omega_d_theta_at(t: &EulerTrig, w: &Vector3<f64>) -> Matrix3<f64> {
    let (sa, ca, sb, cb) = (t.sa, t.ca, t.sb, t.cb);
    let tb = sb / cb;
    let s = sa * w.y + ca * w.z; // sα ω₂ + cα ω₃
    let d = ca * w.y - sa * w.z; // ∂s/∂α
    let cb2 = cb * cb;
    Matrix3::new(
        tb * d,
        s / cb2,
        0.0,
        -s,
        0.0,
        0.0,
        d / cb,
        s * sb / cb2,
        0.0,
    )
}

/// Does the 6×6 matrix hold only finite numbers?
fn finite6(m: &Matrix6<f64>) -> bool {
    // every element looked at, no early exit: a fold the compiler may vectorise
    m.as_slice().iter().fold(true, |ok, x| ok & x.is_finite())
}

fn finite3(v: &Vector3<f64>) -> bool {
    v.iter().all(|x| x.is_finite())
}

impl AttitudeEkf {
    /// A filter with `noise`, initialised at home (call [`Self::init`] first).
    pub fn new(noise: EkfNoise) -> Self {
        let mut f = AttitudeEkf {
            noise,
            theta: Vector3::zeros(),
            trig: EulerTrig::of(&Vector3::zeros()),
            bias: Vector3::zeros(),
            p: Matrix6::zeros(),
        };
        f.reset_covariance(&Matrix3::identity());
        f
    }

    /// The attitude estimate (rad).
    pub fn theta(&self) -> Vector3<f64> {
        self.theta
    }

    /// The sines and cosines of [`Self::theta`], for the matrices of the
    /// estimate's attitude (R, J_p, J_p⁻¹): taken once per estimate.
    pub fn trig(&self) -> &EulerTrig {
        &self.trig
    }

    fn set_theta(&mut self, theta: Vector3<f64>) {
        self.theta = theta;
        self.trig = EulerTrig::of(&theta);
    }

    /// The gyro-bias estimate (rad/s).
    pub fn bias(&self) -> Vector3<f64> {
        self.bias
    }

    /// The covariance.
    pub fn covariance(&self) -> &Matrix6<f64> {
        &self.p
    }

    /// diag P_θθ (rad²).
    pub fn theta_var(&self) -> Vector3<f64> {
        Vector3::new(self.p[(0, 0)], self.p[(1, 1)], self.p[(2, 2)])
    }

    /// The noise figures.
    pub fn noise(&self) -> &EkfNoise {
        &self.noise
    }

    fn reset_covariance(&mut self, sensitivity: &Matrix3<f64>) {
        let mut p = Matrix6::zeros();
        let r = self.meas_cov(sensitivity);
        p.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&(r + Matrix3::identity() * Q_FLOOR));
        let bv = self.noise.bias0_var.min(P_MAX);
        for i in 3..6 {
            p[(i, i)] = bv;
        }
        self.p = p;
    }

    /// The measurement covariance σ_l² (AᵀA)⁻¹, symmetrised; zero when the
    /// sensitivity is not finite (the caller checks it).
    fn meas_cov(&self, sensitivity: &Matrix3<f64>) -> Matrix3<f64> {
        let r = (sensitivity + sensitivity.transpose()) * (0.5 * self.noise.length_var);
        if r.iter().all(|x| x.is_finite()) {
            r
        } else {
            Matrix3::zeros()
        }
    }

    /// Start from a forward-kinematics solution: θ = θ_FK, b = 0,
    /// P = blockdiag(R + εI, σ_b0² I). Returns false (and leaves the
    /// filter untouched) for a non-finite input.
    pub fn init(&mut self, theta_fk: &Vector3<f64>, sensitivity: &Matrix3<f64>) -> bool {
        if !finite3(theta_fk) || !sensitivity.iter().all(|x| x.is_finite()) {
            return false;
        }
        self.set_theta(self.clamp_theta(theta_fk));
        self.bias = Vector3::zeros();
        self.reset_covariance(sensitivity);
        true
    }

    fn clamp_theta(&self, t: &Vector3<f64>) -> Vector3<f64> {
        let m = self.noise.angle_limit;
        Vector3::new(t.x.clamp(-m, m), t.y.clamp(-m, m), t.z.clamp(-m, m))
    }

    /// ω_p = g_p − b − R(θ)ᵀ g_o at the current estimate.
    pub fn body_rate(&self, gyro_p: &Vector3<f64>, omega_o: &Vector3<f64>) -> Vector3<f64> {
        gyro_p - self.bias - self.trig.rotation().transpose() * omega_o
    }

    /// θ̇ = J_p(θ) (g_p − b − R(θ)ᵀ g_o) with its Jacobians ∂θ̇/∂θ and
    /// ∂θ̇/∂b = −J_p.
    /// (At the attitude whose sines and cosines are `t`.)
    fn rate_fn(
        &self,
        t: &EulerTrig,
        g_p: &Vector3<f64>,
        g_o: &Vector3<f64>,
    ) -> (Vector3<f64>, Matrix3<f64>, Matrix3<f64>) {
        let j = t.jp();
        let rtg = t.rotation().transpose() * g_o;
        let w = g_p - self.bias - rtg;
        // δ(Rᵀ g) = [Rᵀ g]× J_p⁻¹ δθ
        let a = d_jp_omega_d_theta_at(t, &w) - j * skew(&rtg) * t.jp_inv();
        (j * w, a, -j)
    }

    /// The attitude after one step of length `dt` and the state-transition
    /// Jacobian F of that step.
    ///
    /// - `gyros = Some((g_p, g_o))` and `prev = Some(..)` (the readings of
    ///   the step's start): Heun's method (trapezoidal, 2nd order),
    /// - `gyros` only: explicit Euler with the present readings,
    /// - `gyros = None`: Euler with the held body rate `held`, the bias
    ///   decoupled.
    pub fn propagate(
        &self,
        gyros: Option<(&Vector3<f64>, &Vector3<f64>)>,
        prev: Option<(&Vector3<f64>, &Vector3<f64>)>,
        held: &Vector3<f64>,
        dt: f64,
    ) -> (Vector3<f64>, Matrix6<f64>) {
        let t0 = &self.trig;
        let th = &self.theta;
        let i3 = Matrix3::identity();
        let (theta, f_tt, f_tb) = match (gyros, prev) {
            (Some((g_p, g_o)), Some((p_p, p_o))) => {
                let (k1, a1, b1) = self.rate_fn(t0, p_p, p_o);
                let th1 = th + k1 * dt;
                let (k2, a2, b2) = self.rate_fn(&EulerTrig::of(&th1), g_p, g_o);
                let h = 0.5 * dt;
                (
                    th + (k1 + k2) * h,
                    i3 + (a1 + a2 * (i3 + a1 * dt)) * h,
                    (b1 + a2 * b1 * dt + b2) * h,
                )
            }
            (Some((g_p, g_o)), None) => {
                let (k, a, b) = self.rate_fn(t0, g_p, g_o);
                (th + k * dt, i3 + a * dt, b * dt)
            }
            (None, _) => (
                th + t0.jp() * held * dt,
                i3 + d_jp_omega_d_theta_at(t0, held) * dt,
                Matrix3::zeros(),
            ),
        };
        let mut f = Matrix6::identity();
        f.fixed_view_mut::<3, 3>(0, 0).copy_from(&f_tt);
        f.fixed_view_mut::<3, 3>(0, 3).copy_from(&f_tb);
        (theta, f)
    }

    /// One prediction of length `dt` (see [`Self::propagate`] for the
    /// arguments). Returns false (state untouched) if the result would not
    /// be finite.
    pub fn predict(
        &mut self,
        gyros: Option<(&Vector3<f64>, &Vector3<f64>)>,
        prev: Option<(&Vector3<f64>, &Vector3<f64>)>,
        held: &Vector3<f64>,
        dt: f64,
    ) -> bool {
        let (theta, f) = self.propagate(gyros, prev, held, dt);
        let theta = self.clamp_theta(&theta);
        let j = self.trig.jp();
        let n = &self.noise;
        let rate_var = match gyros {
            // white rate noise: Var(dt·n) = psd·dt; quantisation per sample
            Some(_) => n.rate_psd * dt + n.rate_quant_var * dt * dt,
            None => n.hold_rate_var * dt * dt,
        };
        let mut q = Matrix6::zeros();
        let q_tt = j * j.transpose() * rate_var + Matrix3::identity() * Q_FLOOR;
        q.fixed_view_mut::<3, 3>(0, 0).copy_from(&q_tt);
        let qb = n.bias_walk_psd * dt;
        for i in 3..6 {
            q[(i, i)] = qb;
        }
        let mut p = f * self.p * f.transpose() + q;
        p = (p + p.transpose()) * 0.5;
        for i in 0..6 {
            p[(i, i)] = p[(i, i)].min(P_MAX);
        }
        if !finite3(&theta) || !finite6(&p) {
            return false;
        }
        self.set_theta(theta);
        self.p = p;
        true
    }

    /// Learn the gyro bias afresh (a gyro may have jumped by about
    /// `sigma`, rad/s): its variance at least the initial one and σ², its
    /// correlations with the attitude dropped.
    pub fn relearn_bias(&mut self, sigma: f64) {
        let var = if sigma.is_finite() {
            sigma * sigma
        } else {
            0.0
        };
        for i in 3..6 {
            for j in 0..6 {
                if j != i {
                    self.p[(i, j)] = 0.0;
                    self.p[(j, i)] = 0.0;
                }
            }
            self.p[(i, i)] = self.p[(i, i)].max(self.noise.bias0_var.max(var).min(P_MAX));
        }
    }

    /// The update with a forward-kinematics attitude `theta_fk` and its
    /// sensitivity (AᵀA)⁻¹. Returns false (state untouched) when S is not
    /// positive definite or the result would not be finite.
    pub fn update(&mut self, theta_fk: &Vector3<f64>, sensitivity: &Matrix3<f64>) -> bool {
        if !finite3(theta_fk) || !sensitivity.iter().all(|x| x.is_finite()) {
            return false;
        }
        let r = self.meas_cov(sensitivity);
        let p_tt: Matrix3<f64> = self.p.fixed_view::<3, 3>(0, 0).into_owned();
        let s = p_tt + r;
        let Some(chol) = Chol3::new(&s) else {
            return false;
        };
        // K = P Hᵀ S⁻¹  ⇔  S Kᵀ = H P (S symmetric)
        let hp: Matrix3x6<f64> = self.p.fixed_view::<3, 6>(0, 0).into_owned();
        let kt: Matrix3x6<f64> = chol.solve(&hp);
        let k: Matrix6x3<f64> = kt.transpose();
        let nu = theta_fk - self.theta;
        let dx = k * nu;
        let mut ikh = Matrix6::identity();
        {
            let mut left = ikh.fixed_view_mut::<6, 3>(0, 0);
            left -= k;
        }
        let mut p = ikh * self.p * ikh.transpose() + k * r * k.transpose();
        p = (p + p.transpose()) * 0.5;
        let theta = self.theta + dx.fixed_rows::<3>(0);
        let bias = self.bias + dx.fixed_rows::<3>(3);
        if !finite3(&theta) || !finite3(&bias) || !finite6(&p) {
            return false;
        }
        let bl = self.noise.bias_limit;
        self.set_theta(self.clamp_theta(&theta));
        self.bias = bias.map(|b| b.clamp(-bl, bl));
        self.p = p;
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn noise() -> EkfNoise {
        EkfNoise {
            rate_psd: 1e-8,
            rate_quant_var: 1e-11,
            bias_walk_psd: 1e-10,
            bias0_var: 1e-6,
            length_var: 1e-13,
            hold_rate_var: 0.25,
            bias_limit: 0.1,
            angle_limit: 80f64.to_radians(),
        }
    }

    /// F against central differences of the prediction, for each scheme.
    #[test]
    fn transition_matches_finite_differences() {
        let mut f0 = AttitudeEkf::new(noise());
        f0.init(&Vector3::new(0.2, -0.3, 0.4), &Matrix3::identity());
        f0.bias = Vector3::new(0.01, -0.02, 0.03);
        let g_p = Vector3::new(0.5, -0.7, 0.9);
        let g_o = Vector3::new(-0.3, 0.4, 0.2);
        let p_p = Vector3::new(0.4, -0.6, 1.0);
        let p_o = Vector3::new(-0.2, 0.5, 0.1);
        let held = Vector3::new(0.3, 0.2, -0.1);
        let dt = 0.01;
        type G<'a> = Option<(&'a Vector3<f64>, &'a Vector3<f64>)>;
        let cases: [(G, G); 3] = [
            (Some((&g_p, &g_o)), Some((&p_p, &p_o))),
            (Some((&g_p, &g_o)), None),
            (None, None),
        ];
        for (gyros, prev) in cases {
            let step = |th: Vector3<f64>, b: Vector3<f64>| {
                let mut f = f0;
                f.set_theta(th);
                f.bias = b;
                let (t, _) = f.propagate(gyros, prev, &held, dt);
                let mut x = [0.0; 6];
                x[..3].copy_from_slice(t.as_slice());
                x[3..].copy_from_slice(b.as_slice());
                x
            };
            let (_, fj) = f0.propagate(gyros, prev, &held, dt);
            let h = 1e-6;
            for c in 0..6 {
                let mut dp = Vector3::zeros();
                let mut db = Vector3::zeros();
                if c < 3 {
                    dp[c] = h;
                } else {
                    db[c - 3] = h;
                }
                let xp = step(f0.theta + dp, f0.bias + db);
                let xm = step(f0.theta - dp, f0.bias - db);
                for r in 0..6 {
                    let fd = (xp[r] - xm[r]) / (2.0 * h);
                    assert_relative_eq!(fd, fj[(r, c)], epsilon = 1e-8);
                }
            }
        }
    }

    /// R = 0 and no bias uncertainty: the update returns the measurement.
    #[test]
    fn perfect_measurement_gives_unit_gain() {
        let mut n = noise();
        n.length_var = 0.0;
        n.bias0_var = 0.0;
        n.bias_walk_psd = 0.0;
        n.rate_psd = 0.0;
        n.rate_quant_var = 0.0;
        let mut f = AttitudeEkf::new(n);
        f.init(&Vector3::new(0.1, 0.1, 0.1), &Matrix3::identity());
        assert!(f.predict(
            Some((&Vector3::new(1.0, 2.0, 3.0), &Vector3::zeros())),
            None,
            &Vector3::zeros(),
            0.001,
        ));
        let z = Vector3::new(0.1011, 0.1023, 0.0987);
        assert!(f.update(&z, &(Matrix3::identity() * 50.0)));
        assert_relative_eq!(f.theta(), z, epsilon = 1e-15);
        assert_eq!(f.bias(), Vector3::zeros());
    }
}
