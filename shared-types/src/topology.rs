//! The topology of the stack, in one table: every process, its binary, the
//! services it reads and writes, its start order and its default placement.
//!
//! Everything that needs to know which processes exist reads [`PROCESSES`]:
//! the supervisor (what to start, in which order, what to watch), the
//! recorder (what to record), the benchmark, the report, `stillwater
//! inject`, the launch file's `[processes.NAME]` sections and the
//! documentation's table. Adding a process is one entry here (and its
//! binary).
//!
//! The data path of one sample, as the table's inputs and outputs say:
//!
//! ```text
//! sim-hardware ─hw/raw─▶ sensor ─sense/sample─▶ estimator ─est/state─▶
//!     controller ─ctrl/torque─▶ allocator ─hw/winch-cmd─▶ sim-hardware
//! ```
//!
//! Beside it, the operator's channel: `op/command` comes from outside the
//! stack (`stillwater cmd`, [`EXTERNAL_INPUTS`]), the controller polls it
//! once per cycle and answers on `op/status`.

use serde::{Deserialize, Serialize};

use crate::services::{
    CTRL_TORQUE, DIAG_STATS, EST_STATE, HW_HEADING, HW_RAW, HW_STATE, HW_TRUTH, HW_WINCH_CMD,
    OP_COMMAND, OP_STATUS, SENSE_SAMPLE,
};

/// `sim-hardware`: the clock and the physics (or the real drivers).
pub const SIM_HARDWARE: &str = "sim-hardware";
/// `sensor`: calibration and channel checks.
pub const SENSOR: &str = "sensor";
/// `estimator`: the attitude estimator.
pub const ESTIMATOR: &str = "estimator";
/// `controller`: the reference and the control law.
pub const CONTROLLER: &str = "controller";
/// `allocator`: the tension distribution.
pub const ALLOCATOR: &str = "allocator";
/// `recorder`: the trace, off the control path.
pub const RECORDER: &str = "recorder";

/// What a process is to the rest of the stack.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// The hardware behind the seam: owns the clock, samples the sensors,
    /// applies the winch commands. Started last (the chain must listen
    /// first) and ends the run by itself.
    Hardware,
    /// A stage of the control path: woken by its one input, publishes its
    /// one output.
    Stage,
    /// Off the control path: polls what it reads, publishes nothing the
    /// control path needs.
    Observer,
}

/// The placement a process gets when the launch file says nothing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DefaultPlacement {
    /// SCHED_FIFO (true) or SCHED_OTHER.
    pub realtime: bool,
    /// SCHED_FIFO priority.
    pub priority: u8,
    /// CPUs it may run on; empty: any.
    pub cpus: &'static [usize],
    /// `mlockall`.
    pub mlockall: bool,
}

/// One process of the stack.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ProcessSpec {
    /// Its name: file names in the run directory, `[processes.NAME]`,
    /// log lines, `stillwater inject NAME`.
    pub name: &'static str,
    /// Its code in `diag/stats` samples (`Stats::process`), never 0.
    pub code: u32,
    /// What it is to the rest of the stack.
    pub role: Role,
    /// The services it subscribes to; the first one wakes it (a stage),
    /// the others it polls.
    pub inputs: &'static [&'static str],
    /// The services it publishes; the first one is its control-path output
    /// (a stage).
    pub outputs: &'static [&'static str],
    /// Start order: lower starts first; each waits for the one before to
    /// be ready.
    pub start_order: u8,
    /// Its placement when the launch file says nothing.
    pub placement: DefaultPlacement,
}

impl ProcessSpec {
    /// The binary of this process (next to the `stillwater` binary).
    pub fn binary(&self) -> String {
        binary_name(self.name)
    }

    /// True for the processes on the control path (the hardware and the
    /// stages), whose outage the drives see.
    pub fn on_control_path(&self) -> bool {
        self.role != Role::Observer
    }
}

/// The binary of process `name`: `stillwater-NAME`.
pub fn binary_name(name: &str) -> String {
    format!("stillwater-{name}")
}

/// The placement of the control path: one CPU (the second), priorities
/// falling along the data path. The clock runs highest, then each stage
/// above the one it feeds, so a stage that becomes ready pre-empts the one
/// that fed it only when that one is done with its cycle. On a 2-CPU
/// machine one CPU for the chain gives by far the lowest latency (waking an
/// idle CPU costs more than a whole hop on the same one; docs/BENCHMARKS.md).
const fn chain(priority: u8) -> DefaultPlacement {
    DefaultPlacement {
        realtime: true,
        priority,
        cpus: &[1],
        mlockall: true,
    }
}

/// Every process of the stack, in data-path order (the hardware first),
/// the recorder last.
pub const PROCESSES: &[ProcessSpec] = &[
    ProcessSpec {
        name: SIM_HARDWARE,
        code: 1,
        role: Role::Hardware,
        inputs: &[HW_WINCH_CMD],
        outputs: &[HW_RAW, HW_HEADING, HW_TRUTH, HW_STATE, DIAG_STATS],
        start_order: 5,
        placement: chain(90),
    },
    ProcessSpec {
        name: SENSOR,
        code: 2,
        role: Role::Stage,
        inputs: &[HW_RAW],
        outputs: &[SENSE_SAMPLE, DIAG_STATS],
        start_order: 1,
        placement: chain(85),
    },
    ProcessSpec {
        name: ESTIMATOR,
        code: 3,
        role: Role::Stage,
        inputs: &[SENSE_SAMPLE, HW_HEADING],
        outputs: &[EST_STATE, DIAG_STATS],
        start_order: 2,
        placement: chain(84),
    },
    ProcessSpec {
        name: CONTROLLER,
        code: 4,
        role: Role::Stage,
        inputs: &[EST_STATE, OP_COMMAND],
        outputs: &[CTRL_TORQUE, OP_STATUS, DIAG_STATS],
        start_order: 3,
        placement: chain(83),
    },
    ProcessSpec {
        name: ALLOCATOR,
        code: 5,
        role: Role::Stage,
        inputs: &[CTRL_TORQUE],
        outputs: &[HW_WINCH_CMD, DIAG_STATS],
        start_order: 4,
        placement: chain(82),
    },
    ProcessSpec {
        name: RECORDER,
        code: 6,
        role: Role::Observer,
        // the join's four and the operator's answers; the recording takes
        // every other service too
        inputs: &[
            HW_TRUTH,
            EST_STATE,
            CTRL_TORQUE,
            HW_WINCH_CMD,
            OP_STATUS,
            HW_RAW,
            HW_HEADING,
            SENSE_SAMPLE,
            HW_STATE,
            OP_COMMAND,
            DIAG_STATS,
        ],
        outputs: &[],
        start_order: 0,
        placement: DefaultPlacement {
            realtime: false,
            priority: 1,
            cpus: &[0],
            mlockall: false,
        },
    },
];

/// Services published from outside the stack: the operator's commands
/// (`stillwater cmd`, or the crew's own console).
pub const EXTERNAL_INPUTS: &[&str] = &[OP_COMMAND];

/// The process called `name`.
pub fn process(name: &str) -> Option<&'static ProcessSpec> {
    PROCESSES.iter().find(|p| p.name == name)
}

/// The process with `diag/stats` code `code`.
pub fn by_code(code: u32) -> Option<&'static ProcessSpec> {
    PROCESSES.iter().find(|p| p.code == code)
}

/// Every process name, in table order.
pub fn names() -> impl Iterator<Item = &'static str> {
    PROCESSES.iter().map(|p| p.name)
}

/// The processes in the order they are started.
pub fn start_order() -> Vec<&'static ProcessSpec> {
    let mut v: Vec<_> = PROCESSES.iter().collect();
    v.sort_by_key(|p| p.start_order);
    v
}

/// The processes of the control path (hardware and stages), in data-path
/// order.
pub fn control_path() -> impl Iterator<Item = &'static ProcessSpec> {
    PROCESSES.iter().filter(|p| p.on_control_path())
}

/// The process that publishes `service` on the control path.
pub fn publisher_of(service: &str) -> Option<&'static ProcessSpec> {
    control_path().find(|p| p.outputs.contains(&service))
}

/// The hardware process (the one with [`Role::Hardware`]).
pub fn hardware() -> &'static ProcessSpec {
    PROCESSES
        .iter()
        .find(|p| p.role == Role::Hardware)
        .expect("the table has a hardware process")
}

/// The number of CPUs configured on this machine.
pub fn cpu_count() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
        .max(
            std::fs::read_to_string("/sys/devices/system/cpu/present")
                .ok()
                .and_then(|s| {
                    s.trim()
                        .rsplit(['-', ','])
                        .next()
                        .and_then(|x| x.parse::<usize>().ok())
                })
                .map_or(1, |last| last + 1),
        )
}

/// A refused per-process setting; `key` is the dotted launch-file key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{key}: {message}")]
pub struct SettingError {
    /// The dotted launch-file key.
    pub key: String,
    /// What is wrong and what is allowed.
    pub message: String,
}

/// `[processes.NAME]`: how one process runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ProcessSettings {
    /// Run under SCHED_FIFO at `priority`; false: SCHED_OTHER.
    pub realtime: bool,
    /// SCHED_FIFO priority, 1..=99 (higher runs first).
    pub priority: u8,
    /// CPUs the process may run on; empty: wherever the OS likes.
    pub cpus: Vec<usize>,
    /// Lock all memory (`mlockall`), so the loop never page-faults.
    pub mlockall: bool,
    /// Deadline from `origin_ns` of a sample to this process's output (µs);
    /// for the hardware, to the arrival of the winch command computed from
    /// it (the end-to-end deadline). At most one period (1000 µs).
    pub deadline_us: u32,
    /// The binary to start for this process: a file name in the directory
    /// of the `stillwater` binary (or `$STILLWATER_BIN_DIR`), or a path;
    /// empty: `stillwater-NAME`. A driver of real hardware takes the
    /// simulation's place here (`docs/hardware.md`).
    pub binary: String,
}

impl Default for ProcessSettings {
    fn default() -> Self {
        ProcessSettings {
            realtime: true,
            priority: 80,
            cpus: vec![],
            mlockall: true,
            deadline_us: 800,
            binary: String::new(),
        }
    }
}

impl ProcessSettings {
    /// The settings with another priority.
    pub fn with_priority(priority: u8) -> Self {
        ProcessSettings {
            priority,
            ..Self::default()
        }
    }

    /// The default settings of a process of the table.
    pub fn of(spec: &ProcessSpec) -> Self {
        ProcessSettings {
            realtime: spec.placement.realtime,
            priority: spec.placement.priority,
            cpus: spec.placement.cpus.to_vec(),
            mlockall: spec.placement.mlockall,
            ..Self::default()
        }
    }

    /// Refuse values that cannot work, naming the key `processes.NAME.x`.
    /// `n_cpus` is the number of CPUs of this machine.
    pub fn validate(&self, name: &str, n_cpus: usize) -> Result<(), SettingError> {
        let key = |k: &str| format!("processes.{name}.{k}");
        if !(1..=99).contains(&self.priority) {
            return Err(SettingError {
                key: key("priority"),
                message: format!(
                    "must be in 1..=99 (SCHED_FIFO priorities), got {}",
                    self.priority
                ),
            });
        }
        if let Some(&c) = self.cpus.iter().find(|&&c| c >= n_cpus) {
            return Err(SettingError {
                key: key("cpus"),
                message: format!(
                    "CPU {c} does not exist: this machine has CPUs 0..={}",
                    n_cpus - 1
                ),
            });
        }
        if !self.binary.is_empty() && self.binary.trim() != self.binary {
            return Err(SettingError {
                key: key("binary"),
                message: format!(
                    "a file name or a path without surrounding blanks, got {:?}",
                    self.binary
                ),
            });
        }
        if !(1..=1000).contains(&self.deadline_us) {
            return Err(SettingError {
                key: key("deadline_us"),
                message: format!(
                    "must be in 1..=1000 µs (not longer than the 1000 µs period), got {}",
                    self.deadline_us
                ),
            });
        }
        Ok(())
    }
}

/// `[processes]`: one section per process of [`PROCESSES`]; a section the
/// launch file leaves out takes the table's default placement, an unknown
/// process name is refused.
#[derive(Debug, Clone, PartialEq)]
pub struct ProcessesConfig {
    /// In table order, one per process.
    settings: Vec<ProcessSettings>,
}

impl Default for ProcessesConfig {
    fn default() -> Self {
        ProcessesConfig {
            settings: PROCESSES.iter().map(ProcessSettings::of).collect(),
        }
    }
}

impl ProcessesConfig {
    /// The settings of process `name`.
    pub fn get(&self, name: &str) -> Option<&ProcessSettings> {
        let i = PROCESSES.iter().position(|p| p.name == name)?;
        self.settings.get(i)
    }

    /// The settings of process `name`, to change.
    pub fn get_mut(&mut self, name: &str) -> Option<&mut ProcessSettings> {
        let i = PROCESSES.iter().position(|p| p.name == name)?;
        self.settings.get_mut(i)
    }

    /// The settings of the hardware process.
    pub fn hardware(&self) -> &ProcessSettings {
        self.get(hardware().name)
            .expect("the table has a hardware process")
    }

    /// Every process with its settings, in table order.
    pub fn iter(&self) -> impl Iterator<Item = (&'static ProcessSpec, &ProcessSettings)> {
        PROCESSES.iter().zip(&self.settings)
    }

    /// Every process with its settings, to change, in table order.
    pub fn iter_mut(
        &mut self,
    ) -> impl Iterator<Item = (&'static ProcessSpec, &mut ProcessSettings)> {
        PROCESSES.iter().zip(&mut self.settings)
    }

    /// Validate every process's settings for a machine of `n_cpus` CPUs.
    pub fn validate(&self, n_cpus: usize) -> Result<(), SettingError> {
        for (spec, s) in self.iter() {
            s.validate(spec.name, n_cpus)?;
        }
        Ok(())
    }
}

impl Serialize for ProcessesConfig {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut m = s.serialize_map(Some(self.settings.len()))?;
        for (spec, settings) in self.iter() {
            m.serialize_entry(spec.name, settings)?;
        }
        m.end()
    }
}

impl<'de> Deserialize<'de> for ProcessesConfig {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Visitor;
        impl<'de> serde::de::Visitor<'de> for Visitor {
            type Value = ProcessesConfig;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a table of [processes.NAME] sections")
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(
                self,
                mut map: A,
            ) -> Result<ProcessesConfig, A::Error> {
                let mut c = ProcessesConfig::default();
                while let Some(name) = map.next_key::<String>()? {
                    let Some(slot) = c.get_mut(&name) else {
                        let known: Vec<&str> = names().collect();
                        return Err(serde::de::Error::custom(format!(
                            "unknown process `{name}`, expected one of {}",
                            known.join(", ")
                        )));
                    };
                    *slot = map.next_value()?;
                }
                Ok(c)
            }
        }
        d.deserialize_map(Visitor)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_codes_are_unique_and_codes_not_zero() {
        for (i, a) in PROCESSES.iter().enumerate() {
            assert_ne!(a.code, 0, "{}", a.name);
            for b in &PROCESSES[i + 1..] {
                assert_ne!(a.name, b.name);
                assert_ne!(a.code, b.code);
                assert_ne!(a.start_order, b.start_order);
            }
            assert_eq!(by_code(a.code), Some(a));
            assert_eq!(process(a.name), Some(a));
        }
    }

    #[test]
    fn the_control_path_is_one_loop_through_every_stage() {
        // Each control-path input is published by exactly one control-path
        // process; following them from the hardware visits every stage
        // once and comes back to the hardware.
        let hw = hardware();
        let mut at = hw;
        let mut visited = vec![hw.name];
        loop {
            let out = at.outputs[0];
            let next: Vec<_> = control_path().filter(|p| p.inputs.contains(&out)).collect();
            assert_eq!(next.len(), 1, "{out} feeds one process");
            at = next[0];
            if at.name == hw.name {
                break;
            }
            assert!(!visited.contains(&at.name), "{} twice", at.name);
            visited.push(at.name);
        }
        assert_eq!(visited.len(), control_path().count());
        // The table lists the control path in data-path order.
        assert_eq!(visited, control_path().map(|p| p.name).collect::<Vec<_>>());
        for p in control_path() {
            for i in p.inputs.iter().filter(|i| !EXTERNAL_INPUTS.contains(i)) {
                assert!(publisher_of(i).is_some(), "{i} has a publisher");
            }
        }
    }

    #[test]
    fn the_hardware_starts_last_and_the_observer_first() {
        let order = start_order();
        assert_eq!(order.last().unwrap().role, Role::Hardware);
        assert_eq!(order[0].role, Role::Observer);
    }

    #[test]
    fn settings_are_validated_with_their_key() {
        let c = ProcessesConfig::default();
        assert!(c.validate(2).is_ok());
        let mut c2 = c.clone();
        c2.get_mut(CONTROLLER).unwrap().priority = 0;
        assert_eq!(
            c2.validate(2).unwrap_err().key,
            "processes.controller.priority"
        );
        let mut c3 = c.clone();
        c3.get_mut(SENSOR).unwrap().cpus = vec![5];
        assert_eq!(c3.validate(2).unwrap_err().key, "processes.sensor.cpus");
        let mut c4 = c;
        c4.get_mut(SIM_HARDWARE).unwrap().deadline_us = 1500;
        assert_eq!(
            c4.validate(2).unwrap_err().key,
            "processes.sim-hardware.deadline_us"
        );
    }

    #[test]
    fn defaults_come_from_the_table() {
        let c = ProcessesConfig::default();
        for spec in PROCESSES {
            let s = c.get(spec.name).unwrap();
            assert_eq!(s.priority, spec.placement.priority);
            assert_eq!(s.cpus, spec.placement.cpus);
        }
        assert!(!c.get(RECORDER).unwrap().realtime);
        assert_eq!(c.hardware().priority, 90);
    }
}
