//! The catamaran's motion in waves (`docs/model.md` R6): roll, pitch and heave
//! as sinusoids, with exact rates and accelerations; and its heading: a
//! steady turn plus a yaw oscillation (both off in the paper's sea state).

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::dynamics::CarrierState;
use crate::params::ParamError;
use crate::rotation::{body_rate_and_accel, rotation};

/// Launch-file section `[catamaran]`. Angles in degrees at this edge.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CatamaranParams {
    /// Off: the carrier is level and fixed (the paper's set-up without M_s).
    pub enabled: bool,
    /// Roll amplitude (deg), about X of {O}.
    pub roll_amplitude_deg: f64,
    /// Roll angular frequency (rad/s).
    pub roll_freq_rad_s: f64,
    /// Roll phase (rad).
    pub roll_phase_rad: f64,
    /// Pitch amplitude (deg), about Y of {O}.
    pub pitch_amplitude_deg: f64,
    /// Pitch angular frequency (rad/s).
    pub pitch_freq_rad_s: f64,
    /// Pitch phase (rad).
    pub pitch_phase_rad: f64,
    /// Heave amplitude (m), along Z of {S}.
    pub heave_amplitude_m: f64,
    /// Heave angular frequency (rad/s).
    pub heave_freq_rad_s: f64,
    /// Heave phase (rad).
    pub heave_phase_rad: f64,
    /// Yaw (heading) oscillation amplitude (deg), about Z of {O}; 0 in the
    /// paper's sea state.
    pub yaw_amplitude_deg: f64,
    /// Yaw oscillation angular frequency (rad/s).
    pub yaw_freq_rad_s: f64,
    /// Yaw oscillation phase (rad).
    pub yaw_phase_rad: f64,
    /// A steady turn (deg/s): the heading changes at this rate; 0 = a
    /// straight course.
    pub turn_rate_deg_s: f64,
}

impl Default for CatamaranParams {
    fn default() -> Self {
        CatamaranParams {
            enabled: true,
            roll_amplitude_deg: 3.0,
            roll_freq_rad_s: 1.9,
            roll_phase_rad: 0.0,
            pitch_amplitude_deg: 2.0,
            pitch_freq_rad_s: 2.4,
            pitch_phase_rad: 0.7,
            heave_amplitude_m: 0.10,
            heave_freq_rad_s: 2.2,
            heave_phase_rad: 1.3,
            yaw_amplitude_deg: 0.0,
            yaw_freq_rad_s: 0.3,
            yaw_phase_rad: 0.0,
            turn_rate_deg_s: 0.0,
        }
    }
}

impl CatamaranParams {
    /// Refuse values that make no sense, naming the key.
    pub fn validate(&self) -> Result<(), ParamError> {
        let fields = [
            (
                "catamaran.roll_amplitude_deg",
                self.roll_amplitude_deg,
                30.0,
            ),
            (
                "catamaran.pitch_amplitude_deg",
                self.pitch_amplitude_deg,
                30.0,
            ),
            ("catamaran.heave_amplitude_m", self.heave_amplitude_m, 5.0),
            ("catamaran.roll_freq_rad_s", self.roll_freq_rad_s, 50.0),
            ("catamaran.pitch_freq_rad_s", self.pitch_freq_rad_s, 50.0),
            ("catamaran.heave_freq_rad_s", self.heave_freq_rad_s, 50.0),
            ("catamaran.yaw_amplitude_deg", self.yaw_amplitude_deg, 90.0),
            ("catamaran.yaw_freq_rad_s", self.yaw_freq_rad_s, 50.0),
        ];
        for (key, v, max) in fields {
            if !(v.is_finite() && (0.0..=max).contains(&v)) {
                return Err(ParamError::new(key, format!("must be in [0, {max}]")));
            }
        }
        for (key, v) in [
            ("catamaran.roll_phase_rad", self.roll_phase_rad),
            ("catamaran.pitch_phase_rad", self.pitch_phase_rad),
            ("catamaran.heave_phase_rad", self.heave_phase_rad),
            ("catamaran.yaw_phase_rad", self.yaw_phase_rad),
        ] {
            if !v.is_finite() {
                return Err(ParamError::new(key, "must be finite"));
            }
        }
        if !(self.turn_rate_deg_s.is_finite() && self.turn_rate_deg_s.abs() <= 30.0) {
            return Err(ParamError::new(
                "catamaran.turn_rate_deg_s",
                "must be in [-30, 30] deg/s",
            ));
        }
        Ok(())
    }
}

/// The catamaran's state at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CatamaranState {
    /// Attitude of {O} in {S}, Z-Y-X Euler angles [roll, pitch, yaw] (rad).
    pub theta_o: Vector3<f64>,
    /// Rotation {O} → {S}.
    pub r_so: Matrix3<f64>,
    /// What an IMU at O measures, exactly.
    pub carrier: CarrierState,
    /// Acceleration of O in {S} (m/s²).
    pub accel_o_s: Vector3<f64>,
}

/// The catamaran motion generator.
#[derive(Debug, Clone, PartialEq)]
pub struct Catamaran {
    p: CatamaranParams,
    g: f64,
}

impl Catamaran {
    /// A generator for `p`, under gravity `g` (m/s²; the platform's).
    pub fn new(p: CatamaranParams, g: f64) -> Self {
        Catamaran { p, g }
    }

    /// The parameters.
    pub fn params(&self) -> &CatamaranParams {
        &self.p
    }

    /// The state at time `t` (s).
    pub fn state(&self, t: f64) -> CatamaranState {
        let p = &self.p;
        let g = self.g;
        if !p.enabled {
            return CatamaranState {
                theta_o: Vector3::zeros(),
                r_so: Matrix3::identity(),
                carrier: CarrierState::level(g),
                accel_o_s: Vector3::zeros(),
            };
        }
        let sine = |amp: f64, w: f64, ph: f64| {
            let (s, c) = (w * t + ph).sin_cos();
            (amp * s, amp * w * c, -amp * w * w * s)
        };
        let (r, rd, rdd) = sine(
            p.roll_amplitude_deg.to_radians(),
            p.roll_freq_rad_s,
            p.roll_phase_rad,
        );
        let (q, qd, qdd) = sine(
            p.pitch_amplitude_deg.to_radians(),
            p.pitch_freq_rad_s,
            p.pitch_phase_rad,
        );
        let (_, _, zdd) = sine(p.heave_amplitude_m, p.heave_freq_rad_s, p.heave_phase_rad);
        let (y, yd, ydd) = sine(
            p.yaw_amplitude_deg.to_radians(),
            p.yaw_freq_rad_s,
            p.yaw_phase_rad,
        );
        let turn = p.turn_rate_deg_s.to_radians();
        let yaw = crate::rotation::wrap_pi(y + turn * t);
        let theta_o = Vector3::new(r, q, yaw);
        let (omega_o, alpha_o) = body_rate_and_accel(
            &theta_o,
            &Vector3::new(rd, qd, yd + turn),
            &Vector3::new(rdd, qdd, ydd),
        );
        let r_so = rotation(&theta_o);
        let accel_o_s = Vector3::new(0.0, 0.0, zdd);
        let g_s = Vector3::new(0.0, 0.0, -g);
        CatamaranState {
            theta_o,
            r_so,
            carrier: CarrierState {
                omega_o,
                alpha_o,
                specific_force_o: r_so.transpose() * (accel_o_s - g_s),
            },
            accel_o_s,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rotation::skew;
    use approx::assert_relative_eq;

    #[test]
    fn rates_match_finite_differences() {
        let c = Catamaran::new(CatamaranParams::default(), 9.8);
        for k in 0..40 {
            let t = 0.213 * k as f64;
            let h = 1e-6;
            let s = c.state(t);
            // Ṙ_SO = R_SO [ω_o]×
            let rdot = (c.state(t + h).r_so - c.state(t - h).r_so) / (2.0 * h);
            assert_relative_eq!(rdot, s.r_so * skew(&s.carrier.omega_o), epsilon = 1e-8);
            let wdot =
                (c.state(t + h).carrier.omega_o - c.state(t - h).carrier.omega_o) / (2.0 * h);
            assert_relative_eq!(wdot, s.carrier.alpha_o, epsilon = 1e-7);
        }
    }
}
