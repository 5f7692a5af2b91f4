//! The launch-file schema of stillwater (`[[faults]]` plans in [`faults`],
//! the layering of files and `--set` in [`overlay`]).
//!
//! The launch file: one TOML document with a section per part of the
//! stack, deserialised into typed parameter sets. Every key has a default
//! (`launch/default.toml`, embedded in the binary); a user's launch file and
//! `--set KEY=VALUE` override keys of it, and an unknown key is an error.

pub mod faults;
pub mod overlay;

use allocator::AllocatorConfig;
use controller::{ControllerConfig, OperatorConfig, ReferenceConfig};
use estimator::EstimatorConfig;
use platform::catamaran::CatamaranParams;
use platform::params::{ParamError, PlatformParams};
use platform::sensors::SensorSpecs;
use platform::waves::WaveParams;
use sensor::SensorConfig;
use serde::{Deserialize, Serialize};
use shared_types::topology::{ProcessesConfig, RedundancyConfig};
use sim_hardware::{HardwareConfig, HardwareSetup, InitialState, SimConfig, WinchConfig};

use crate::overlay::OverlayError;

/// The embedded default launch file: the paper's Section V set-up with waves
/// and catamaran motion on.
pub const DEFAULT_TOML: &str = include_str!("../../default.toml");

/// Launch-file tables whose contents are free-form (lists of entries).
pub const OPEN_TABLES: &[&str] = &["faults", "sim.sensor_faults"];

/// `[run]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    /// Length of the scenario (s).
    pub duration_s: f64,
    /// Seed of the waves and the sensor errors.
    pub seed: u64,
    /// `stillwater run` runs until SIGTERM or SIGINT, its normal end
    /// (`duration_s` is then not used), in the operator's modes starting
    /// with world-hold at `reference.hold_deg`.
    pub until_stopped: bool,
    /// Until stopped: the trace keeps one cycle in this many (1: all).
    pub trace_decimation: u32,
    /// Until stopped: the trace is rotated after this many seconds
    /// (`trace.csv` becomes `trace-NNNN.csv`).
    pub trace_segment_s: f64,
    /// Until stopped: rotated trace segments kept (the oldest is removed).
    pub trace_segments_kept: u32,
    /// `stillwater run` writes one line of per-process figures to
    /// `intervals.jsonl` this often (s).
    pub stats_interval_s: f64,
}

impl Default for RunConfig {
    fn default() -> Self {
        RunConfig {
            duration_s: 15.0,
            seed: 1,
            until_stopped: false,
            trace_decimation: 10,
            trace_segment_s: 600.0,
            trace_segments_kept: 12,
            stats_interval_s: 60.0,
        }
    }
}

/// `[supervisor]`: how `stillwater run` watches and restarts the processes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SupervisorConfig {
    /// A process whose `diag/stats` heartbeat has not progressed for this
    /// long is hung: SIGKILLed and restarted (ms).
    pub hang_timeout_ms: u64,
    /// Restarts allowed per process within `restart_window_s`; one more
    /// failure within it stops the stack.
    pub restart_budget: u32,
    /// The window of the restart budget (s): restarts longer ago than this
    /// no longer count (a run until stopped survives rare faults for ever).
    pub restart_window_s: f64,
    /// Delay before the first restart of a process (ms); doubled at each
    /// further restart of it.
    pub backoff_initial_ms: u64,
    /// The longest delay before a restart (ms).
    pub backoff_max_ms: u64,
    /// Hang detection by output lag: a stage whose input has come this many
    /// cycles past its last output, the last of them seen `lag_ms` ago or
    /// more, while its input still comes, is hung (SIGKILLed and
    /// restarted). 0: off (the heartbeat alone).
    pub lag_cycles: u32,
    /// See `lag_cycles` (ms). Longer than a stage's silence deadline (5
    /// periods: a stage asleep past a lost wake-up wakes then and shows it).
    pub lag_ms: u64,
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        SupervisorConfig {
            hang_timeout_ms: 200,
            restart_budget: 5,
            restart_window_s: 600.0,
            backoff_initial_ms: 20,
            backoff_max_ms: 1000,
            lag_cycles: 2,
            lag_ms: 6,
        }
    }
}

impl SupervisorConfig {
    /// Refuse values that cannot work, naming the key.
    pub fn validate(&self) -> Result<(), ParamError> {
        if !(50..=60_000).contains(&self.hang_timeout_ms) {
            return Err(ParamError::new(
                "supervisor.hang_timeout_ms",
                "must be in 50..=60000 ms (diag/stats comes at 10 Hz)",
            ));
        }
        let w = self.restart_window_s;
        if !(w.is_finite() && (1.0..=31_536_000.0).contains(&w)) {
            return Err(ParamError::new(
                "supervisor.restart_window_s",
                "must be in [1, 31536000] s",
            ));
        }
        if self.lag_cycles == 1 {
            return Err(ParamError::new(
                "supervisor.lag_cycles",
                "must be 0 (off) or in 2..=16 (one cycle behind is a stage at work)",
            ));
        }
        if !(2..=20).contains(&self.lag_ms) {
            return Err(ParamError::new(
                "supervisor.lag_ms",
                "must be in 2..=20 ms (the supervisor looks every millisecond and keeps 64 ms \
                 of each service; a longer silence is the heartbeat's to find)",
            ));
        }
        if self.lag_cycles > 16 {
            return Err(ParamError::new(
                "supervisor.lag_cycles",
                "must be 0 (off) or in 2..=16 (the supervisor keeps 64 cycles of each service)",
            ));
        }
        if self.backoff_initial_ms > 60_000 {
            return Err(ParamError::new(
                "supervisor.backoff_initial_ms",
                "must be at most 60000 ms",
            ));
        }
        if self.backoff_max_ms < self.backoff_initial_ms || self.backoff_max_ms > 600_000 {
            return Err(ParamError::new(
                "supervisor.backoff_max_ms",
                "must be in backoff_initial_ms..=600000 ms",
            ));
        }
        Ok(())
    }
}

/// The whole launch file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LaunchConfig {
    pub run: RunConfig,
    pub platform: PlatformParams,
    pub waves: WaveParams,
    pub catamaran: CatamaranParams,
    pub sensors: SensorSpecs,
    pub sim: SimConfig,
    pub winch: WinchConfig,
    pub initial: InitialState,
    pub sensor: SensorConfig,
    pub estimator: EstimatorConfig,
    pub controller: ControllerConfig,
    pub reference: ReferenceConfig,
    pub operator: OperatorConfig,
    pub allocator: AllocatorConfig,
    pub processes: ProcessesConfig,
    pub redundancy: RedundancyConfig,
    pub supervisor: SupervisorConfig,
    pub record: recorder::recording::RecordConfig,
    /// `[[faults]]`: the fault plan of `stillwater run` (see
    /// [`crate::faults`]); checked by [`crate::faults::plan`].
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub faults: Vec<crate::faults::FaultEntry>,
}

/// The calibration of the default launch file's simulated IMUs, as
/// `stillwater calibrate --seed 1` measures it (28 s at the dock): the
/// `[sensor]` offsets of the platform gyro, platform accelerometer,
/// carrier gyro and carrier accelerometer. Known to 2.6e-5 rad/s and
/// 1.9e-4 m/s² (1 σ); `tests/heading.rs` measures it again.
pub const DEFAULT_CALIBRATION: [[f64; 3]; 4] = [
    [
        8.650367857142877e-4,
        -5.217949999999996e-4,
        3.593292857142871e-4,
    ],
    [
        1.9786837047559687e-2,
        -1.4989480048321468e-2,
        1.0100382438952773e-2,
    ],
    [
        8.601371428571393e-4,
        -5.018910714285717e-4,
        3.5063535714285665e-4,
    ],
    [
        2.021765714285717e-2,
        -1.504167499999995e-2,
        9.989385714285513e-3,
    ],
];

impl Default for LaunchConfig {
    /// The paper's Section V set-up on the simulated hardware, its IMUs
    /// calibrated ([`DEFAULT_CALIBRATION`]) and the estimator told how well.
    fn default() -> Self {
        let [gp, ap, go, ao] = DEFAULT_CALIBRATION;
        LaunchConfig {
            run: RunConfig::default(),
            platform: PlatformParams::default(),
            waves: WaveParams::default(),
            catamaran: CatamaranParams::default(),
            sensors: SensorSpecs::default(),
            sim: SimConfig::default(),
            winch: WinchConfig::default(),
            initial: InitialState::default(),
            sensor: SensorConfig {
                gyro_p_offset: gp,
                accel_p_offset: ap,
                gyro_o_offset: go,
                accel_o_offset: ao,
                ..SensorConfig::default()
            },
            estimator: EstimatorConfig {
                gyro_bias_sigma_rad_s: 1e-4,
                accel_bias_sigma_mps2: 2e-3,
                ..EstimatorConfig::default()
            },
            controller: ControllerConfig::default(),
            reference: ReferenceConfig::default(),
            operator: OperatorConfig::default(),
            allocator: AllocatorConfig::default(),
            processes: ProcessesConfig::default(),
            redundancy: RedundancyConfig::default(),
            supervisor: SupervisorConfig::default(),
            record: recorder::recording::RecordConfig::default(),
            faults: Vec::new(),
        }
    }
}

/// Why a launch configuration was refused.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error(transparent)]
    Overlay(#[from] OverlayError),
    #[error("invalid value: {0}")]
    Param(#[from] ParamError),
    #[error("invalid value: {0}")]
    Process(#[from] shared_types::topology::SettingError),
}

impl ConfigError {
    /// Exit code for a refused configuration: 2, nothing run.
    pub fn exit_code(&self) -> i32 {
        2
    }
}

impl LaunchConfig {
    /// Load the default, overlay the user's file (`path` and its text) and
    /// the `--set` overrides, deserialise and validate everything.
    pub fn load(
        user: Option<(&std::path::Path, &str)>,
        sets: &[String],
    ) -> Result<Self, ConfigError> {
        let value = overlay::load_layers(DEFAULT_TOML, user, sets, OPEN_TABLES)?;
        let cfg: LaunchConfig = overlay::to_typed(value)?;
        cfg.validate()?;
        cfg.processes
            .validate(shared_types::topology::cpu_count())?;
        cfg.redundancy
            .validate(cfg.processes.hardware().deadline_us)?;
        Ok(cfg)
    }

    /// Refuse values that make no sense, naming the key.
    pub fn validate(&self) -> Result<(), ParamError> {
        let d = self.run.duration_s;
        if !(d.is_finite() && d > 0.0 && d <= 86_400.0) {
            return Err(ParamError::new("run.duration_s", "must be in (0, 86400] s"));
        }
        if let Err((key, why)) = self.record.check() {
            return Err(ParamError::new(key, why));
        }
        if !(1..=1000).contains(&self.run.trace_decimation) {
            return Err(ParamError::new(
                "run.trace_decimation",
                "must be in 1..=1000",
            ));
        }
        let seg = self.run.trace_segment_s;
        if !(seg.is_finite() && (10.0..=86_400.0).contains(&seg)) {
            return Err(ParamError::new(
                "run.trace_segment_s",
                "must be in [10, 86400] s",
            ));
        }
        let iv = self.run.stats_interval_s;
        if !(iv.is_finite() && (1.0..=3600.0).contains(&iv)) {
            return Err(ParamError::new(
                "run.stats_interval_s",
                "must be in [1, 3600] s",
            ));
        }
        if !(1..=10_000).contains(&self.run.trace_segments_kept) {
            return Err(ParamError::new(
                "run.trace_segments_kept",
                "must be in 1..=10000",
            ));
        }
        self.hardware().validate()?;
        faults::check_sensor_times(self).map_err(|e| ParamError::new(e.key, e.message))?;
        self.sensor_validate()?;
        self.estimator.validate()?;
        self.controller.validate()?;
        self.reference.validate()?;
        self.operator.validate()?;
        self.allocator.validate()?;
        self.supervisor.validate()?;
        Ok(())
    }

    fn sensor_validate(&self) -> Result<(), ParamError> {
        self.sensor.validate()
    }

    /// The hardware stage's set-up.
    pub fn hardware(&self) -> HardwareSetup {
        HardwareSetup {
            platform: self.platform.clone(),
            waves: self.waves.clone(),
            catamaran: self.catamaran.clone(),
            sensors: self.sensors.clone(),
            hardware: HardwareConfig {
                sim: self.sim.clone(),
                winch: self.winch.clone(),
                initial: self.initial.clone(),
            },
            seed: self.run.seed,
        }
    }

    /// The configuration a run actually uses: until stopped, the scenario
    /// is the operator's, starting in world-hold at `reference.hold_deg`.
    pub fn effective(mut self) -> Self {
        if self.run.until_stopped {
            self.reference.scenario = controller::Scenario::WorldHold;
        }
        self
    }

    /// The disturbance a held attitude must withstand (for the operator's
    /// reachability check): the sea state of `[waves]` and `[catamaran]`.
    pub fn expected_disturbance(&self) -> platform::workspace::Disturbance {
        controller::expected_disturbance(&self.waves, self.run.seed, &self.catamaran)
    }

    /// Number of 1 ms cycles of the scenario.
    pub fn cycles(&self) -> u64 {
        (self.run.duration_s * 1e9 / shared_types::PERIOD_NS as f64).round() as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The embedded file is the typed default: every key documented there
    /// is the one the code uses, and no key of the code is missing there.
    #[test]
    fn embedded_default_is_the_typed_default() {
        let cfg = LaunchConfig::load(None, &[]).expect("the embedded default loads");
        assert_eq!(cfg, LaunchConfig::default());
        let file: toml::Value = toml::from_str(DEFAULT_TOML).unwrap();
        let typed = toml::Value::try_from(LaunchConfig::default()).unwrap();
        fn keys(v: &toml::Value, prefix: &str, out: &mut Vec<String>) {
            if let toml::Value::Table(t) = v {
                for (k, v) in t {
                    let p = if prefix.is_empty() {
                        k.clone()
                    } else {
                        format!("{prefix}.{k}")
                    };
                    out.push(p.clone());
                    keys(v, &p, out);
                }
            }
        }
        let (mut a, mut b) = (vec![], vec![]);
        keys(&file, "", &mut a);
        keys(&typed, "", &mut b);
        a.retain(|k| !OPEN_TABLES.iter().any(|o| k.starts_with(o)));
        a.sort();
        b.sort();
        assert_eq!(a, b);
    }

    #[test]
    fn bad_values_name_their_key() {
        let e = LaunchConfig::load(None, &["controller.digftsmc.a1=0.5".into()]).unwrap_err();
        assert!(e.to_string().contains("controller.digftsmc.a1"), "{e}");
        let e = LaunchConfig::load(None, &["waves.gian=1".into()]).unwrap_err();
        assert!(e.to_string().contains("waves.gian"), "{e}");
        let e = LaunchConfig::load(None, &["run.duration_s=-1".into()]).unwrap_err();
        assert!(e.to_string().contains("run.duration_s"), "{e}");
        let e = LaunchConfig::load(None, &["reference.scenario=circle".into()]).unwrap_err();
        assert!(e.to_string().contains("reference.scenario"), "{e}");
        let ok = LaunchConfig::load(None, &["waves.gain=0".into(), "sensors.ideal=true".into()])
            .unwrap();
        assert_eq!(ok.waves.gain, 0.0);
        assert!(ok.sensors.ideal);
    }
}
