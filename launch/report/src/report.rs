//! The report of a `stillwater run`: everything the processes left in the
//! run directory merged into `report.json`, a printed table, and SVG plots.
//!
//! Inputs (see `docs/process-contract.md`): `NAME.hist.json` (µs summaries
//! per histogram), `NAME.<hist>.hgrm` (percentile distributions),
//! `NAME.counters.json`, `NAME.rt.json`, the recorder's `trace.csv`, and the
//! exit status of every process (known to the supervisor only).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use runtime::rt::RtReport;
use runtime::timing::Summary;
use serde::{Deserialize, Serialize};
use shared_types::topology::{self, ProcessSettings};

mod collect;
mod hgrm;
mod render;
mod table;

pub use collect::{collect, read_hist_json, tracking};
pub use hgrm::{buckets_from_hgrm, parse_hgrm, percentile_curve, read_hgrm, HgrmRow};
pub use render::render_plots;
pub use table::table;

/// The recorder's name (files, `[processes.recorder]`).
pub const RECORDER: &str = topology::RECORDER;

/// How a process ended.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct ProcessExit {
    /// Its pid (0: never started).
    pub pid: u32,
    /// "exit N", "signal N (NAME)", "not started" or "unknown".
    pub exit: String,
    /// The exit code, if it exited.
    pub code: Option<i32>,
    /// The signal that ended it, if any.
    pub signal: Option<i32>,
    /// How it was stopped: "by itself", "SIGTERM", "SIGKILL after timeout", "not started".
    pub stopped: String,
}

impl ProcessExit {
    /// Exited with code 0.
    pub fn ok(&self) -> bool {
        self.code == Some(0)
    }
}

/// The real-time settings of one process: asked for and in effect.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RtEntry {
    /// What `[processes.NAME]` asked for.
    pub requested: ProcessSettings,
    /// What took effect (`NAME.rt.json`); `None` if the file is missing.
    pub in_effect: Option<RtReport>,
    /// True if any setting was refused (or the report is missing).
    pub refused: bool,
}

/// `report.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Report {
    /// The run's iceoryx2 prefix.
    pub prefix: String,
    /// The run ran until stopped (`run.until_stopped`).
    #[serde(default)]
    pub until_stopped: bool,
    /// `run.duration_s`; until stopped: how long it ran (s).
    pub duration_s: f64,
    /// Cycles sim-hardware ticked.
    pub cycles: u64,
    /// Cycles of the scenario.
    pub cycles_planned: u64,
    /// `processes.sim-hardware.deadline_us`: sample to winch command.
    pub deadline_us: u32,
    /// Cycles whose command came later than `deadline_us`, or not at all.
    pub deadline_misses: u64,
    /// Cycles that got no command at all.
    pub missing_commands: u64,
    /// What the drives did with the two chains (`[redundancy]`): cycles
    /// each served (`served_by`: primary, standby), comparisons and
    /// disagreements, failovers and handbacks with their cycles (the
    /// hardware's counters; after a restart of the hardware, its last
    /// instance's). Null for a hardware that does not say.
    #[serde(default)]
    pub redundancy: serde_json::Value,
    /// Samples lost, summed over the processes (recorder included).
    pub lost_samples: u64,
    /// The same per process.
    pub lost_by_process: BTreeMap<String, u64>,
    /// Per-process deadline misses (stages: output age over their deadline).
    pub deadline_misses_by_process: BTreeMap<String, u64>,
    /// Sensor sample to winch command arrival (sim-hardware).
    pub e2e_latency_us: Option<Summary>,
    /// Actual minus ideal wake-up of sim-hardware's 1 kHz clock.
    pub tick_jitter_us: Option<Summary>,
    /// Every histogram of every process, as `stages.NAME.<hist>_us`
    /// (`input_age_us`, `compute_us`, `output_age_us`, `period_us`, ...).
    pub stages: BTreeMap<String, BTreeMap<String, Summary>>,
    /// Real-time settings per process.
    pub rt: BTreeMap<String, RtEntry>,
    /// The recorder's counters (`recorder.counters.json`).
    pub recorder: serde_json::Value,
    /// Tracking metrics of the recorded trace (as `metrics.json` of `sim`).
    pub tracking: serde_json::Value,
    /// How each process ended.
    pub processes: BTreeMap<String, ProcessExit>,
    /// Everything that went wrong or was refused, one line each.
    pub warnings: Vec<String>,
    /// Restarts per process (every process of the run, 0 if none).
    #[serde(default)]
    pub restarts: BTreeMap<String, u32>,
    /// Every fault the supervisor saw (killed, died, hung), in order.
    #[serde(default)]
    pub faults: Vec<crate::faults::FaultRecord>,
    /// The steady tracking bound the faults' recovery is measured against
    /// (deg); see [`crate::faults::steady_bound_deg`].
    #[serde(default)]
    pub fault_steady_bound_deg: Option<f64>,
    /// Every operator command the controller answered, in order (time,
    /// issuer pid, command, answer), from `operator.jsonl`.
    #[serde(default)]
    pub operator: Vec<serde_json::Value>,
    /// How the binaries were built (release, profile-guided, LTO).
    #[serde(default)]
    pub build: crate::build::Build,
}

impl Report {
    /// True if every process exited 0 and the trace exists.
    pub fn all_exited_ok(&self) -> bool {
        !self.processes.is_empty() && self.processes.values().all(ProcessExit::ok)
    }
}

/// All process names of a run in the order they start in (the topology
/// table's start order: recorder first, the hardware last).
pub fn all_processes() -> Vec<&'static str> {
    topology::start_order().iter().map(|p| p.name).collect()
}

/// The processes of a run with `redundancy`, in start order (the standby
/// chain's only when it ran).
pub fn processes_run(redundancy: &topology::RedundancyConfig) -> Vec<&'static str> {
    topology::start_order()
        .into_iter()
        .filter(|p| redundancy.runs(p))
        .map(|p| p.name)
        .collect()
}

/// Writes `report.json` into `dir`.
pub fn write(dir: &Path, r: &Report) -> anyhow::Result<PathBuf> {
    let path = dir.join("report.json");
    std::fs::write(&path, serde_json::to_string_pretty(r)? + "\n")?;
    Ok(path)
}

/// Reads `report.json` of `dir`.
pub fn read(dir: &Path) -> anyhow::Result<Report> {
    let path = dir.join("report.json");
    let text = std::fs::read_to_string(&path)
        .map_err(|e| anyhow::anyhow!("cannot read {}: {e}", path.display()))?;
    serde_json::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    use launch_config::LaunchConfig;

    #[test]
    fn table_of_an_empty_run_directory_says_what_is_missing() {
        let dir = std::env::temp_dir().join(format!("sw-report-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let cfg = LaunchConfig::default();
        let mut exits = BTreeMap::new();
        exits.insert(
            "sensor".to_string(),
            ProcessExit {
                pid: 1,
                exit: "signal 9 (SIGKILL)".into(),
                code: None,
                signal: Some(9),
                stopped: "SIGKILL after timeout".into(),
            },
        );
        let r = collect(&dir, &cfg, "sw_test_", &exits, vec![]);
        assert_eq!(r.cycles, 0);
        assert!(r.e2e_latency_us.is_none());
        assert!(!r.all_exited_ok());
        assert!(r.warnings.iter().any(|w| w.contains("sensor.hist.json")));
        let t = table(&r);
        assert!(t.contains("!!! process sensor"), "{t}");
        // the report says how it was built, in the table's first line too
        assert_eq!(r.build, crate::build::Build::current());
        assert!(t.lines().next().unwrap().ends_with(r.build.name()), "{t}");
        // Round trip through report.json.
        write(&dir, &r).unwrap();
        let back = read(&dir).unwrap();
        assert_eq!(back.processes, r.processes);
        assert_eq!(back.build, r.build);
        // a report.json written before `build` existed still reads
        let mut old: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap())
                .unwrap();
        old.as_object_mut().unwrap().remove("build");
        std::fs::write(dir.join("report.json"), old.to_string()).unwrap();
        assert_eq!(read(&dir).unwrap().build, crate::build::Build::default());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
