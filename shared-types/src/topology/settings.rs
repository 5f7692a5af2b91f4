//! The launch file's settings of the topology: `[processes.NAME]` (how
//! each process of the table runs) and `[redundancy]` (whether the standby
//! chain runs, and how the drives choose between the chains).

use serde::{Deserialize, Serialize};

use super::{hardware, names, ProcessSpec, Role, PROCESSES};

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
    /// A stage only: wake this long (µs) before its next sample is due and
    /// step a scratch copy of the stage on the last sample, so that its
    /// code and data are in the caches when the sample comes (output
    /// dropped, nothing published); 0: no warm-up. Up to
    /// [`MAX_WARM_LEAD_US`] (`docs/BENCHMARKS.md`, "The levers").
    pub warm_lead_us: u32,
    /// Keep every CPU of `cpus` from halting when it goes idle: a
    /// SCHED_IDLE thread of this process spins on each whenever nothing
    /// else runs there (`runtime::rt::keep_awake`). It costs the whole CPU
    /// (busy all the time) and buys wake-ups without a halt's exit and the
    /// chain's caches kept: on this kind of virtual host the stack's e2e
    /// p50 fell from 67–97 to 56–57 µs (`docs/BENCHMARKS.md`, "The chain's
    /// CPU kept out of the halt"). Needs `cpus`.
    pub keep_awake: bool,
}

/// The largest `warm_lead_us`: half a period.
pub const MAX_WARM_LEAD_US: u32 = 500;

/// The warm-up lead of the primary chain's stages by default. The four
/// stages' warm-ups are due at the same time and run one after another,
/// 15–20 µs each with their wake on a virtual CPU: from 200 µs ahead they
/// are done before the hardware wakes, where from 100 µs one was still
/// running at the tick in 34–100 % of the cycles and held off its stage's
/// real step (`docs/BENCHMARKS.md`, "The warm-ups against the tick"). A
/// warm-up that would not end before the tick is left out
/// (`runtime::cycle::WARM_GUARD_NS`).
pub const DEFAULT_WARM_LEAD_US: u32 = 200;

/// Every field of [`ProcessSettings`], each optional: a launch file's
/// section sets only the keys it names, the rest stay the table's defaults.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct SettingsPatch {
    realtime: Option<bool>,
    priority: Option<u8>,
    cpus: Option<Vec<usize>>,
    mlockall: Option<bool>,
    deadline_us: Option<u32>,
    binary: Option<String>,
    warm_lead_us: Option<u32>,
    keep_awake: Option<bool>,
}

impl SettingsPatch {
    fn apply(self, s: &mut ProcessSettings) {
        let SettingsPatch {
            realtime,
            priority,
            cpus,
            mlockall,
            deadline_us,
            binary,
            warm_lead_us,
            keep_awake,
        } = self;
        s.realtime = realtime.unwrap_or(s.realtime);
        s.priority = priority.unwrap_or(s.priority);
        s.cpus = cpus.unwrap_or(std::mem::take(&mut s.cpus));
        s.mlockall = mlockall.unwrap_or(s.mlockall);
        s.deadline_us = deadline_us.unwrap_or(s.deadline_us);
        s.binary = binary.unwrap_or(std::mem::take(&mut s.binary));
        s.warm_lead_us = warm_lead_us.unwrap_or(s.warm_lead_us);
        s.keep_awake = keep_awake.unwrap_or(s.keep_awake);
    }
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
            warm_lead_us: 0,
            keep_awake: false,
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
            warm_lead_us: spec.placement.warm_lead_us,
            keep_awake: spec.placement.keep_awake,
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
        if self.warm_lead_us > MAX_WARM_LEAD_US {
            return Err(SettingError {
                key: key("warm_lead_us"),
                message: format!(
                    "must be in 0..={MAX_WARM_LEAD_US} µs (0: no warm-up; at most half the \
                     period), got {}",
                    self.warm_lead_us
                ),
            });
        }
        if self.keep_awake && self.cpus.is_empty() {
            return Err(SettingError {
                key: key("keep_awake"),
                message: "keeps the process's own CPUs awake: set `cpus` too".to_string(),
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

/// `[redundancy]`: the hot-standby chain and how the drives choose between
/// the two chains' commands (`docs/redundancy.md`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RedundancyConfig {
    /// Run the standby chain (`sensor-b` … `allocator-b`) beside the
    /// primary; false: the primary alone (a stage's outage then brakes the
    /// drives until it is back).
    pub standby: bool,
    /// In a cycle whose command comes first from the chain that does not
    /// lead, the drives wait this long after the cycle's tick (µs) for the
    /// leading chain's command before they take the other's (a failover):
    /// longer than the leading chain's own latency, shorter than the
    /// end-to-end deadline.
    pub failover_us: u32,
    /// The two chains' commands of a cycle disagree when a cable's tensions
    /// differ by more than this (N).
    pub disagree_n: f64,
    /// The primary leads again after a failover once its commands agreed
    /// with the standby's in this many cycles in a row.
    pub rejoin_cycles: u32,
}

impl Default for RedundancyConfig {
    fn default() -> Self {
        RedundancyConfig {
            standby: true,
            failover_us: 700,
            disagree_n: 3.0,
            rejoin_cycles: 200,
        }
    }
}

impl RedundancyConfig {
    /// Refuse values that cannot work, naming the key.
    pub fn validate(&self, deadline_us: u32) -> Result<(), SettingError> {
        let err = |key: &str, message: String| SettingError {
            key: format!("redundancy.{key}"),
            message,
        };
        if !(50..deadline_us.max(51)).contains(&self.failover_us) {
            return Err(err(
                "failover_us",
                format!(
                    "must be in 50..{deadline_us} µs (below the end-to-end deadline \
                     processes.sim-hardware.deadline_us), got {}",
                    self.failover_us
                ),
            ));
        }
        if !(self.disagree_n.is_finite() && self.disagree_n > 0.0) {
            return Err(err(
                "disagree_n",
                format!("must be a positive number of N, got {}", self.disagree_n),
            ));
        }
        if !(1..=60_000).contains(&self.rejoin_cycles) {
            return Err(err(
                "rejoin_cycles",
                format!("must be in 1..=60000 cycles, got {}", self.rejoin_cycles),
            ));
        }
        Ok(())
    }

    /// Whether process `spec` runs under this configuration.
    pub fn runs(&self, spec: &ProcessSpec) -> bool {
        self.standby || !spec.is_standby()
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
            if s.warm_lead_us > 0 && spec.role != Role::Stage {
                return Err(SettingError {
                    key: format!("processes.{}.warm_lead_us", spec.name),
                    message: format!(
                        "only a stage warms its caches before its input; {} is {}: set 0",
                        spec.name,
                        match spec.role {
                            Role::Hardware => "the hardware",
                            _ => "an observer",
                        }
                    ),
                });
            }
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
                    map.next_value::<SettingsPatch>()?.apply(slot);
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
    use crate::topology::{CONTROLLER, RECORDER, SENSOR, SIM_HARDWARE};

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
        // the primary chain's stages warm up before their samples, nothing
        // else does
        for spec in PROCESSES {
            let primary_stage =
                spec.role == Role::Stage && spec.chain == Some(crate::topology::Chain::Primary);
            let want = if primary_stage {
                DEFAULT_WARM_LEAD_US
            } else {
                0
            };
            assert_eq!(
                c.get(spec.name).unwrap().warm_lead_us,
                want,
                "{}",
                spec.name
            );
        }
    }

    #[test]
    fn a_section_sets_only_the_keys_it_names() {
        #[derive(Deserialize)]
        struct File {
            processes: ProcessesConfig,
        }
        let f: File = toml::from_str(
            "[processes.estimator]\ncpus = [0]\n[processes.controller]\nwarm_lead_us = 0\n",
        )
        .unwrap();
        let table = ProcessesConfig::default();
        let est = f.processes.get(crate::topology::ESTIMATOR).unwrap();
        let table_est = table.get(crate::topology::ESTIMATOR).unwrap();
        assert_eq!(est.cpus, [0]);
        assert_eq!(
            (est.priority, est.warm_lead_us, est.deadline_us),
            (
                table_est.priority,
                DEFAULT_WARM_LEAD_US,
                table_est.deadline_us
            )
        );
        assert_eq!(f.processes.get(CONTROLLER).unwrap().warm_lead_us, 0);
        assert_eq!(
            f.processes.get(CONTROLLER).unwrap().priority,
            table.get(CONTROLLER).unwrap().priority
        );
        let bad = toml::from_str::<File>("[processes.sensor]\nwarm_lead = 5\n");
        assert!(bad.is_err(), "an unknown key is refused");
    }

    #[test]
    fn a_warm_up_is_a_stage_s_and_at_most_half_a_period() {
        let mut c = ProcessesConfig::default();
        c.get_mut(SENSOR).unwrap().warm_lead_us = MAX_WARM_LEAD_US;
        assert!(c.validate(2).is_ok());
        c.get_mut(SENSOR).unwrap().warm_lead_us = MAX_WARM_LEAD_US + 1;
        assert_eq!(
            c.validate(2).unwrap_err().key,
            "processes.sensor.warm_lead_us"
        );
        let mut c = ProcessesConfig::default();
        c.get_mut(SIM_HARDWARE).unwrap().warm_lead_us = 100;
        let e = c.validate(2).unwrap_err();
        assert_eq!(e.key, "processes.sim-hardware.warm_lead_us");
        assert!(e.message.contains("only a stage"), "{e}");
        let mut c = ProcessesConfig::default();
        c.get_mut(RECORDER).unwrap().warm_lead_us = 100;
        assert_eq!(
            c.validate(2).unwrap_err().key,
            "processes.recorder.warm_lead_us"
        );
    }

    #[test]
    fn the_clock_keeps_its_cpu_awake_and_keep_awake_needs_cpus() {
        let c = ProcessesConfig::default();
        assert!(c.get(SIM_HARDWARE).unwrap().keep_awake);
        assert!(!c.get(SENSOR).unwrap().keep_awake);
        #[derive(Deserialize)]
        struct File {
            processes: ProcessesConfig,
        }
        let f: File = toml::from_str("[processes.sim-hardware]\nkeep_awake = false\n").unwrap();
        assert!(!f.processes.get(SIM_HARDWARE).unwrap().keep_awake);
        let mut c = ProcessesConfig::default();
        c.get_mut(SENSOR).unwrap().keep_awake = true;
        assert!(c.validate(2).is_ok());
        c.get_mut(SENSOR).unwrap().cpus.clear();
        let e = c.validate(2).unwrap_err();
        assert_eq!(e.key, "processes.sensor.keep_awake");
        assert!(e.message.contains("cpus"), "{e}");
    }
}
