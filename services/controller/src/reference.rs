//! The reference generator: the paper's Sim 1 (`sine`, Eq. 53) and Sim 2
//! (`step`, Eq. 54), `hold`, and `world-hold` (hold the camera fixed in {S}
//! while the catamaran moves: `docs/model.md`, "Beyond the paper").

use nalgebra::Vector3;
use platform::params::ParamError;
use platform::rotation::{euler_from_rotation, euler_rate_and_accel, rotation};
use platform::v3;
use serde::{Deserialize, Serialize};

/// Which reference to follow.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Scenario {
    /// Eq. 53: α = A cos t, β = A cos πt, γ = A cos(πt/2).
    Sine,
    /// Eq. 54: a step from `step_from_deg` to `step_to_deg` at `step_time_s`.
    Step,
    /// Hold `hold_deg` relative to the catamaran.
    Hold,
    /// Hold `hold_deg` in the world frame {S} while the catamaran moves.
    WorldHold,
}

impl Scenario {
    /// The launch-file spelling.
    pub fn name(&self) -> &'static str {
        match self {
            Scenario::Sine => "sine",
            Scenario::Step => "step",
            Scenario::Hold => "hold",
            Scenario::WorldHold => "world-hold",
        }
    }
}

/// How a step is shaped before the controller sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Shaping {
    /// The literal step of Eq. 54.
    None,
    /// A minimum-jerk transition (10τ³ − 15τ⁴ + 6τ⁵) over `transition_s`:
    /// continuous attitude, rate and acceleration.
    MinJerk,
}

/// Launch-file section `[reference]` (degrees at this edge).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReferenceConfig {
    pub scenario: Scenario,
    /// Amplitude A of the sine scenario (deg).
    pub amplitude_deg: f64,
    /// Time of the step (s).
    pub step_time_s: f64,
    /// Attitude before the step (deg).
    pub step_from_deg: [f64; 3],
    /// Attitude after the step (deg).
    pub step_to_deg: [f64; 3],
    /// Shaping of the step.
    pub shaping: Shaping,
    /// Duration of the shaped transition (s).
    pub transition_s: f64,
    /// The attitude of `hold` (relative to {O}) and `world-hold` (in {S}) (deg).
    pub hold_deg: [f64; 3],
}

impl Default for ReferenceConfig {
    fn default() -> Self {
        ReferenceConfig {
            scenario: Scenario::Sine,
            amplitude_deg: 5.0,
            step_time_s: 2.0,
            step_from_deg: [0.0; 3],
            step_to_deg: [5.0; 3],
            shaping: Shaping::None,
            transition_s: 0.4,
            hold_deg: [0.0; 3],
        }
    }
}

impl ReferenceConfig {
    /// Refuse values outside the workspace, naming the key.
    pub fn validate(&self) -> Result<(), ParamError> {
        let within = |key: &str, v: &[f64], max: f64| {
            if v.iter().all(|x| x.is_finite() && x.abs() <= max) {
                Ok(())
            } else {
                Err(ParamError::new(
                    key,
                    format!("each angle must be in [-{max}, {max}] deg"),
                ))
            }
        };
        within("reference.amplitude_deg", &[self.amplitude_deg], 20.0)?;
        within("reference.step_from_deg", &self.step_from_deg, 20.0)?;
        within("reference.step_to_deg", &self.step_to_deg, 20.0)?;
        within("reference.hold_deg", &self.hold_deg, 20.0)?;
        if !(self.step_time_s.is_finite() && self.step_time_s >= 0.0) {
            return Err(ParamError::new("reference.step_time_s", "must be >= 0 s"));
        }
        if !(self.transition_s.is_finite() && (0.001..=10.0).contains(&self.transition_s)) {
            return Err(ParamError::new(
                "reference.transition_s",
                "must be in [0.001, 10] s",
            ));
        }
        Ok(())
    }
}

/// The reference of one instant, relative to {O} (rad, rad/s, rad/s²).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ref {
    pub theta_d: Vector3<f64>,
    pub theta_d_dot: Vector3<f64>,
    pub theta_d_ddot: Vector3<f64>,
}

/// What the world-hold reference needs of the estimator: the catamaran's
/// attitude in {S}, rate and angular acceleration in {O}.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CarrierAttitude {
    pub theta_o: Vector3<f64>,
    pub omega_o: Vector3<f64>,
    pub alpha_o: Vector3<f64>,
}

/// The reference generator.
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    cfg: ReferenceConfig,
}

impl Reference {
    /// A generator for `cfg`.
    pub fn new(cfg: &ReferenceConfig) -> Self {
        Reference { cfg: cfg.clone() }
    }

    /// The configuration.
    pub fn config(&self) -> &ReferenceConfig {
        &self.cfg
    }

    /// The reference at scenario time `t` (s).
    pub fn at(&self, t: f64, carrier: &CarrierAttitude) -> Ref {
        let c = &self.cfg;
        let d = |v: [f64; 3]| v3(v).map(f64::to_radians);
        match c.scenario {
            Scenario::Sine => sine_ref(c.amplitude_deg.to_radians(), t),
            Scenario::Step => {
                let (from, to) = (d(c.step_from_deg), d(c.step_to_deg));
                let zero = Vector3::zeros();
                match c.shaping {
                    Shaping::None => Ref {
                        theta_d: if t < c.step_time_s { from } else { to },
                        theta_d_dot: zero,
                        theta_d_ddot: zero,
                    },
                    Shaping::MinJerk => {
                        let tt = c.transition_s;
                        let tau = ((t - c.step_time_s) / tt).clamp(0.0, 1.0);
                        let (s, sd, sdd) = if t <= c.step_time_s || tau >= 1.0 {
                            (if tau >= 1.0 { 1.0 } else { 0.0 }, 0.0, 0.0)
                        } else {
                            let (t2, t3) = (tau * tau, tau * tau * tau);
                            (
                                10.0 * t3 - 15.0 * t3 * tau + 6.0 * t3 * t2,
                                (30.0 * t2 - 60.0 * t3 + 30.0 * t2 * t2) / tt,
                                (60.0 * tau - 180.0 * t2 + 120.0 * t3) / (tt * tt),
                            )
                        };
                        let delta = to - from;
                        Ref {
                            theta_d: from + delta * s,
                            theta_d_dot: delta * sd,
                            theta_d_ddot: delta * sdd,
                        }
                    }
                }
            }
            Scenario::Hold => Ref {
                theta_d: d(c.hold_deg),
                theta_d_dot: Vector3::zeros(),
                theta_d_ddot: Vector3::zeros(),
            },
            Scenario::WorldHold => world_hold_ref(&d(c.hold_deg), carrier),
        }
    }
}

/// Eq. 53 with amplitude `a` (rad) at time `t` (s): α = a cos t,
/// β = a cos πt, γ = a cos(πt/2), with its exact derivatives.
pub fn sine_ref(a: f64, t: f64) -> Ref {
    let pi = core::f64::consts::PI;
    let w = Vector3::new(1.0, pi, pi / 2.0);
    let (mut th, mut thd, mut thdd) = (Vector3::zeros(), Vector3::zeros(), Vector3::zeros());
    for i in 0..3 {
        let (s, co) = (w[i] * t).sin_cos();
        th[i] = a * co;
        thd[i] = -a * w[i] * s;
        thdd[i] = -a * w[i] * w[i] * co;
    }
    Ref {
        theta_d: th,
        theta_d_dot: thd,
        theta_d_ddot: thdd,
    }
}

/// The reference relative to {O} that holds the camera at `target` (Z-Y-X
/// Euler angles in {S}, rad) while the catamaran moves as `carrier` says.
pub fn world_hold_ref(target: &Vector3<f64>, carrier: &CarrierAttitude) -> Ref {
    // R_d fixed in {S}; relative to {O}: Q = R_SOᵀ R_d, whose body
    // rate is −Qᵀ ω_o and body acceleration −Qᵀ α_o.
    let r_d = rotation(target);
    let r_so = rotation(&carrier.theta_o);
    let q = r_so.transpose() * r_d;
    let theta_d = euler_from_rotation(&q);
    let w = -(q.transpose() * carrier.omega_o);
    let wd = -(q.transpose() * carrier.alpha_o);
    let (theta_d_dot, theta_d_ddot) = euler_rate_and_accel(&theta_d, &w, &wd);
    Ref {
        theta_d,
        theta_d_dot,
        theta_d_ddot,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn still() -> CarrierAttitude {
        CarrierAttitude {
            theta_o: Vector3::zeros(),
            omega_o: Vector3::zeros(),
            alpha_o: Vector3::zeros(),
        }
    }

    #[test]
    fn sine_matches_eq53_and_its_derivatives() {
        let r = Reference::new(&ReferenceConfig::default());
        let t = 1.3;
        let x = r.at(t, &still());
        assert_relative_eq!(x.theta_d.x, 5f64.to_radians() * t.cos(), epsilon = 1e-15);
        let h = 1e-6;
        let fd = (r.at(t + h, &still()).theta_d - r.at(t - h, &still()).theta_d) / (2.0 * h);
        assert_relative_eq!(fd, x.theta_d_dot, epsilon = 1e-8);
        let fdd =
            (r.at(t + h, &still()).theta_d_dot - r.at(t - h, &still()).theta_d_dot) / (2.0 * h);
        assert_relative_eq!(fdd, x.theta_d_ddot, epsilon = 1e-7);
    }

    #[test]
    fn min_jerk_step_is_smooth_and_arrives() {
        let cfg = ReferenceConfig {
            scenario: Scenario::Step,
            shaping: Shaping::MinJerk,
            ..Default::default()
        };
        let r = Reference::new(&cfg);
        assert_eq!(r.at(1.99, &still()).theta_d, Vector3::zeros());
        assert_relative_eq!(
            r.at(2.4, &still()).theta_d,
            Vector3::repeat(5f64.to_radians()),
            epsilon = 1e-12
        );
        let t = 2.13;
        let h = 1e-6;
        let fd = (r.at(t + h, &still()).theta_d - r.at(t - h, &still()).theta_d) / (2.0 * h);
        assert_relative_eq!(fd, r.at(t, &still()).theta_d_dot, epsilon = 1e-7);
    }

    #[test]
    fn world_hold_cancels_the_carrier() {
        let cfg = ReferenceConfig {
            scenario: Scenario::WorldHold,
            hold_deg: [1.0, -2.0, 0.5],
            ..Default::default()
        };
        let r = Reference::new(&cfg);
        let cat = platform::catamaran::Catamaran::new(Default::default(), 9.8);
        for k in 0..20 {
            let t = 0.31 * k as f64;
            let s = cat.state(t);
            let ca = CarrierAttitude {
                theta_o: s.theta_o,
                omega_o: s.carrier.omega_o,
                alpha_o: s.carrier.alpha_o,
            };
            let x = r.at(t, &ca);
            // the camera in {S} is the held attitude
            let cam = s.r_so * rotation(&x.theta_d);
            assert_relative_eq!(
                cam,
                rotation(&v3(cfg.hold_deg).map(f64::to_radians)),
                epsilon = 1e-12
            );
            // and the rates are the derivative of θ_d
            let h = 1e-6;
            let at = |t: f64| {
                let s = cat.state(t);
                r.at(
                    t,
                    &CarrierAttitude {
                        theta_o: s.theta_o,
                        omega_o: s.carrier.omega_o,
                        alpha_o: s.carrier.alpha_o,
                    },
                )
            };
            assert_relative_eq!(
                (at(t + h).theta_d - at(t - h).theta_d) / (2.0 * h),
                x.theta_d_dot,
                epsilon = 1e-7
            );
            assert_relative_eq!(
                (at(t + h).theta_d_dot - at(t - h).theta_d_dot) / (2.0 * h),
                x.theta_d_ddot,
                epsilon = 1e-6
            );
        }
    }
}
