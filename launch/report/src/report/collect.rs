//! Merging a run directory into a [`Report`]: each process's histograms,
//! counters and real-time report, the exit statuses, and the trace's
//! tracking metrics.

use std::collections::BTreeMap;
use std::path::Path;

use runtime::rt::RtReport;
use runtime::timing::Summary;

use launch_config::LaunchConfig;

use super::{ProcessExit, Report, RtEntry, RECORDER};
use crate::metrics;

fn read_json(path: &Path) -> Option<serde_json::Value> {
    let text = std::fs::read_to_string(path).ok()?;
    serde_json::from_str(&text).ok()
}

fn u64_at(v: &serde_json::Value, key: &str) -> Option<u64> {
    v.get(key).and_then(serde_json::Value::as_u64)
}

/// Reads `NAME.hist.json`: histogram name → summary.
pub fn read_hist_json(dir: &Path, name: &str) -> Option<BTreeMap<String, Summary>> {
    let text = std::fs::read_to_string(dir.join(format!("{name}.hist.json"))).ok()?;
    serde_json::from_str(&text).ok()
}

/// What the per-process files of a run directory hold, gathered over the
/// processes in start order.
#[derive(Default)]
struct Gathered {
    /// `stages` of the report: histograms as `<hist>_us` per process.
    stages: BTreeMap<String, BTreeMap<String, Summary>>,
    /// `rt` of the report.
    rt: BTreeMap<String, RtEntry>,
    /// `lost` of each process's counters (0 if the counter is missing).
    lost_by_process: BTreeMap<String, u64>,
    /// `deadline_misses` of the processes that count them.
    misses_by_process: BTreeMap<String, u64>,
    /// sim-hardware's counters (`null` if missing).
    hw_counters: serde_json::Value,
    /// The recorder's counters (`null` if missing).
    recorder: serde_json::Value,
}

impl Gathered {
    /// Reads the files of process `name`, with a warning for each missing one.
    fn read_process(
        &mut self,
        dir: &Path,
        cfg: &LaunchConfig,
        name: &str,
        warnings: &mut Vec<String>,
    ) {
        self.read_hists(dir, name, warnings);
        let counters = self.read_counters(dir, name, warnings);
        if name == "sim-hardware" {
            self.hw_counters = counters.unwrap_or(serde_json::Value::Null);
        } else if name == RECORDER {
            self.recorder = counters.unwrap_or(serde_json::Value::Null);
        }
        self.rt
            .insert(name.to_string(), rt_entry(dir, cfg, name, warnings));
    }

    /// `NAME.hist.json` into `stages`, every histogram renamed `<hist>_us`.
    fn read_hists(&mut self, dir: &Path, name: &str, warnings: &mut Vec<String>) {
        match read_hist_json(dir, name) {
            Some(h) => {
                let h: BTreeMap<String, Summary> =
                    h.into_iter().map(|(k, v)| (format!("{k}_us"), v)).collect();
                self.stages.insert(name.to_string(), h);
            }
            None => warnings.push(format!("{name}: no histograms ({name}.hist.json missing)")),
        }
    }

    /// `NAME.counters.json`: its losses and deadline misses noted; returned.
    fn read_counters(
        &mut self,
        dir: &Path,
        name: &str,
        warnings: &mut Vec<String>,
    ) -> Option<serde_json::Value> {
        let counters = read_json(&dir.join(format!("{name}.counters.json")));
        match &counters {
            Some(c) => {
                self.lost_by_process
                    .insert(name.to_string(), u64_at(c, "lost").unwrap_or(0));
                if let Some(m) = u64_at(c, "deadline_misses") {
                    self.misses_by_process.insert(name.to_string(), m);
                }
            }
            None => warnings.push(format!(
                "{name}: no counters ({name}.counters.json missing)"
            )),
        }
        counters
    }
}

/// The real-time settings of process `name`: asked for in `cfg`, in effect
/// in `NAME.rt.json`; a warning for each refused setting or a missing file.
fn rt_entry(dir: &Path, cfg: &LaunchConfig, name: &str, warnings: &mut Vec<String>) -> RtEntry {
    let requested = cfg.processes.get(name).cloned().unwrap_or_default();
    let in_effect: Option<RtReport> = std::fs::read_to_string(dir.join(format!("{name}.rt.json")))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok());
    let refused = match &in_effect {
        Some(r) => !r.warnings.is_empty() || !r.satisfies(&runtime::rt::settings_of(&requested)),
        None => true,
    };
    if let Some(r) = &in_effect {
        for w in &r.warnings {
            warnings.push(format!("{name}: REAL-TIME SETTING REFUSED: {w}"));
        }
    } else {
        warnings.push(format!("{name}: no RT report ({name}.rt.json missing)"));
    }
    RtEntry {
        requested,
        in_effect,
        refused,
    }
}

/// The tracking metrics of the run's rows ([`crate::rows::load`]: the
/// recording, else `trace.csv`) as JSON (`null`, with a warning, if there
/// are none to read).
pub fn tracking(dir: &Path, cfg: &LaunchConfig, warnings: &mut Vec<String>) -> serde_json::Value {
    match crate::rows::load(dir, cfg.run.until_stopped) {
        Ok(loaded) => {
            for d in &loaded.damage {
                warnings.push(format!("recording not read whole: {d}"));
            }
            let rows = loaded.rows;
            // a run until stopped: the rows of its newest file
            let duration = if cfg.run.until_stopped {
                rows.last().map_or(0.0, |r| r.t_s) - rows.first().map_or(0.0, |r| r.t_s)
            } else {
                cfg.run.duration_s
            };
            let m = metrics::of_launch(&rows, cfg, duration, rows.len() as u64);
            serde_json::to_value(m).unwrap_or(serde_json::Value::Null)
        }
        Err(e) => {
            warnings.push(format!("no tracking metrics: {e}"));
            serde_json::Value::Null
        }
    }
}

/// Merges the run directory `dir` into a [`Report`] (does not write it).
/// `exits` are the processes' exit statuses; `prefix` the run's prefix.
pub fn collect(
    dir: &Path,
    cfg: &LaunchConfig,
    prefix: &str,
    exits: &BTreeMap<String, ProcessExit>,
    mut warnings: Vec<String>,
) -> Report {
    let names = super::processes_run(&cfg.redundancy);
    let mut g = Gathered::default();
    for &name in &names {
        g.read_process(dir, cfg, name, &mut warnings);
    }
    for (name, e) in exits {
        if !e.ok() {
            warnings.push(format!("{name}: {} ({})", e.exit, e.stopped));
        }
    }
    let hw = g.stages.get("sim-hardware");
    let e2e_latency_us = hw.and_then(|h| h.get("e2e_latency_us").copied());
    let tick_jitter_us = hw.and_then(|h| h.get("tick_jitter_us").copied());

    let tracking = tracking(dir, cfg, &mut warnings);

    let hw_counters = &g.hw_counters;
    let cycles = u64_at(hw_counters, "cycles").unwrap_or(0);
    let until_stopped = cfg.run.until_stopped;
    let operator = operator_log(dir, &mut warnings);
    let build = crate::build::Build::current();
    warnings.extend(build.warning());
    Report {
        prefix: prefix.to_string(),
        until_stopped,
        duration_s: if until_stopped {
            cycles as f64 * 1e-3
        } else {
            cfg.run.duration_s
        },
        cycles,
        cycles_planned: if until_stopped {
            cycles
        } else {
            u64_at(hw_counters, "cycles_planned").unwrap_or(cfg.cycles())
        },
        deadline_us: cfg.processes.hardware().deadline_us,
        deadline_misses: u64_at(hw_counters, "deadline_misses").unwrap_or(0),
        missing_commands: u64_at(hw_counters, "missing_commands").unwrap_or(0),
        redundancy: hw_counters
            .get("redundancy")
            .cloned()
            .unwrap_or(serde_json::Value::Null),
        lost_samples: g.lost_by_process.values().sum(),
        lost_by_process: g.lost_by_process,
        deadline_misses_by_process: g.misses_by_process,
        e2e_latency_us,
        tick_jitter_us,
        stages: g.stages,
        rt: g.rt,
        recorder: g.recorder,
        tracking,
        processes: exits.clone(),
        warnings,
        restarts: names.iter().map(|n| (n.to_string(), 0)).collect(),
        faults: Vec::new(),
        fault_steady_bound_deg: None,
        operator,
        build,
    }
}

/// The operator's commands and their answers, `operator.jsonl` of the
/// recorder (none if the file is missing; a line that is not JSON is
/// skipped with a warning).
pub fn operator_log(dir: &Path, warnings: &mut Vec<String>) -> Vec<serde_json::Value> {
    let Ok(text) = std::fs::read_to_string(dir.join("operator.jsonl")) else {
        return Vec::new();
    };
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        match serde_json::from_str(line) {
            Ok(v) => out.push(v),
            Err(e) => warnings.push(format!("operator.jsonl line {}: {e}", i + 1)),
        }
    }
    out
}
