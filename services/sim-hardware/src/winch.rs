//! The four winch drives: tension set-point → applied tension (a
//! first-order lag with hard limits [0, T_max]), and their own safe state.
//!
//! The drives trust no one. When no fresh, valid command has arrived for
//! `winch.command_timeout_ms` they brake: each drum holds the cable length it
//! has, and the cable acts as a stiff, damped spring that can pull but not
//! push, starting from the tension it carried (no jump). They leave the brake
//! only after `winch.release_commands` consecutive fresh, valid commands, and
//! blend from the brake's tension to the commanded one over
//! `winch.blend_ms`, again without a jump.

use platform::params::PlatformParams;

use crate::config::WinchConfig;
use crate::state::PlantState;

/// What the drives are doing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum WinchMode {
    /// Following the commanded set-points.
    Driving,
    /// Holding cable lengths.
    Braked,
    /// Leaving the brake: weight of the commanded tension rises 0 → 1.
    Blending { weight: f64 },
}

/// The winch drives.
#[derive(Debug, Clone, PartialEq)]
pub struct WinchDrives {
    setpoint: [f64; 4],
    applied: [f64; 4],
    tau_s: f64,
    t_max: f64,
    mode: WinchMode,
    hold_len: [f64; 4],
    hold_tension: [f64; 4],
    stiffness: f64,
    damping: f64,
    timeout_ns: u64,
    release_commands: u32,
    blend_s: f64,
    good_run: u32,
    last_cmd_ns: u64,
    engagements: u64,
    parks: u64,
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
            mode: WinchMode::Driving,
            hold_len: [0.0; 4],
            hold_tension: [t0; 4],
            stiffness: cfg.brake_stiffness_n_per_m,
            damping: cfg.brake_damping_n_s_per_m,
            timeout_ns: (cfg.command_timeout_ms * 1e6) as u64,
            release_commands: cfg.release_commands,
            blend_s: cfg.blend_ms * 1e-3,
            good_run: 0,
            last_cmd_ns: 0,
            engagements: 0,
            parks: 0,
        }
    }

    /// A fresh, valid command at plant time `t_ns`.
    pub fn command(&mut self, tension: &[f64; 4], t_ns: u64) {
        for (s, &t) in self.setpoint.iter_mut().zip(tension) {
            if t.is_finite() {
                *s = t.clamp(0.0, self.t_max);
            }
        }
        self.last_cmd_ns = t_ns;
        if self.mode == WinchMode::Braked {
            self.good_run += 1;
            if self.good_run >= self.release_commands {
                self.mode = WinchMode::Blending { weight: 0.0 };
                // the drive restarts on its set-point; the blend hides the step
                self.applied = self.setpoint;
            }
        }
    }

    /// A fresh, valid command that carries the operator's park brake
    /// (`FLAG_PARK_BRAKE`) at plant time `t_ns`, with the cables at
    /// `lengths` and `rates`: the drives brake (if they do not already) and
    /// stay braked while such commands come; the first commands without it
    /// release them as after any brake (`release_commands`, then the blend).
    pub fn park(&mut self, lengths: &[f64; 4], rates: &[f64; 4], t_ns: u64) {
        if self.mode != WinchMode::Braked {
            self.hold_tension = self.tension(lengths, rates);
            self.hold_len = *lengths;
            self.mode = WinchMode::Braked;
            self.parks += 1;
        }
        self.good_run = 0;
        self.last_cmd_ns = t_ns;
    }

    /// How often the park brake engaged.
    pub fn parks(&self) -> u64 {
        self.parks
    }

    /// The command timeout (ns): a command older than this on arrival is
    /// stale, and none for this long brakes the drives.
    pub fn timeout_ns(&self) -> u64 {
        self.timeout_ns
    }

    /// A command that was refused: a braked drive starts counting again.
    pub fn refused(&mut self) {
        self.good_run = 0;
    }

    /// True if the drives must brake at plant time `t_ns`: not braked, and
    /// the last good command older than the timeout (then [`Self::engage`]
    /// them at the present cable state).
    pub fn timed_out(&self, t_ns: u64) -> bool {
        self.mode != WinchMode::Braked && t_ns.saturating_sub(self.last_cmd_ns) > self.timeout_ns
    }

    /// Engage the brake at the present lengths, keeping the present tensions.
    pub fn engage(&mut self, lengths: &[f64; 4], rates: &[f64; 4]) {
        self.hold_tension = self.tension(lengths, rates);
        self.hold_len = *lengths;
        self.mode = WinchMode::Braked;
        self.good_run = 0;
        self.engagements += 1;
    }

    /// Let the applied tensions follow the set-points over `h` seconds (the
    /// exact solution of the lag for a constant set-point), and the blend
    /// out of the brake progress.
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
        if let WinchMode::Blending { weight } = self.mode {
            let w = if self.blend_s > 0.0 {
                weight + h / self.blend_s
            } else {
                1.0
            };
            self.mode = if w >= 1.0 {
                WinchMode::Driving
            } else {
                WinchMode::Blending { weight: w }
            };
        }
    }

    fn brake_tension(&self, lengths: &[f64; 4], rates: &[f64; 4]) -> [f64; 4] {
        core::array::from_fn(|i| {
            let stretch = lengths[i] - self.hold_len[i];
            (self.hold_tension[i] + self.stiffness * stretch + self.damping * rates[i])
                .clamp(0.0, self.t_max)
        })
    }

    /// The tension each cable carries at these lengths and length rates.
    pub fn tension(&self, lengths: &[f64; 4], rates: &[f64; 4]) -> [f64; 4] {
        match self.mode {
            WinchMode::Driving => self.applied,
            WinchMode::Braked => self.brake_tension(lengths, rates),
            WinchMode::Blending { weight } => {
                let b = self.brake_tension(lengths, rates);
                core::array::from_fn(|i| (1.0 - weight) * b[i] + weight * self.applied[i])
            }
        }
    }

    /// Whether the drive tensions depend on the cable state (braked or blending).
    pub fn holds_lengths(&self) -> bool {
        self.mode != WinchMode::Driving
    }

    /// The tensions the drives apply when driving (N).
    pub fn applied(&self) -> &[f64; 4] {
        &self.applied
    }

    /// The set-points (N).
    pub fn setpoint(&self) -> &[f64; 4] {
        &self.setpoint
    }

    /// Whether the drives are braked (or still blending out of the brake).
    pub fn braked(&self) -> bool {
        self.mode != WinchMode::Driving
    }

    /// The mode.
    pub fn mode(&self) -> WinchMode {
        self.mode
    }

    /// How often the brake engaged.
    pub fn engagements(&self) -> u64 {
        self.engagements
    }

    /// The hard tension limit (N).
    pub fn t_max(&self) -> f64 {
        self.t_max
    }

    pub(crate) fn restore(&mut self, s: &PlantState) {
        self.setpoint = s.setpoint;
        self.applied = s.applied;
        self.hold_len = s.hold_len;
        self.hold_tension = s.hold_tension;
        self.last_cmd_ns = s.t_ns;
        self.mode = if s.braked {
            WinchMode::Braked
        } else {
            WinchMode::Driving
        };
        self.good_run = 0;
    }

    pub(crate) fn hold(&self) -> ([f64; 4], [f64; 4]) {
        (self.hold_len, self.hold_tension)
    }
}
