//! The four winch drives: tension set-point → applied tension, a
//! first-order lag with hard limits [0, T_max].

use platform::params::PlatformParams;

use crate::config::WinchConfig;
use crate::plant::PlantState;

/// The winch drives.
#[derive(Debug, Clone, PartialEq)]
pub struct WinchDrives {
    setpoint: [f64; 4],
    applied: [f64; 4],
    tau_s: f64,
    t_max: f64,
    braked: bool,
}

impl WinchDrives {
    /// Drives at pre-tension (T_min + T_max)/2, the tension that holds the
    /// platform at home with zero torque.
    pub fn new(p: &PlatformParams, cfg: &WinchConfig) -> Self {
        let t0 = 0.5 * (p.tension_min_n + p.tension_max_n);
        WinchDrives {
            setpoint: [t0; 4],
            applied: [t0; 4],
            tau_s: cfg.tau_s,
            t_max: p.tension_max_n,
            braked: false,
        }
    }

    /// New set-points (clamped to the drives' hard limits).
    pub fn set(&mut self, tension: &[f64; 4]) {
        for (s, &t) in self.setpoint.iter_mut().zip(tension) {
            // a non-finite set-point is never taken (the caller validated it)
            if t.is_finite() {
                *s = t.clamp(0.0, self.t_max);
            }
        }
    }

    /// Let the applied tensions follow the set-points over `h` seconds (the
    /// exact solution of the lag for a constant set-point).
    pub fn advance(&mut self, h: f64) {
        let k = if self.tau_s > 0.0 {
            1.0 - (-h / self.tau_s).exp()
        } else {
            1.0
        };
        for i in 0..4 {
            let t = self.applied[i] + (self.setpoint[i] - self.applied[i]) * k;
            self.applied[i] = t.clamp(0.0, self.t_max);
        }
    }

    /// The tensions the drives apply now (N).
    pub fn applied(&self) -> &[f64; 4] {
        &self.applied
    }

    /// The set-points (N).
    pub fn setpoint(&self) -> &[f64; 4] {
        &self.setpoint
    }

    /// Whether the drives are braked.
    pub fn braked(&self) -> bool {
        self.braked
    }

    /// The hard tension limit (N).
    pub fn t_max(&self) -> f64 {
        self.t_max
    }

    pub(crate) fn restore(&mut self, s: &PlantState) {
        self.setpoint = s.setpoint;
        self.applied = s.applied;
        self.braked = s.braked;
    }
}
