//! The state of the simulated hardware that survives a restart of its
//! process: the plant's attitude and rate and the drives' set-points and
//! brake. Its own module, so that the plant and the drives both use it
//! without importing each other.

/// Everything needed to resume the plant where it was.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct PlantState {
    pub t_ns: u64,
    pub theta: [f64; 3],
    pub omega_p: [f64; 3],
    pub setpoint: [f64; 4],
    pub applied: [f64; 4],
    pub braked: bool,
    pub hold_len: [f64; 4],
    pub hold_tension: [f64; 4],
}
