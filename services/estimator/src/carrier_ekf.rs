//! The attitude of the catamaran {O} in the world {S} and the carrier
//! gyro's bias: a 6-state extended Kalman filter.
//!
//! ```text
//! state     x = [θ_o (3), b_go (3)]
//!           θ_o  Z-Y-X attitude of {O} in {S} (roll, pitch, yaw)
//!           b_go carrier gyro bias (in {O})
//! predict   ω_o = g_o − b_go,  θ̇_o = J_p(θ_o) ω_o,  b_go a random walk
//!           F = I + dt [[∂(J_p ω)/∂θ, −J_p], [0, 0]]
//!           Q = blockdiag(J_p (σ_g² dt) J_pᵀ, q_bg dt I)
//! carrier accelerometer at c (its mount, in {O}):
//!           f_o = s v + ℓ_c,  v = R(θ_o)ᵀ e_z,  ℓ_c = α_o×c + ω_o×(ω_o×c)
//! platform accelerometer at the joint centre p (in {O}), through the
//! relative attitude R of {P} (the platform filter's):
//!           f_p = Rᵀ (s v + ℓ_p),  ℓ_p = α_o×p + ω_o×(ω_o×p)
//! heading   ψ = θ_o,z  (a GNSS compass or magnetometer, when there is one)
//! ```
//!
//! Both accelerometers arrive calibrated (the sensor stage removes the
//! launch file's offsets): what is left of their biases is not a state here
//! (see below).
//!
//! `s` is the magnitude of the specific force at O: gravity plus the heave
//! acceleration, which is vertical and unknown; the filter takes it from the
//! carrier accelerometer (`s = |f_o − b_ao − ℓ_c|`) and gives each
//! accelerometer a variance `σ_v²` along the vertical `v`, so heave changes
//! the length of the specific force but never tilts the vertical. The lever
//! arms' accelerations are removed with the estimated rate and angular
//! acceleration (`docs/model.md`). Horizontal accelerations of O the model
//! has no term for (surge, sway) enter as `σ_h²` in every direction.
//!
//! *What is observable.* Roll and pitch: the accelerometers see gravity.
//! The horizontal components of `b_go`: they tilt the integrated attitude,
//! which the accelerometers see. Yaw and the vertical component of `b_go`:
//! not without a heading source (gravity has no heading); the filter keeps
//! the calibrated values and its yaw variance grows. The accelerometer
//! biases: a bias and a tilt look alike to one accelerometer at one
//! orientation, so their common part is not observable; they separate
//! only as the sensors rotate against gravity by the sea's few degrees,
//! far too slowly to be worth a state (a state that is all but
//! unobservable random-walks with every model error: it was tried). Their
//! *difference* is observable at once, because the two accelerometers must
//! agree through R: [`crate::accel_difference::AccelDifference`] estimates it, which tells a
//! calibration that has gone stale and a sensor that jumped. The common
//! part is the launch file's calibration (`stillwater calibrate`).
//!
//! The covariance is propagated in blocks (only the attitude rows and
//! columns change), after the attitude if the caller wants the attitude
//! first ([`CarrierEkf::predict_attitude`], then
//! [`CarrierEkf::propagate_covariance`]), and each update is
//! `P ← P − K H P`, symmetrised. A
//! measurement whose normalised innovation exceeds a χ² gate is left out
//! and counted (a jump, a knock, a stuck sensor).

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};
use platform::rotation::{wrap_pi, EulerTrig};

use crate::chol3::Chol3;
use crate::ekf::d_jp_omega_d_theta_at;

/// Number of states.
pub const N: usize = 6;
type Mat = SMatrix<f64, N, N>;
type VecN = SVector<f64, N>;
type Gain = SMatrix<f64, N, 3>;

/// Indices of the blocks.
const TH: usize = 0;
const BG: usize = 3;

/// Largest variance any state may reach: keeps P finite through outages.
const P_MAX: f64 = 100.0;
/// Floor added to the attitude block of Q every step (rad²).
const Q_FLOOR: f64 = 1e-14;
/// Largest |pitch| kept (rad): J_p stays finite.
const PITCH_LIMIT: f64 = core::f64::consts::FRAC_PI_2 - 1e-3;
/// χ² gate of a 3-D accelerometer innovation (p ≈ 1e-6 for a consistent
/// filter).
pub const GATE_3: f64 = 30.0;
/// χ² gate of a heading innovation (1-D, p ≈ 1e-6).
pub const GATE_1: f64 = 24.0;

/// The filter's noise figures, from the data sheets and the launch file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CarrierNoise {
    /// Carrier gyro white noise PSD (rad²/s).
    pub gyro_psd: f64,
    /// Carrier gyro bias random-walk intensity (rad²/s³).
    pub gyro_bias_walk_psd: f64,
    /// Variance of one carrier / platform accelerometer reading ((m/s²)²).
    pub accel_o_var: f64,
    pub accel_p_var: f64,
    /// Unmodelled horizontal acceleration, variance ((m/s²)²).
    pub horizontal_var: f64,
    /// Vertical (heave) acceleration, variance ((m/s²)²).
    pub vertical_var: f64,
    /// Initial variances: gyro bias ((rad/s)²); what is left of the
    /// accelerometer biases after calibration ((m/s²)², for the first tilt).
    pub gyro_bias0_var: f64,
    pub accel_bias0_var: f64,
    /// Variance of a heading sample (rad²).
    pub heading_var: f64,
    /// Initial yaw variance (rad²): 0 holds the yaw at power-on as 0 (lock
    /// without a heading source), large lets the first heading set it.
    pub yaw0_var: f64,
    /// Initial tilt variance (rad²) beyond the accelerometers' own: the
    /// first tilt is read before the lever arms' accelerations are known.
    pub tilt0_var: f64,
    /// The bias estimate is clamped to ±this.
    pub gyro_bias_limit: f64,
}

/// What one update did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Update {
    /// Fused.
    Fused,
    /// Left out: its innovation is beyond the gate.
    Gated,
    /// Left out: a number that is not one (nothing changed).
    Invalid,
}

/// The carrier attitude and bias filter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CarrierEkf {
    noise: CarrierNoise,
    x: VecN,
    p: Mat,
    initialised: bool,
    /// The normalised innovation squared of the last update (fused or
    /// gated; 0 before any).
    nis: f64,
    /// The last prediction's covariance propagation, not made yet
    /// ([`Self::predict`], [`Self::propagate_covariance`]).
    pending: Option<Propagation>,
}

/// What a prediction leaves to [`CarrierEkf::propagate_covariance`]: F's
/// attitude rows, Q, and the attitude variances the propagation gives,
/// taken alone for the step's output.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Propagation {
    /// A = I + dt ∂(J_p ω)/∂θ.
    a: Matrix3<f64>,
    /// B = −dt J_p (0 with the rate held).
    b: Matrix3<f64>,
    /// Q's attitude block.
    q_theta: Matrix3<f64>,
    /// Q's bias variance per axis.
    q_bias: f64,
    /// diag of the propagated attitude block, bounded as [`CarrierEkf::tidy`]
    /// bounds it: the same numbers the propagation puts into P.
    theta_var: Vector3<f64>,
}

/// v = R(θ)ᵀ e_z, the up direction of {S} in {O}, and ∂v/∂θ.
pub fn up_in_body(theta: &Vector3<f64>) -> (Vector3<f64>, Matrix3<f64>) {
    let (sa, ca) = theta.x.sin_cos();
    let (sb, cb) = theta.y.sin_cos();
    let v = Vector3::new(-sb, sa * cb, ca * cb);
    let d = Matrix3::new(
        0.0,
        -cb,
        0.0,
        ca * cb,
        -sa * sb,
        0.0,
        -sa * cb,
        -ca * sb,
        0.0,
    );
    (v, d)
}

/// The acceleration of a point at `c` (in {O}) relative to O's: α×c + ω×(ω×c).
pub fn lever(omega: &Vector3<f64>, alpha: &Vector3<f64>, c: &Vector3<f64>) -> Vector3<f64> {
    alpha.cross(c) + omega.cross(&omega.cross(c))
}

fn finite<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> bool {
    // every element looked at, no early exit: a fold the compiler may vectorise
    m.as_slice().iter().fold(true, |ok, x| ok & x.is_finite())
}

/// The factor on a row and a column of P that brings their variance `v`
/// (above [`P_MAX`]) down to it.
fn bound_factor(v: f64) -> f64 {
    (P_MAX / v).sqrt()
}

impl Propagation {
    /// diag of (F P Fᵀ + Q)'s attitude block from P, each element by the
    /// same operations in the same order as
    /// [`CarrierEkf::propagate_covariance`] (nalgebra's products sum
    /// along the inner index, first to last, for a row as for a whole
    /// matrix), bounded as [`CarrierEkf::tidy_covariance`] bounds it.
    fn theta_var_of(&self, p: &Mat) -> Vector3<f64> {
        let pt = p.fixed_rows::<3>(TH);
        let pb = p.fixed_rows::<3>(BG);
        let mut var = Vector3::zeros();
        for i in 0..3 {
            let (ar, br) = (self.a.row(i), self.b.row(i));
            // row i of F P, then its product with row i of F
            let mt = ar * pt + br * pb;
            let n = mt.fixed_columns::<3>(TH) * ar.transpose()
                + mt.fixed_columns::<3>(BG) * br.transpose();
            let mut v = n[0] + self.q_theta[(i, i)];
            if v > P_MAX {
                let k = bound_factor(v);
                v *= k;
                v *= k;
            }
            var[i] = v;
        }
        var
    }
}

impl CarrierEkf {
    /// A filter with `noise`, not yet initialised.
    pub fn new(noise: CarrierNoise) -> Self {
        CarrierEkf {
            noise,
            x: VecN::zeros(),
            p: Mat::zeros(),
            initialised: false,
            nis: 0.0,
            pending: None,
        }
    }

    /// Initialised from a first accelerometer tilt.
    pub fn is_initialised(&self) -> bool {
        self.initialised
    }

    pub fn theta(&self) -> Vector3<f64> {
        self.x.fixed_rows::<3>(TH).into_owned()
    }
    pub fn gyro_bias(&self) -> Vector3<f64> {
        self.x.fixed_rows::<3>(BG).into_owned()
    }
    /// diag of the attitude block (rad²), the last prediction's included
    /// (made or not yet: [`Self::propagate_covariance`]).
    pub fn theta_var(&self) -> Vector3<f64> {
        match &self.pending {
            Some(pr) => pr.theta_var,
            None => Vector3::new(self.p[(0, 0)], self.p[(1, 1)], self.p[(2, 2)]),
        }
    }
    /// The covariance, the last prediction's propagation made first.
    pub fn covariance(&mut self) -> &Mat {
        self.propagate_covariance();
        &self.p
    }
    pub fn noise(&self) -> &CarrierNoise {
        &self.noise
    }

    /// Start at roll and pitch `tilt`, yaw 0, biases at 0 (the calibration
    /// has removed what was known of them).
    pub fn init(&mut self, roll: f64, pitch: f64) {
        self.pending = None;
        let n = self.noise;
        self.x = VecN::zeros();
        self.x[0] = roll;
        self.x[1] = pitch;
        let tilt_var =
            (n.accel_o_var + n.horizontal_var + n.accel_bias0_var) / (9.8 * 9.8) + n.tilt0_var;
        let mut p = Mat::zeros();
        p[(0, 0)] = tilt_var + Q_FLOOR;
        p[(1, 1)] = tilt_var + Q_FLOOR;
        p[(2, 2)] = n.yaw0_var + Q_FLOOR;
        for i in 0..3 {
            p[(BG + i, BG + i)] = n.gyro_bias0_var;
        }
        self.p = p;
        self.initialised = true;
    }

    /// Learn the gyro bias afresh (a gyro may have jumped by about
    /// `sigma`, rad/s): its variance at least the initial one and σ², its
    /// correlations with the attitude dropped.
    pub fn relearn_gyro_bias(&mut self, sigma: f64) {
        self.propagate_covariance();
        let var = if sigma.is_finite() {
            sigma * sigma
        } else {
            0.0
        };
        for i in BG..BG + 3 {
            for j in 0..N {
                if j != i {
                    self.p[(i, j)] = 0.0;
                    self.p[(j, i)] = 0.0;
                }
            }
            self.p[(i, i)] = self.p[(i, i)].max(self.noise.gyro_bias0_var.max(var).min(P_MAX));
        }
    }

    /// The normalised innovation squared of the last update.
    pub fn nis(&self) -> f64 {
        self.nis
    }

    /// Set the gyro bias estimate to `b` (rad/s, clamped to the limit).
    pub fn set_gyro_bias(&mut self, b: &Vector3<f64>) {
        if b.iter().all(|x| x.is_finite()) {
            self.propagate_covariance();
            self.x.fixed_rows_mut::<3>(BG).copy_from(b);
            self.tidy();
        }
    }

    /// Back to uninitialised (a non-finite state got in).
    pub fn reset(&mut self) {
        *self = CarrierEkf::new(self.noise);
    }

    /// The bias-corrected carrier rate of a gyro reading.
    pub fn rate(&self, gyro_o: &Vector3<f64>) -> Vector3<f64> {
        gyro_o - self.gyro_bias()
    }

    /// One step of length `dt` with the bias-corrected rates at the step's
    /// start and end (`w0`, `w1`: the held rate when the gyro is out, then
    /// `rate_var` ((rad/s)²) is the held rate's uncertainty instead of the
    /// gyro's noise).
    pub fn predict(&mut self, w0: &Vector3<f64>, w1: &Vector3<f64>, dt: f64, held: bool) {
        self.predict_attitude(w0, w1, dt, held);
        self.propagate_covariance();
    }

    /// [`Self::predict`]'s attitude, with the attitude variances
    /// ([`Self::theta_var`]) computed alone; the covariance's propagation,
    /// F P Fᵀ + Q, is left to [`Self::propagate_covariance`], which every
    /// other method that reads or changes the state makes first. The same
    /// operations on the same numbers in the same order, only later: what
    /// a step waits for is the attitude.
    pub fn predict_attitude(&mut self, w0: &Vector3<f64>, w1: &Vector3<f64>, dt: f64, held: bool) {
        self.propagate_covariance();
        if !(self.initialised && dt.is_finite() && dt > 0.0) {
            return;
        }
        let th = self.theta();
        let w = (w0 + w1) * 0.5;
        let trig = EulerTrig::of(&th);
        let j = trig.jp();
        let th1 = th + j * w * dt;
        if !th1.iter().all(|x| x.is_finite()) {
            self.reset();
            return;
        }
        // F's attitude rows: A = I + dt ∂(J_p ω)/∂θ, B = −dt J_p
        let a = Matrix3::identity() + d_jp_omega_d_theta_at(&trig, &w) * dt;
        let b = if held { Matrix3::zeros() } else { -j * dt };
        let n = self.noise;
        let q_rate = if held {
            n.gyro_psd.max(1e-6) * 1e3
        } else {
            n.gyro_psd
        };
        let q_theta = j * j.transpose() * (q_rate * dt) + Matrix3::identity() * Q_FLOOR;
        let mut pr = Propagation {
            a,
            b,
            q_theta,
            q_bias: n.gyro_bias_walk_psd * dt,
            theta_var: Vector3::zeros(),
        };
        pr.theta_var = pr.theta_var_of(&self.p);
        self.pending = Some(pr);
        self.x.fixed_rows_mut::<3>(TH).copy_from(&th1);
        self.tidy_state();
    }

    /// The last prediction's F P Fᵀ + Q, if not made yet (else nothing):
    /// in blocks, only the attitude rows and columns change. A covariance
    /// that is not finite (finite readings and the bounds on P do not make
    /// one) starts the filter afresh, as in the prediction before.
    pub fn propagate_covariance(&mut self) {
        let Some(pr) = self.pending.take() else {
            return;
        };
        let (a, b) = (pr.a, pr.b);
        let pt = self.p.fixed_rows::<3>(TH).into_owned(); // 3×6
        let pb = self.p.fixed_rows::<3>(BG).into_owned();
        let mt = a * pt + b * pb; // the attitude rows of F P
        let mut m = self.p;
        m.fixed_rows_mut::<3>(TH).copy_from(&mt);
        let ct = m.fixed_columns::<3>(TH).into_owned(); // 6×3
        let cb = m.fixed_columns::<3>(BG).into_owned();
        let nt = ct * a.transpose() + cb * b.transpose();
        m.fixed_columns_mut::<3>(TH).copy_from(&nt);
        let mut blk = m.fixed_view::<3, 3>(TH, TH).into_owned();
        blk += pr.q_theta;
        m.fixed_view_mut::<3, 3>(TH, TH).copy_from(&blk);
        for i in 0..3 {
            m[(BG + i, BG + i)] += pr.q_bias;
        }
        if !finite(&m) {
            self.reset();
            return;
        }
        self.p = m;
        self.tidy_covariance();
    }

    /// The carrier accelerometer `f` (in {O}, mounted at `c`), with the
    /// rate and angular acceleration of {O}.
    pub fn update_accel_o(
        &mut self,
        f: &Vector3<f64>,
        omega: &Vector3<f64>,
        alpha: &Vector3<f64>,
        c: &Vector3<f64>,
    ) -> Update {
        let l = lever(omega, alpha, c);
        let var = self.noise.accel_o_var;
        self.update_accel(f, &Matrix3::identity(), (f - l).norm(), &l, var)
    }

    /// The platform accelerometer `f` (in {P}, at the joint centre `p`,
    /// in {O}) with the relative attitude `r` ({P} → {O}), and the carrier
    /// accelerometer `f_o` that gives the specific force's magnitude.
    #[allow(clippy::too_many_arguments)]
    pub fn update_accel_p(
        &mut self,
        f: &Vector3<f64>,
        r: &Matrix3<f64>,
        f_o: &Vector3<f64>,
        omega: &Vector3<f64>,
        alpha: &Vector3<f64>,
        c: &Vector3<f64>,
        p: &Vector3<f64>,
    ) -> Update {
        let s = (f_o - lever(omega, alpha, c)).norm();
        let var = self.noise.accel_p_var;
        self.update_accel(f, &r.transpose(), s, &lever(omega, alpha, p), var)
    }

    /// An accelerometer reading `f = rt (s v + l) + noise` (`rt`: {O} to
    /// the sensor's frame, `l` its lever arm's acceleration in {O}, `var`
    /// its own variance per axis).
    fn update_accel(
        &mut self,
        f: &Vector3<f64>,
        rt: &Matrix3<f64>,
        s: f64,
        l: &Vector3<f64>,
        var: f64,
    ) -> Update {
        self.propagate_covariance();
        if !self.initialised {
            return Update::Invalid;
        }
        let (v, dv) = up_in_body(&self.theta());
        let res = f - rt * (v * s + l);
        let vs = rt * v;
        let cov = Matrix3::identity() * (var + self.noise.horizontal_var)
            + vs * vs.transpose() * self.noise.vertical_var;
        self.fuse(&res, &(rt * dv * s), &cov, GATE_3)
    }

    /// A heading sample `psi` (rad): the yaw of {O} in {S}, with the
    /// variance `var` (rad²) its source states (the data sheet's when
    /// that is larger).
    pub fn update_heading(&mut self, psi: f64, var: f64) -> Update {
        self.propagate_covariance();
        if !self.initialised || !psi.is_finite() || !var.is_finite() {
            return Update::Invalid;
        }
        let var = var.max(self.noise.heading_var).max(1e-12);
        let r = wrap_pi(psi - self.x[2]);
        let s = self.p[(2, 2)] + var;
        self.nis = r * r / s;
        if self.nis > GATE_1 && self.p[(2, 2)] < 0.1 {
            return Update::Gated;
        }
        let k = self.p.column(2) / s;
        let hp = self.p.row(2).into_owned();
        let p = self.p - k * hp;
        let x = self.x + k * r;
        if !(finite(&p) && x.iter().all(|v| v.is_finite())) {
            return Update::Invalid;
        }
        self.p = (p + p.transpose()) * 0.5;
        self.x = x;
        self.tidy();
        Update::Fused
    }

    /// The update with residual `r`, of covariance `cov`, whose Jacobian
    /// is `h_th` in the attitude's columns and 0 in the bias's (an
    /// accelerometer sees the tilt, not the gyro bias): `P Hᵀ` and
    /// `H P Hᵀ` take only those columns.
    fn fuse(
        &mut self,
        r: &Vector3<f64>,
        h_th: &Matrix3<f64>,
        cov: &Matrix3<f64>,
        gate: f64,
    ) -> Update {
        let ph: Gain = self.p.fixed_columns::<3>(TH) * h_th.transpose();
        let s = h_th * ph.fixed_rows::<3>(TH) + cov;
        let Some(chol) = Chol3::new(&s) else {
            return Update::Invalid;
        };
        let nis = r.dot(&chol.solve(r));
        if !nis.is_finite() {
            return Update::Invalid;
        }
        self.nis = nis;
        if nis > gate {
            return Update::Gated;
        }
        // K = P Hᵀ S⁻¹ = (S⁻¹ H P)ᵀ
        let k: Gain = chol.solve(&ph.transpose()).transpose();
        let x = self.x + k * r;
        let p = self.p - k * ph.transpose();
        if !(finite(&p) && x.iter().all(|v| v.is_finite())) {
            return Update::Invalid;
        }
        self.p = (p + p.transpose()) * 0.5;
        self.x = x;
        self.tidy();
        Update::Fused
    }

    /// Angles wrapped and clamped, the bias clamped, variances bounded.
    fn tidy(&mut self) {
        self.tidy_state();
        self.tidy_covariance();
    }

    /// Angles wrapped and clamped, the bias clamped.
    fn tidy_state(&mut self) {
        self.x[0] = wrap_pi(self.x[0]);
        self.x[1] = self.x[1].clamp(-PITCH_LIMIT, PITCH_LIMIT);
        self.x[2] = wrap_pi(self.x[2]);
        let gl = self.noise.gyro_bias_limit;
        for i in 0..3 {
            self.x[BG + i] = self.x[BG + i].clamp(-gl, gl);
        }
    }

    /// Each variance above [`P_MAX`] brought down to it, its row and
    /// column scaled with it.
    fn tidy_covariance(&mut self) {
        for i in 0..N {
            if self.p[(i, i)] > P_MAX {
                let k = bound_factor(self.p[(i, i)]);
                for j in 0..N {
                    self.p[(i, j)] *= k;
                    self.p[(j, i)] *= k;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use platform::rotation::rotation;

    fn noise() -> CarrierNoise {
        CarrierNoise {
            gyro_psd: 1e-8,
            gyro_bias_walk_psd: 1e-12,
            accel_o_var: 1e-3,
            accel_p_var: 1e-3,
            horizontal_var: 1e-3,
            vertical_var: 1.0,
            gyro_bias0_var: 1e-6,
            accel_bias0_var: 1e-8,
            heading_var: 1e-5,
            yaw0_var: 0.0,
            tilt0_var: 0.0,
            gyro_bias_limit: 0.1,
        }
    }

    #[test]
    fn up_in_body_is_the_third_row_and_its_derivative() {
        let th = Vector3::new(0.3, -0.2, 0.7);
        let (v, d) = up_in_body(&th);
        assert_relative_eq!(v, rotation(&th).transpose() * Vector3::z(), epsilon = 1e-14);
        let h = 1e-7;
        for k in 0..3 {
            let mut tp = th;
            tp[k] += h;
            let mut tm = th;
            tm[k] -= h;
            let fd = (up_in_body(&tp).0 - up_in_body(&tm).0) / (2.0 * h);
            assert_relative_eq!(d.column(k).into_owned(), fd, epsilon = 1e-8);
        }
    }

    /// A level, still carrier with a tilted start converges to level, and a
    /// horizontal gyro bias is learnt from the accelerometer.
    #[test]
    fn tilt_and_horizontal_gyro_bias_converge() {
        let mut f = CarrierEkf::new(noise());
        f.init(0.01, -0.01);
        let bias = Vector3::new(0.002, -0.001, 0.0);
        let g = Vector3::new(0.0, 0.0, 9.8);
        let z = Vector3::zeros();
        for _ in 0..60_000 {
            let w = f.rate(&bias);
            f.predict(&w, &w, 1e-3, false);
            assert_eq!(f.update_accel_o(&g, &z, &z, &z), Update::Fused);
        }
        assert!(f.theta().xy().norm() < 1e-5, "{}", f.theta());
        assert_relative_eq!(f.gyro_bias().xy(), bias.xy(), epsilon = 2e-5);
    }

    /// Heave changes the specific force's length only: it never tilts the
    /// estimate.
    #[test]
    fn heave_does_not_tilt_the_vertical() {
        let mut f = CarrierEkf::new(noise());
        f.init(0.0, 0.0);
        let z = Vector3::zeros();
        for k in 0..5000 {
            let heave = 3.0 * (k as f64 * 2e-3).sin();
            f.predict(&z, &z, 1e-3, false);
            f.update_accel_o(&Vector3::new(0.0, 0.0, 9.8 + heave), &z, &z, &z);
        }
        assert!(f.theta().norm() < 1e-9, "{}", f.theta());
    }

    #[test]
    fn a_jump_is_gated_and_heading_wraps() {
        let mut f = CarrierEkf::new(CarrierNoise {
            yaw0_var: 10.0,
            ..noise()
        });
        f.init(0.0, 0.0);
        let z = Vector3::zeros();
        for _ in 0..100 {
            f.predict(&z, &z, 1e-3, false);
            f.update_accel_o(&Vector3::new(0.0, 0.0, 9.8), &z, &z, &z);
        }
        assert_eq!(
            f.update_accel_o(&Vector3::new(5.0, 0.0, 9.8), &z, &z, &z),
            Update::Gated
        );
        let near_pi = core::f64::consts::PI - 5e-4;
        assert_eq!(f.update_heading(near_pi, 0.0), Update::Fused);
        assert!((f.theta().z - near_pi).abs() < 1e-3, "{}", f.theta());
        // across ±π: the shorter way
        assert_eq!(f.update_heading(-near_pi, 0.0), Update::Fused);
        assert!(f.theta().z.abs() > near_pi - 1e-3, "{}", f.theta().z);
        // a heading far from a converged yaw is a jump
        assert_eq!(f.update_heading(1.0, 0.0), Update::Gated);
        assert_eq!(f.update_heading(f64::NAN, 0.0), Update::Invalid);
    }

    proptest::proptest! {
        /// The prediction with its covariance propagated at once, and the
        /// attitude first with the propagation left for later: the same
        /// filter to the bit, and the attitude variances published in
        /// between are the ones the propagation then makes (variances
        /// above the bound included).
        #[test]
        fn the_propagation_left_for_later_is_the_same(
            th in proptest::array::uniform3(-1.2f64..1.2),
            bias in proptest::array::uniform3(-0.05f64..0.05),
            l in proptest::array::uniform32(-3.0f64..3.0),
            big in proptest::bool::ANY,
            w0 in proptest::array::uniform3(-1.0f64..1.0),
            w1 in proptest::array::uniform3(-1.0f64..1.0),
            dt in 1e-4f64..0.05,
            held in proptest::bool::ANY,
        ) {
            let mut f = CarrierEkf::new(noise());
            f.init(th[0], th[1]);
            f.x.fixed_rows_mut::<3>(TH).copy_from(&Vector3::from(th));
            f.x.fixed_rows_mut::<3>(BG).copy_from(&Vector3::from(bias));
            // a covariance L Lᵀ, some of it beyond the bound
            let mut lo = Mat::zeros();
            for (k, v) in l.iter().take(21).enumerate() {
                let (i, j) = TRIANGLE[k];
                lo[(i, j)] = if big && i == j { v * 20.0 } else { *v * 0.1 };
            }
            f.p = lo * lo.transpose();
            let (w0, w1) = (Vector3::from(w0), Vector3::from(w1));
            let mut at_once = f;
            at_once.predict(&w0, &w1, dt, held);
            let mut later = f;
            later.predict_attitude(&w0, &w1, dt, held);
            let var = later.theta_var();
            proptest::prop_assert_eq!(later.theta(), at_once.theta());
            later.propagate_covariance();
            proptest::prop_assert_eq!(later, at_once);
            let bits = |v: Vector3<f64>| v.map(f64::to_bits);
            proptest::prop_assert_eq!(bits(var), bits(at_once.theta_var()));
        }
    }

    /// (row, column) of the 21 elements of a 6×6 lower triangle.
    const TRIANGLE: [(usize, usize); 21] = {
        let mut t = [(0, 0); 21];
        let mut k = 0;
        let mut i = 0;
        while i < 6 {
            let mut j = 0;
            while j <= i {
                t[k] = (i, j);
                k += 1;
                j += 1;
            }
            i += 1;
        }
        t
    };
}
