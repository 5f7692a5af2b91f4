//! The estimator's own checks of its sensors, beyond what the sensor stage
//! sees in a channel alone (non-finite, out of range, stuck, silent):
//! what one sensor says against the others.
//!
//! - [`EncoderRate`]: the platform's rate relative to the catamaran from
//!   the encoders alone (an α-β tracker of the forward-kinematics
//!   attitude). It stands in for a gyro that is out, and it is the third
//!   witness the gyros are checked against.
//! - [`EncoderGate`]: each cable's length against the length the predicted
//!   attitude gives. One cable far off while the other three agree is an
//!   encoder that jumped (or stuck while the platform moves): the attitude
//!   is found from the other three.
//! - [`PairMonitor`]: two sensors of one quantity against each other. The
//!   platform gyro minus the carrier gyro (rotated into {P}) must be the
//!   encoders' relative rate; the platform accelerometer minus the carrier
//!   accelerometer (rotated, lever arms removed) must be their slowly
//!   learnt bias difference. A persistent difference is a sensor that
//!   jumped; which of the two, the difference cannot tell (it changes the
//!   same way for a jump `e` of the one and `−R e` of the other):
//!   [`crate::attribution`] finds out.
//! - [`HeadingWatch`]: a heading source that falls silent or repeats
//!   itself bit for bit.
//!
//! All of them are fixed-size, allocate nothing and never panic.

use nalgebra::{Vector3, Vector4};
use platform::rotation::EulerTrig;

use crate::carrier::Tracker;

/// The encoders' rate of {P} relative to {O}, in {P}: α-β trackers of the
/// three Euler angles (θ̈ white, intensity `q`) from forward kinematics of
/// variance `r` per axis, then ω_p = J_p(θ)⁻¹ θ̇.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EncoderRate {
    tracker: Tracker,
    theta: Vector3<f64>,
    theta_dot: Vector3<f64>,
    /// Consecutive cycles tracked since the last (re)start.
    warm: u32,
}

/// Cycles after a (re)start before the tracker's rate is trusted (its
/// transient from a standing start is over in ~5 time constants of 2 ms).
pub const WARM_CYCLES: u32 = 50;

impl EncoderRate {
    /// A tracker for θ̈ white with intensity `q` (rad²/s³) and attitude
    /// readings of variance `r` (rad²) every `dt`; None when they make no
    /// filter.
    pub fn new(q: f64, r: f64, dt: f64) -> Option<Self> {
        Some(EncoderRate {
            tracker: Tracker::steady(q, r, dt)?,
            theta: Vector3::zeros(),
            theta_dot: Vector3::zeros(),
            warm: 0,
        })
    }

    /// One step of `dt` with the forward-kinematics attitude of this cycle
    /// (None: no solution this cycle, the tracker coasts). A step longer
    /// than 5 cycles (`gap`) starts it again.
    pub fn step(&mut self, theta_fk: Option<&Vector3<f64>>, dt: f64, gap: bool) {
        if gap {
            self.warm = 0;
        }
        match theta_fk {
            Some(th) if self.warm == 0 => {
                self.theta = *th;
                self.theta_dot = Vector3::zeros();
                self.warm = 1;
            }
            Some(th) => {
                let pred = self.theta + self.theta_dot * dt;
                let e = th - pred;
                self.theta = pred + e * self.tracker.g_rate;
                self.theta_dot += e * self.tracker.g_alpha;
                self.warm = self.warm.saturating_add(1);
            }
            None => self.theta += self.theta_dot * dt,
        }
        if !(self.theta.iter().chain(self.theta_dot.iter())).all(|x| x.is_finite()) {
            self.warm = 0;
            self.theta = Vector3::zeros();
            self.theta_dot = Vector3::zeros();
        }
    }

    /// Is the rate trusted (tracked for [`WARM_CYCLES`] since a start)?
    pub fn ready(&self) -> bool {
        self.warm >= WARM_CYCLES
    }

    /// The relative body rate ω_p (rad/s, in {P}) at the attitude `theta`.
    pub fn omega_p(&self, theta: &Vector3<f64>) -> Vector3<f64> {
        self.omega_p_at(&EulerTrig::of(theta))
    }

    /// [`Self::omega_p`] at the attitude whose sines and cosines are `t`.
    pub fn omega_p_at(&self, t: &EulerTrig) -> Vector3<f64> {
        let w = t.jp_inv() * self.theta_dot;
        if w.iter().all(|x| x.is_finite()) {
            w
        } else {
            Vector3::zeros()
        }
    }

    /// The steady-state gains.
    pub fn tracker(&self) -> &Tracker {
        &self.tracker
    }
}

/// How many σ a cable's innovation may reach before it is an outlier.
pub const ENCODER_GATE_SIGMA: f64 = 6.0;
/// The innovation every cable may have whatever its σ (m): the model's
/// and the prediction's rounding; a jump below this is not told apart.
pub const ENCODER_GATE_FLOOR_M: f64 = 2e-5;
/// Cycles in a row a cable must be an outlier before it is reported.
pub const CONFIRM_CYCLES: u32 = 3;

/// The per-cable innovation check of the encoders.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EncoderGate {
    /// Outlier cycles in a row, per cable.
    bad_run: [u32; 4],
    /// Good cycles in a row since the cable was reported, per cable.
    good_run: [u32; 4],
    /// Reported cables (`1 << i`).
    reported: u32,
}

impl EncoderGate {
    /// The cables to leave out this cycle (`1 << i`), from the innovations
    /// `nu` (reading − predicted length, m) and their variances `var` (m²)
    /// of the cables `usable` (`1 << i`). A cable is left out when it
    /// alone is beyond the gate; when several are, none is (the prediction,
    /// not an encoder, is then in doubt). A reported cable stays reported
    /// until it has passed `clear_after` cycles in a row.
    pub fn check(
        &mut self,
        nu: &Vector4<f64>,
        var: &Vector4<f64>,
        usable: u32,
        clear_after: u32,
    ) -> u32 {
        let mut out = 0u32;
        for i in 0..4 {
            let gate = ENCODER_GATE_SIGMA * var[i].max(0.0).sqrt() + ENCODER_GATE_FLOOR_M;
            // (a NaN innovation is an outlier too)
            let within = nu[i].abs() <= gate;
            if usable & (1 << i) != 0 && !within {
                out |= 1 << i;
            }
        }
        if out.count_ones() != 1 {
            out = 0;
        }
        for i in 0..4 {
            let bit = 1 << i;
            if out & bit != 0 {
                self.bad_run[i] = self.bad_run[i].saturating_add(1);
                self.good_run[i] = 0;
                if self.bad_run[i] >= CONFIRM_CYCLES {
                    self.reported |= bit;
                }
            } else if usable & bit != 0 {
                self.bad_run[i] = 0;
                self.good_run[i] = self.good_run[i].saturating_add(1);
                if self.good_run[i] >= clear_after {
                    self.reported &= !bit;
                }
            }
        }
        out
    }

    /// The cables found faulty (`1 << i`).
    pub fn reported(&self) -> u32 {
        self.reported
    }

    /// Forget everything (a restart of the filter).
    pub fn reset(&mut self) {
        *self = EncoderGate::default();
    }
}

/// The check of a pair of sensors: a residual that is zero-mean noise
/// while both are sound (for the gyros, the attitude filter's innovation
/// as a rate; for the accelerometers, their difference less its slow
/// estimate), low-passed over `tau` and gated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairMonitor {
    /// The low-pass gain per cycle.
    k: f64,
    /// The gate on |ρ̄| per axis (rad/s).
    gate: f64,
    rho: Vector3<f64>,
    over_run: u32,
    under_run: u32,
    disagree: bool,
}

/// Cycles in a row over the gate before the sensors disagree.
pub const DISAGREE_CYCLES: u32 = 5;
/// Cycles in a row under half the gate before they agree again.
pub const AGREE_CYCLES: u32 = 500;

impl PairMonitor {
    /// A monitor low-passing over `tau_s` at `dt`, for sensors of white
    /// noise `sigma_p`, `sigma_o` per sample and a further white noise of
    /// variance `other_var` per sample in the residual (the gyros' case:
    /// the encoders' attitude as a rate), with `floor` on the gate (units
    /// of the residual: rad/s, m/s²).
    pub fn new(
        tau_s: f64,
        dt: f64,
        sigma_p: f64,
        sigma_o: f64,
        other_var: f64,
        floor: f64,
    ) -> Self {
        let k = crate::carrier::lp_gain(dt, tau_s).clamp(1e-6, 1.0);
        // the variance of an exponential average of white noise: σ² k/(2−k)
        let var = (sigma_p * sigma_p + sigma_o * sigma_o + other_var) * k / (2.0 - k);
        PairMonitor {
            k,
            gate: 6.0 * var.max(0.0).sqrt() + floor,
            rho: Vector3::zeros(),
            over_run: 0,
            under_run: 0,
            disagree: false,
        }
    }

    /// One cycle's residual (None: not checkable this cycle, e.g. a gyro
    /// out or the encoder rate not ready; the average restarts). True at
    /// the cycle the sensors begin to disagree.
    pub fn step(&mut self, residual: Option<&Vector3<f64>>) -> bool {
        let Some(r) = residual.filter(|r| r.iter().all(|x| x.is_finite())) else {
            self.rho = Vector3::zeros();
            self.over_run = 0;
            return false;
        };
        self.rho += (r - self.rho) * self.k;
        let m = self.rho.amax();
        let mut onset = false;
        if m > self.gate {
            self.over_run = self.over_run.saturating_add(1);
            self.under_run = 0;
            if self.over_run >= DISAGREE_CYCLES && !self.disagree {
                self.disagree = true;
                onset = true;
            }
        } else {
            self.over_run = 0;
            if m < 0.5 * self.gate {
                self.under_run = self.under_run.saturating_add(1);
                if self.under_run >= AGREE_CYCLES {
                    self.disagree = false;
                }
            }
        }
        onset
    }

    /// Do the sensors disagree?
    pub fn disagree(&self) -> bool {
        self.disagree
    }

    /// Is the averaged residual over the gate now?
    pub fn over_gate(&self) -> bool {
        self.rho.amax() > self.gate
    }

    /// The averaged residual.
    pub fn residual(&self) -> Vector3<f64> {
        self.rho
    }

    /// The gate.
    pub fn gate(&self) -> f64 {
        self.gate
    }

    /// The disagreement is explained (the sensor that jumped is left out):
    /// they agree from now on.
    pub fn resolve(&mut self) {
        self.restart();
        self.disagree = false;
        self.under_run = 0;
    }

    /// Forget the average (a restart of the filter); a disagreement stands.
    pub fn restart(&mut self) {
        self.rho = Vector3::zeros();
        self.over_run = 0;
    }
}

/// The heading source's liveness: silent for longer than the timeout, or
/// the same bits again and again from a source that has noise.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct HeadingWatch {
    /// The cycle of the newest sample received.
    seen: Option<u64>,
    last_bits: u64,
    repeats: u32,
}

/// Bit-identical heading samples in a row that make a noisy source stuck,
/// and heading samples gated out in a row that make it faulty (half a
/// second of a 10 Hz compass).
pub const HEADING_STUCK_SAMPLES: u32 = 5;

impl HeadingWatch {
    /// A sample of `heading_rad` arrived at `cycle`.
    pub fn seen(&mut self, cycle: u64, heading_rad: f64) {
        self.seen = Some(cycle);
        let bits = heading_rad.to_bits();
        if self.repeats > 0 && bits == self.last_bits {
            self.repeats = self.repeats.saturating_add(1);
        } else {
            self.repeats = 1;
            self.last_bits = bits;
        }
    }

    /// Is the source faulty at `cycle`: nothing for `timeout` cycles (from
    /// the start too), or stuck (`noisy`: it states noise, so it cannot
    /// repeat itself)?
    pub fn faulty(&self, cycle: u64, timeout: u64, noisy: bool) -> bool {
        let silent = cycle.saturating_sub(self.seen.unwrap_or(0)) > timeout;
        silent || (noisy && self.repeats >= HEADING_STUCK_SAMPLES)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_encoder_rate_follows_a_turning_platform() {
        let dt = 1e-3;
        let mut e = EncoderRate::new(10.0, 1e-12, dt).unwrap();
        let w = Vector3::new(0.1, -0.2, 0.05);
        for k in 0..200 {
            let th = w * (k as f64 * dt);
            e.step(Some(&th), dt, false);
        }
        assert!(e.ready());
        let th = w * 0.2;
        // at θ, θ̇ = J_p ω: the tracker's θ̇ is w exactly for a ramp
        let omega = e.omega_p(&th);
        let back = platform::rotation::jp(&th) * omega;
        assert!((back - w).amax() < 1e-6, "{back}");
        // a gap starts it again
        e.step(Some(&th), 0.01, true);
        assert!(!e.ready());
        assert!(EncoderRate::new(0.0, 1e-12, dt).is_none());
    }

    #[test]
    fn one_cable_off_is_left_out_several_are_not() {
        let mut g = EncoderGate::default();
        let var = Vector4::repeat(1e-12);
        let ok = Vector4::repeat(1e-6);
        assert_eq!(g.check(&ok, &var, 0xF, 50), 0);
        let one = Vector4::new(1e-6, 1e-3, -1e-6, 0.0);
        for k in 0..CONFIRM_CYCLES {
            assert_eq!(g.check(&one, &var, 0xF, 50), 0b0010);
            assert_eq!(g.reported() != 0, k + 1 >= CONFIRM_CYCLES);
        }
        // a cable already out is not judged
        assert_eq!(g.check(&one, &var, 0b1101, 50), 0);
        let two = Vector4::new(1e-3, 1e-3, 0.0, 0.0);
        assert_eq!(g.check(&two, &var, 0xF, 50), 0);
        // NaN is an outlier
        let nan = Vector4::new(f64::NAN, 0.0, 0.0, 0.0);
        assert_eq!(g.check(&nan, &var, 0xF, 50), 1);
        // reported until it passes long enough
        for _ in 0..50 {
            g.check(&ok, &var, 0xF, 50);
        }
        assert_eq!(g.reported(), 0);
    }

    #[test]
    fn a_gyro_jump_makes_them_disagree_noise_does_not() {
        let mut m = PairMonitor::new(0.02, 1e-3, 2.8e-3, 2.8e-3, 1e-8, 5e-4);
        let mut rng = 12345u64;
        let mut noise = || {
            // a uniform variate of σ ≈ 2.8e-3·√2: enough to test the gate
            rng = rng
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((rng >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.0137
        };
        for _ in 0..20_000 {
            let r = Vector3::new(noise(), noise(), noise());
            assert!(!m.step(Some(&r)));
        }
        assert!(!m.disagree());
        let jump = 0.5f64.to_radians();
        let mut found = None;
        for k in 0..200 {
            let r = Vector3::new(noise() + jump, noise(), noise());
            if m.step(Some(&r)) {
                found = Some(k);
            }
        }
        let k = found.expect("a 0.5°/s jump is found");
        assert!(k < 60, "found after {k} cycles");
        assert!(m.disagree());
        for _ in 0..AGREE_CYCLES + 50 {
            m.step(Some(&Vector3::zeros()));
        }
        assert!(!m.disagree());
        assert!(!m.step(None));
    }

    #[test]
    fn a_heading_source_that_stops_or_sticks_is_faulty() {
        let mut h = HeadingWatch::default();
        assert!(!h.faulty(500, 1000, true));
        assert!(h.faulty(1001, 1000, true));
        for k in 0..10u64 {
            h.seen(k * 100, 0.1 + k as f64 * 1e-3);
        }
        assert!(!h.faulty(950, 1000, true));
        assert!(h.faulty(2000, 1000, true));
        for k in 10..10 + HEADING_STUCK_SAMPLES as u64 {
            h.seen(k * 100, 0.5);
        }
        let now = (9 + HEADING_STUCK_SAMPLES as u64) * 100;
        assert!(h.faulty(now, 1000, true));
        assert!(!h.faulty(now, 1000, false));
    }
}
