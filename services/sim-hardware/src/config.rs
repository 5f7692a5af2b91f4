//! Launch-file sections of the hardware: `[sim]`, `[winch]`, `[initial]`.

use platform::params::ParamError;
use serde::{Deserialize, Serialize};

use crate::faults::{SensorFault, SensorFaultEntry};

/// `[sim]`: the integration of the plant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// RK4 sub-step inside each 1 ms period (µs).
    pub substep_us: u32,
    /// Lockstep simulator only: the command computed from sample k reaches
    /// the drives this long after the sample (µs), as in the process stack.
    pub command_delay_us: u32,
    /// Sensors that stop, stick or jump (`[[sim.sensor_faults]]`, see
    /// [`crate::faults`]).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub sensor_faults: Vec<SensorFaultEntry>,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            substep_us: 100,
            command_delay_us: 0,
            sensor_faults: Vec::new(),
        }
    }
}

impl SimConfig {
    /// The checked sensor faults (keys `sim.sensor_faults[i].…`).
    pub fn sensor_faults(&self) -> Result<Vec<SensorFault>, ParamError> {
        self.sensor_faults
            .iter()
            .enumerate()
            .map(|(i, e)| e.check(&format!("sim.sensor_faults[{i}]")))
            .collect()
    }
}

/// `[winch]`: the winch drives.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WinchConfig {
    /// Time constant of the tension loop (s): set-point → applied tension
    /// is a first-order lag; 0 = ideal (applied at once).
    pub tau_s: f64,
    /// With no fresh, valid command for this long the drives brake (ms).
    pub command_timeout_ms: f64,
    /// Braked cable stiffness (N/m): the cable as a spring from its held length.
    pub brake_stiffness_n_per_m: f64,
    /// Braked cable damping (N·s/m).
    pub brake_damping_n_s_per_m: f64,
    /// Consecutive fresh, valid commands before the drives leave the brake
    /// (3: the chain is back on time; the controller held its integrals
    /// during the brake, so its command needs no longer proof).
    pub release_commands: u32,
    /// Blend from the brake's tension to the commanded one (ms): a ramp of
    /// ten cycles over the step between the held cables and the command.
    pub blend_ms: f64,
}

impl Default for WinchConfig {
    fn default() -> Self {
        WinchConfig {
            tau_s: 0.0,
            command_timeout_ms: 20.0,
            brake_stiffness_n_per_m: 50_000.0,
            brake_damping_n_s_per_m: 400.0,
            release_commands: 3,
            blend_ms: 10.0,
        }
    }
}

/// `[initial]`: the plant's initial state (degrees at this edge).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InitialState {
    /// Initial attitude θ(0) of {P} relative to {O} (deg).
    pub theta_deg: [f64; 3],
    /// Initial body rate ω_p(0) (deg/s).
    pub omega_dps: [f64; 3],
}

impl Default for InitialState {
    fn default() -> Self {
        InitialState {
            theta_deg: [0.0; 3],
            omega_dps: [0.0; 3],
        }
    }
}

/// All the hardware's own sections.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct HardwareConfig {
    pub sim: SimConfig,
    pub winch: WinchConfig,
    pub initial: InitialState,
}

impl HardwareConfig {
    /// Refuse values that make no sense, naming the key.
    pub fn validate(&self) -> Result<(), ParamError> {
        self.sim.sensor_faults()?;
        if !(1..=1000).contains(&self.sim.substep_us) || 1000 % self.sim.substep_us != 0 {
            return Err(ParamError::new(
                "sim.substep_us",
                "must divide the 1000 µs period (1..=1000)",
            ));
        }
        if self.sim.command_delay_us >= 1000 {
            return Err(ParamError::new(
                "sim.command_delay_us",
                "must be < 1000 µs (one period)",
            ));
        }
        if !(self.winch.tau_s.is_finite() && (0.0..=1.0).contains(&self.winch.tau_s)) {
            return Err(ParamError::new("winch.tau_s", "must be in [0, 1] s"));
        }
        let w = &self.winch;
        if !(w.brake_stiffness_n_per_m.is_finite()
            && (1e3..=1e7).contains(&w.brake_stiffness_n_per_m))
        {
            return Err(ParamError::new(
                "winch.brake_stiffness_n_per_m",
                "must be in [1e3, 1e7] N/m",
            ));
        }
        if !(w.brake_damping_n_s_per_m.is_finite()
            && (0.0..=1e5).contains(&w.brake_damping_n_s_per_m))
        {
            return Err(ParamError::new(
                "winch.brake_damping_n_s_per_m",
                "must be in [0, 1e5] N·s/m",
            ));
        }
        if !(1..=10_000).contains(&w.release_commands) {
            return Err(ParamError::new(
                "winch.release_commands",
                "must be in [1, 10000]",
            ));
        }
        if !(w.blend_ms.is_finite() && (0.0..=10_000.0).contains(&w.blend_ms)) {
            return Err(ParamError::new(
                "winch.blend_ms",
                "must be in [0, 10000] ms",
            ));
        }
        let t = self.winch.command_timeout_ms;
        if !(t.is_finite() && (2.0..=1000.0).contains(&t)) {
            return Err(ParamError::new(
                "winch.command_timeout_ms",
                "must be in [2, 1000] ms",
            ));
        }
        if self
            .initial
            .theta_deg
            .iter()
            .any(|a| !(a.is_finite() && a.abs() <= 30.0))
        {
            return Err(ParamError::new(
                "initial.theta_deg",
                "each angle must be in [-30, 30] deg",
            ));
        }
        if self
            .initial
            .omega_dps
            .iter()
            .any(|w| !(w.is_finite() && w.abs() <= 500.0))
        {
            return Err(ParamError::new(
                "initial.omega_dps",
                "each rate must be in [-500, 500] deg/s",
            ));
        }
        Ok(())
    }
}
