//! Launch-file section `[estimator]` and the stage's construction errors.

use platform::params::ParamError;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Why an [`crate::EstimatorStage`] could not be built.
#[derive(Debug, Error, PartialEq)]
pub enum ConfigError {
    /// A parameter (of `[estimator]`, `[platform]` or `[sensors]`) makes no
    /// sense; the error names its dotted key.
    #[error(transparent)]
    Param(#[from] ParamError),
}

/// Launch-file section `[estimator]`. Every field has a default; unknown
/// keys are refused.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EstimatorConfig {
    /// Duration of one hardware cycle (s). The step length is the number of
    /// cycles between consecutive inputs (`header.cycle`) times this; the
    /// default is `shared_types::PERIOD_NS`.
    pub dt_s: f64,
    /// Largest cycle gap taken at face value: a longer gap (a stalled
    /// upstream) is clamped to this many cycles, and a gap of zero or a
    /// backwards jump (a restarted upstream) counts as one cycle.
    pub max_gap_cycles: u64,
    /// Cycles without a forward-kinematics update (or without a valid
    /// platform / carrier gyro) after which the output is flagged
    /// `FLAG_DEGRADED`.
    pub max_predict_cycles: u32,
    /// The catamaran's angular jerk as white noise, intensity (rad²/s⁵):
    /// the motion model of the tracker that gives `alpha_o` from the
    /// carrier gyro (larger follows faster, with more noise). An exact gyro
    /// is differenced instead.
    pub carrier_jerk_psd: f64,
    /// Time constant of the accelerometers' bias-difference estimate (s).
    pub accel_difference_tau_s: f64,
    /// Time constant of the first-order low-pass on the carrier specific
    /// force (s); 0 = none. Not applied when the carrier accelerometer is
    /// ideal.
    pub carrier_accel_lp_tau_s: f64,
    /// Accelerations of the catamaran the carrier filter has no model for
    /// (surge, sway, vibration), 1 σ per axis (m/s²): the tilt measurement
    /// noise beyond the accelerometer's own. Not applied to ideal sensors.
    pub horizontal_accel_sigma_mps2: f64,
    /// The heave acceleration, 1 σ (m/s²): the variance each accelerometer
    /// gets along the vertical, so heave never tilts the estimate.
    pub vertical_accel_sigma_mps2: f64,
    /// How well the calibration knows the gyro biases, 1 σ per axis
    /// (rad/s): the filter's initial bias uncertainty. 0 = as the data
    /// sheet's bias (an uncalibrated IMU).
    pub gyro_bias_sigma_rad_s: f64,
    /// How well the calibration knows the accelerometer biases, 1 σ per
    /// axis (m/s²); 0 = as the data sheet's bias.
    pub accel_bias_sigma_mps2: f64,
    /// The accelerometer-bias estimates are clamped to ±this (m/s²).
    pub accel_bias_limit_mps2: f64,
    /// A heading sample older than this is not fused (s), and without one
    /// for this long the yaw is the gyros' alone (`heading_aided` = 0).
    pub heading_timeout_s: f64,
    /// Gauss-Newton iterations of forward kinematics per cycle (a cold start
    /// gets four times as many).
    pub fk_max_iterations: u32,
    /// A forward-kinematics solution whose RMS length residual exceeds this
    /// is not used (m).
    pub fk_residual_tol_m: f64,
    /// While the platform gyro is invalid the last rate is held; this is the
    /// 1-σ uncertainty (rad/s) the filter gives the held rate.
    pub hold_rate_sigma_rad_s: f64,
    /// The gyro-bias estimate is clamped to ±this per axis (rad/s).
    pub bias_limit_rad_s: f64,
    /// An innovation (FK attitude minus prediction) larger than this on any
    /// axis (rad) is no motion of one step: the filter re-initialises from
    /// the FK attitude instead of updating.
    pub reinit_innovation_rad: f64,
    /// The encoders' own rate of the platform (an α-β tracker of the
    /// forward-kinematics attitude, what stands in for a gyro that is out
    /// and what the gyros are checked against): the intensity of the
    /// angular acceleration it allows (rad²/s³).
    pub encoder_rate_accel_psd: f64,
    /// The two gyros (against the encoders' attitude) and the two
    /// accelerometers (against their learnt bias difference) are checked
    /// against each other over this time constant (s); 0 switches the
    /// checks off.
    pub pair_check_tau_s: f64,
    /// The smallest disagreement of the gyros it finds (rad/s), whatever
    /// their noise.
    pub gyro_check_floor_rad_s: f64,
    /// The smallest disagreement of the accelerometers it finds (m/s²).
    pub accel_check_floor_mps2: f64,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        EstimatorConfig {
            dt_s: shared_types::PERIOD_NS as f64 * 1e-9,
            max_gap_cycles: 100,
            max_predict_cycles: 50,
            carrier_jerk_psd: 0.1,
            accel_difference_tau_s: 30.0,
            carrier_accel_lp_tau_s: 0.005,
            horizontal_accel_sigma_mps2: 0.05,
            vertical_accel_sigma_mps2: 1.0,
            gyro_bias_sigma_rad_s: 0.0,
            accel_bias_sigma_mps2: 0.0,
            accel_bias_limit_mps2: 1.0,
            heading_timeout_s: 1.0,
            fk_max_iterations: 12,
            fk_residual_tol_m: 1e-4,
            hold_rate_sigma_rad_s: 0.5,
            bias_limit_rad_s: 0.1,
            reinit_innovation_rad: 0.05,
            encoder_rate_accel_psd: 10.0,
            pair_check_tau_s: 0.02,
            gyro_check_floor_rad_s: 0.002,
            accel_check_floor_mps2: 0.01,
        }
    }
}

fn in_range(key: &str, v: f64, lo: f64, hi: f64, what: &str) -> Result<(), ParamError> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err(ParamError::new(key, what))
    }
}

impl EstimatorConfig {
    /// Refuse values that make no sense, naming the dotted key.
    pub fn validate(&self) -> Result<(), ParamError> {
        if !(self.dt_s.is_finite() && self.dt_s > 0.0 && self.dt_s <= 0.1) {
            return Err(ParamError::new("estimator.dt_s", "must be in (0, 0.1] s"));
        }
        if !(1..=100_000).contains(&self.max_gap_cycles) {
            return Err(ParamError::new(
                "estimator.max_gap_cycles",
                "must be in [1, 100000]",
            ));
        }
        if self.max_predict_cycles == 0 {
            return Err(ParamError::new(
                "estimator.max_predict_cycles",
                "must be >= 1",
            ));
        }
        let tau = "must be in [0, 100] s";
        in_range(
            "estimator.carrier_jerk_psd",
            self.carrier_jerk_psd,
            1e-9,
            1e6,
            "must be in (0, 1e6] rad²/s⁵",
        )?;
        in_range(
            "estimator.accel_difference_tau_s",
            self.accel_difference_tau_s,
            0.0,
            1e5,
            tau,
        )?;
        in_range(
            "estimator.carrier_accel_lp_tau_s",
            self.carrier_accel_lp_tau_s,
            0.0,
            100.0,
            tau,
        )?;
        for (key, v, hi) in [
            (
                "estimator.horizontal_accel_sigma_mps2",
                self.horizontal_accel_sigma_mps2,
                10.0,
            ),
            (
                "estimator.vertical_accel_sigma_mps2",
                self.vertical_accel_sigma_mps2,
                50.0,
            ),
            (
                "estimator.gyro_bias_sigma_rad_s",
                self.gyro_bias_sigma_rad_s,
                1.0,
            ),
            (
                "estimator.accel_bias_sigma_mps2",
                self.accel_bias_sigma_mps2,
                10.0,
            ),
        ] {
            in_range(key, v, 0.0, hi, &format!("must be in [0, {hi}]"))?;
        }
        in_range(
            "estimator.accel_bias_limit_mps2",
            self.accel_bias_limit_mps2,
            1e-6,
            10.0,
            "must be in (0, 10] m/s²",
        )?;
        in_range(
            "estimator.heading_timeout_s",
            self.heading_timeout_s,
            1e-3,
            3600.0,
            "must be in (0, 3600] s",
        )?;
        if !(1..=100).contains(&self.fk_max_iterations) {
            return Err(ParamError::new(
                "estimator.fk_max_iterations",
                "must be in [1, 100]",
            ));
        }
        if !(self.fk_residual_tol_m.is_finite()
            && self.fk_residual_tol_m > 0.0
            && self.fk_residual_tol_m <= 0.01)
        {
            return Err(ParamError::new(
                "estimator.fk_residual_tol_m",
                "must be in (0, 0.01] m",
            ));
        }
        if !(self.hold_rate_sigma_rad_s.is_finite()
            && self.hold_rate_sigma_rad_s > 0.0
            && self.hold_rate_sigma_rad_s <= 100.0)
        {
            return Err(ParamError::new(
                "estimator.hold_rate_sigma_rad_s",
                "must be in (0, 100] rad/s",
            ));
        }
        if !(self.bias_limit_rad_s.is_finite()
            && self.bias_limit_rad_s > 0.0
            && self.bias_limit_rad_s <= 10.0)
        {
            return Err(ParamError::new(
                "estimator.bias_limit_rad_s",
                "must be in (0, 10] rad/s",
            ));
        }
        if !(self.reinit_innovation_rad.is_finite()
            && self.reinit_innovation_rad > 0.0
            && self.reinit_innovation_rad <= 1.0)
        {
            return Err(ParamError::new(
                "estimator.reinit_innovation_rad",
                "must be in (0, 1] rad",
            ));
        }
        in_range(
            "estimator.encoder_rate_accel_psd",
            self.encoder_rate_accel_psd,
            1e-6,
            1e6,
            "must be in [1e-6, 1e6] rad²/s³",
        )?;
        in_range(
            "estimator.pair_check_tau_s",
            self.pair_check_tau_s,
            0.0,
            10.0,
            "must be in [0, 10] s",
        )?;
        in_range(
            "estimator.gyro_check_floor_rad_s",
            self.gyro_check_floor_rad_s,
            0.0,
            1.0,
            "must be in [0, 1] rad/s",
        )?;
        in_range(
            "estimator.accel_check_floor_mps2",
            self.accel_check_floor_mps2,
            0.0,
            10.0,
            "must be in [0, 10] m/s²",
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_round_trip_through_toml() {
        let c = EstimatorConfig::default();
        c.validate().unwrap();
        let s = toml::to_string(&c).unwrap();
        let back: EstimatorConfig = toml::from_str(&s).unwrap();
        assert_eq!(back, c);
        // an empty section is the default
        let empty: EstimatorConfig = toml::from_str("").unwrap();
        assert_eq!(empty, c);
    }

    #[test]
    fn unknown_keys_and_bad_values_are_refused_by_name() {
        assert!(toml::from_str::<EstimatorConfig>("dt = 0.001").is_err());
        let c = EstimatorConfig {
            horizontal_accel_sigma_mps2: f64::NAN,
            ..EstimatorConfig::default()
        };
        assert_eq!(
            c.validate().unwrap_err().key,
            "estimator.horizontal_accel_sigma_mps2"
        );
        let c = EstimatorConfig {
            dt_s: 0.0,
            ..EstimatorConfig::default()
        };
        assert_eq!(c.validate().unwrap_err().key, "estimator.dt_s");
        let c = EstimatorConfig {
            max_predict_cycles: 0,
            ..EstimatorConfig::default()
        };
        assert_eq!(
            c.validate().unwrap_err().key,
            "estimator.max_predict_cycles"
        );
        let c = EstimatorConfig {
            fk_residual_tol_m: -1.0,
            ..EstimatorConfig::default()
        };
        assert_eq!(c.validate().unwrap_err().key, "estimator.fk_residual_tol_m");
    }
}
