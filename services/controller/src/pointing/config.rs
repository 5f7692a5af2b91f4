//! The launch file's `[operator]`, the sea state a held attitude must
//! withstand, and what a restarted controller resumes.

use platform::catamaran::CatamaranParams;
use platform::params::ParamError;
use platform::waves::{WaveParams, Waves};
use platform::workspace::Disturbance;
use serde::{Deserialize, Serialize};

/// Launch-file section `[operator]` (degrees at this edge).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OperatorConfig {
    /// The slew-rate limit of every move (deg/s); a command may lower it.
    pub slew_max_deg_s: f64,
    /// The smallest slew rate a command may ask for (deg/s).
    pub slew_min_deg_s: f64,
    /// Length of the rate ramps at the start and end of a move (s).
    pub ramp_s: f64,
    /// The stow attitude of `park`, relative to the catamaran {O} (deg).
    pub stow_deg: [f64; 3],
    /// Time at the stow attitude before the winches brake (s).
    pub park_settle_s: f64,
    /// After `unpark`: time holding the stow attitude while the drives
    /// leave the brake, before the platform moves (s).
    pub unpark_hold_s: f64,
    /// A command older than this on arrival is refused as stale (ms).
    pub stale_after_ms: f64,
    /// The heading world-hold holds: `lock` (the camera's heading in the
    /// world) or `follow` (its pan follows the catamaran's heading through
    /// a low-pass of `follow_tau_s`); see `controller::heading`.
    pub heading: crate::heading::HeadingPolicy,
    /// The time constant of `follow` (s).
    pub follow_tau_s: f64,
}

impl Default for OperatorConfig {
    fn default() -> Self {
        OperatorConfig {
            slew_max_deg_s: 30.0,
            slew_min_deg_s: 0.5,
            ramp_s: 0.1,
            stow_deg: [0.0; 3],
            park_settle_s: 0.3,
            unpark_hold_s: 0.3,
            stale_after_ms: 1000.0,
            heading: crate::heading::HeadingPolicy::Lock,
            follow_tau_s: 5.0,
        }
    }
}

impl OperatorConfig {
    /// Refuse values that make no sense, naming the key.
    pub fn validate(&self) -> Result<(), ParamError> {
        let pos = |key: &str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err(ParamError::new(key, format!("must be in [{lo}, {hi}]")))
            }
        };
        pos("operator.slew_max_deg_s", self.slew_max_deg_s, 0.1, 360.0)?;
        pos(
            "operator.slew_min_deg_s",
            self.slew_min_deg_s,
            0.01,
            self.slew_max_deg_s,
        )?;
        pos("operator.ramp_s", self.ramp_s, 0.01, 2.0)?;
        pos("operator.park_settle_s", self.park_settle_s, 0.0, 10.0)?;
        pos("operator.unpark_hold_s", self.unpark_hold_s, 0.0, 10.0)?;
        pos(
            "operator.stale_after_ms",
            self.stale_after_ms,
            10.0,
            60_000.0,
        )?;
        pos("operator.follow_tau_s", self.follow_tau_s, 0.1, 600.0)?;
        if !self
            .stow_deg
            .iter()
            .all(|x| x.is_finite() && x.abs() <= 20.0)
        {
            return Err(ParamError::new(
                "operator.stow_deg",
                "each angle must be in [-20, 20] deg",
            ));
        }
        Ok(())
    }
}

/// The disturbance a held attitude must withstand, from the launch file's
/// sea state: the waves' torque bound (`Waves::bound`, seed `seed`), the
/// catamaran's roll and pitch amplitudes and its heave's acceleration.
pub fn expected_disturbance(
    waves: &WaveParams,
    seed: u64,
    catamaran: &CatamaranParams,
) -> Disturbance {
    let (tilt, heave) = if catamaran.enabled {
        (
            [
                catamaran.roll_amplitude_deg.to_radians(),
                catamaran.pitch_amplitude_deg.to_radians(),
            ],
            catamaran.heave_amplitude_m * catamaran.heave_freq_rad_s.powi(2),
        )
    } else {
        ([0.0; 2], 0.0)
    };
    Disturbance {
        wave_torque_nm: Waves::new(waves, seed).bound(),
        carrier_tilt_rad: tilt,
        heave_accel_mps2: heave,
    }
}

/// The operator's mode and target in force, handed to a restarted
/// controller (`--resume FILE`, written by the supervisor from the last
/// `op/status` of the controller that died), so that a restart does not
/// drop the operator's pointing back to the launch file's.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct PointingResume {
    /// `PointingState::name()` of the state in force.
    pub state: String,
    /// Its target (rad), in the state's frame.
    pub target_rad: [f64; 3],
    /// The slew-rate limit in force (rad/s).
    pub slew_rad_s: f64,
    /// Track-sine's time origin (scenario s): a restarted controller goes
    /// on with the same sine, not a new one from its own start.
    #[serde(default)]
    pub sine_t0_s: f64,
    /// World-hold's heading policy in force, "lock" or "follow" (empty:
    /// the launch file's), its follow time constant (s) and the yaw of its
    /// frame {F} in {S} (rad).
    #[serde(default)]
    pub heading: String,
    #[serde(default)]
    pub follow_tau_s: f64,
    #[serde(default)]
    pub frame_yaw_rad: f64,
}

impl PointingResume {
    /// What a restarted controller takes up from the last `op/status` of
    /// the one that died: its state (a run still on its launch scenario
    /// stays on it) and world-hold's heading frame; none for a status that
    /// names no state.
    pub fn from_status(s: &shared_types::OpStatus) -> Option<Self> {
        let state = shared_types::PointingState::from_code(s.state)?;
        Some(PointingResume {
            state: state.name().to_string(),
            target_rad: s.target,
            slew_rad_s: s.slew_rad_s,
            sine_t0_s: s.sine_t0_s,
            heading: if s.heading == 1 { "follow" } else { "lock" }.to_string(),
            follow_tau_s: s.follow_tau_s,
            frame_yaw_rad: s.frame_yaw_rad,
        })
    }
}
