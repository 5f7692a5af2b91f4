//! The per-process settings of the launch file (`[processes.NAME]`) and the
//! names of the processes of the stack.

use serde::{Deserialize, Serialize};

use crate::rt::RtSettings;

/// The processes of the stack, in data-path order, with their binaries.
pub const PROCESSES: [&str; 5] = [
    "sim-hardware",
    "sensor",
    "estimator",
    "controller",
    "allocator",
];

/// The binary of process `name` (next to the `stillwater` binary).
pub fn binary_name(name: &str) -> String {
    format!("stillwater-{name}")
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
    /// for `sim-hardware`, to the arrival of the winch command computed from
    /// it (the end-to-end deadline). At most one period (1000 µs).
    pub deadline_us: u32,
}

impl Default for ProcessSettings {
    fn default() -> Self {
        ProcessSettings {
            realtime: true,
            priority: 80,
            cpus: vec![],
            mlockall: true,
            deadline_us: 800,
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

    /// What the RT setup is asked for.
    pub fn rt(&self) -> RtSettings {
        RtSettings {
            priority: self.realtime.then_some(self.priority),
            cpus: self.cpus.clone(),
            mlockall: self.mlockall,
            prefault_stack_kib: 256,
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

/// `[processes]`: one section per process, plus the recorder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ProcessesConfig {
    /// `[processes.sim-hardware]`: the clock and the physics.
    #[serde(rename = "sim-hardware")]
    pub sim_hardware: ProcessSettings,
    /// `[processes.sensor]`.
    pub sensor: ProcessSettings,
    /// `[processes.estimator]`.
    pub estimator: ProcessSettings,
    /// `[processes.controller]`.
    pub controller: ProcessSettings,
    /// `[processes.allocator]`.
    pub allocator: ProcessSettings,
    /// The recorder is off the control path: SCHED_OTHER by default.
    pub recorder: ProcessSettings,
}

impl Default for ProcessesConfig {
    fn default() -> Self {
        // The clock highest, then the chain in data-path order, so a stage
        // that becomes ready pre-empts the one that fed it only when that
        // one is done with its cycle. The chain on one CPU (the second), the
        // recorder on the first: on a 2-CPU machine the lowest latency by far
        // (docs/BENCHMARKS.md), and `launch/default.toml` says the same.
        let chain = |priority| ProcessSettings {
            priority,
            cpus: vec![1],
            ..Default::default()
        };
        ProcessesConfig {
            sim_hardware: chain(90),
            sensor: chain(85),
            estimator: chain(84),
            controller: chain(83),
            allocator: chain(82),
            recorder: ProcessSettings {
                realtime: false,
                priority: 1,
                cpus: vec![0],
                mlockall: false,
                ..Default::default()
            },
        }
    }
}

impl ProcessesConfig {
    /// The settings of process `name` (`recorder` included).
    pub fn get(&self, name: &str) -> Option<&ProcessSettings> {
        match name {
            "sim-hardware" => Some(&self.sim_hardware),
            "sensor" => Some(&self.sensor),
            "estimator" => Some(&self.estimator),
            "controller" => Some(&self.controller),
            "allocator" => Some(&self.allocator),
            "recorder" => Some(&self.recorder),
            _ => None,
        }
    }

    /// Validate every process's settings for a machine of `n_cpus` CPUs.
    pub fn validate(&self, n_cpus: usize) -> Result<(), SettingError> {
        for name in PROCESSES.iter().copied().chain(["recorder"]) {
            if let Some(s) = self.get(name) {
                s.validate(name, n_cpus)?;
            }
        }
        Ok(())
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_are_validated_with_their_key() {
        let c = ProcessesConfig::default();
        assert!(c.validate(2).is_ok());
        let mut c2 = c.clone();
        c2.controller.priority = 0;
        assert_eq!(
            c2.validate(2).unwrap_err().key,
            "processes.controller.priority"
        );
        let mut c3 = c.clone();
        c3.sensor.cpus = vec![5];
        assert_eq!(c3.validate(2).unwrap_err().key, "processes.sensor.cpus");
        let mut c4 = c;
        c4.sim_hardware.deadline_us = 1500;
        assert_eq!(
            c4.validate(2).unwrap_err().key,
            "processes.sim-hardware.deadline_us"
        );
    }
}
