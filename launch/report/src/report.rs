//! The report of a `stillwater run`: everything the processes left in the
//! run directory merged into `report.json`, a printed table, and SVG plots.
//!
//! Inputs (see `docs/process-contract.md`): `NAME.hist.json` (µs summaries
//! per histogram), `NAME.<hist>.hgrm` (percentile distributions),
//! `NAME.counters.json`, `NAME.rt.json`, the recorder's `trace.csv`, and the
//! exit status of every process (known to the supervisor only).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use runtime::rt::RtReport;
use runtime::timing::Summary;
use serde::{Deserialize, Serialize};
use shared_types::topology::{self, ProcessSettings};

use launch_config::LaunchConfig;
use recorder::trace;

use crate::metrics;
use crate::plots;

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
    /// `run.duration_s`.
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

/// Merges the run directory `dir` into a [`Report`] (does not write it).
/// `exits` are the processes' exit statuses; `prefix` the run's prefix.
pub fn collect(
    dir: &Path,
    cfg: &LaunchConfig,
    prefix: &str,
    exits: &BTreeMap<String, ProcessExit>,
    mut warnings: Vec<String>,
) -> Report {
    let names = all_processes();
    let mut stages = BTreeMap::new();
    let mut rt = BTreeMap::new();
    let mut lost_by_process = BTreeMap::new();
    let mut misses_by_process = BTreeMap::new();
    let mut hw_counters = serde_json::Value::Null;
    let mut recorder = serde_json::Value::Null;
    for &name in &names {
        match read_hist_json(dir, name) {
            Some(h) => {
                let h: BTreeMap<String, Summary> =
                    h.into_iter().map(|(k, v)| (format!("{k}_us"), v)).collect();
                stages.insert(name.to_string(), h);
            }
            None => warnings.push(format!("{name}: no histograms ({name}.hist.json missing)")),
        }
        let counters = read_json(&dir.join(format!("{name}.counters.json")));
        match &counters {
            Some(c) => {
                lost_by_process.insert(name.to_string(), u64_at(c, "lost").unwrap_or(0));
                if let Some(m) = u64_at(c, "deadline_misses") {
                    misses_by_process.insert(name.to_string(), m);
                }
            }
            None => warnings.push(format!(
                "{name}: no counters ({name}.counters.json missing)"
            )),
        }
        if name == "sim-hardware" {
            hw_counters = counters.unwrap_or(serde_json::Value::Null);
        } else if name == RECORDER {
            recorder = counters.unwrap_or(serde_json::Value::Null);
        }
        let requested = cfg.processes.get(name).cloned().unwrap_or_default();
        let in_effect: Option<RtReport> =
            std::fs::read_to_string(dir.join(format!("{name}.rt.json")))
                .ok()
                .and_then(|t| serde_json::from_str(&t).ok());
        let refused = match &in_effect {
            Some(r) => {
                !r.warnings.is_empty() || !r.satisfies(&runtime::rt::settings_of(&requested))
            }
            None => true,
        };
        if let Some(r) = &in_effect {
            for w in &r.warnings {
                warnings.push(format!("{name}: REAL-TIME SETTING REFUSED: {w}"));
            }
        } else {
            warnings.push(format!("{name}: no RT report ({name}.rt.json missing)"));
        }
        rt.insert(
            name.to_string(),
            RtEntry {
                requested,
                in_effect,
                refused,
            },
        );
    }
    for (name, e) in exits {
        if !e.ok() {
            warnings.push(format!("{name}: {} ({})", e.exit, e.stopped));
        }
    }
    let hw = stages.get("sim-hardware");
    let e2e_latency_us = hw.and_then(|h| h.get("e2e_latency_us").copied());
    let tick_jitter_us = hw.and_then(|h| h.get("tick_jitter_us").copied());

    let tracking = match trace::read_trace(&dir.join("trace.csv")) {
        Ok(rows) => {
            let m = metrics::of_launch(&rows, cfg, cfg.run.duration_s, rows.len() as u64);
            serde_json::to_value(m).unwrap_or(serde_json::Value::Null)
        }
        Err(e) => {
            warnings.push(format!("no tracking metrics: {e}"));
            serde_json::Value::Null
        }
    };

    Report {
        prefix: prefix.to_string(),
        duration_s: cfg.run.duration_s,
        cycles: u64_at(&hw_counters, "cycles").unwrap_or(0),
        cycles_planned: u64_at(&hw_counters, "cycles_planned").unwrap_or(cfg.cycles()),
        deadline_us: cfg.processes.hardware().deadline_us,
        deadline_misses: u64_at(&hw_counters, "deadline_misses").unwrap_or(0),
        missing_commands: u64_at(&hw_counters, "missing_commands").unwrap_or(0),
        lost_samples: lost_by_process.values().sum(),
        lost_by_process,
        deadline_misses_by_process: misses_by_process,
        e2e_latency_us,
        tick_jitter_us,
        stages,
        rt,
        recorder,
        tracking,
        processes: exits.clone(),
        warnings,
        restarts: names.iter().map(|n| (n.to_string(), 0)).collect(),
        faults: Vec::new(),
        fault_steady_bound_deg: None,
    }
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

fn fmt_us(v: f64) -> String {
    if v >= 1000.0 {
        format!("{v:.0}")
    } else {
        format!("{v:.1}")
    }
}

fn lat_row(s: &mut String, name: &str, v: Option<&Summary>) {
    match v {
        Some(v) if v.count > 0 => {
            let _ = writeln!(
                s,
                "  {name:<26}{:>8} {:>8} {:>8} {:>8} {:>8} {:>8}",
                v.count,
                fmt_us(v.p50),
                fmt_us(v.p99),
                fmt_us(v.p999),
                fmt_us(v.p9999),
                fmt_us(v.max)
            );
        }
        _ => {
            let _ = writeln!(s, "  {name:<26}{:>8}", "-");
        }
    }
}

/// The printed table of a report.
pub fn table(r: &Report) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "stillwater run: {} of {} cycles, {:.1} s, prefix {}",
        r.cycles, r.cycles_planned, r.duration_s, r.prefix
    );
    let _ = writeln!(
        s,
        "  {:<26}{:>8} {:>8} {:>8} {:>8} {:>8} {:>8}",
        "latency [µs]", "count", "p50", "p99", "p99.9", "p99.99", "max"
    );
    lat_row(
        &mut s,
        "end to end (sample->cmd)",
        r.e2e_latency_us.as_ref(),
    );
    lat_row(&mut s, "tick jitter", r.tick_jitter_us.as_ref());
    for name in all_processes() {
        if name == "sim-hardware" {
            continue;
        }
        let st = r.stages.get(name);
        lat_row(
            &mut s,
            &format!("input age {name}"),
            st.and_then(|h| h.get("input_age_us")),
        );
    }
    let _ = writeln!(
        s,
        "  {:<26}{:>8} {:>8} {:>8}",
        "compute [µs]", "p50", "p99", "max"
    );
    for name in all_processes() {
        match r.stages.get(name).and_then(|h| h.get("compute_us")) {
            Some(c) if c.count > 0 => {
                let _ = writeln!(
                    s,
                    "  {name:<26}{:>8} {:>8} {:>8}",
                    fmt_us(c.p50),
                    fmt_us(c.p99),
                    fmt_us(c.max)
                );
            }
            _ => {
                let _ = writeln!(s, "  {name:<26}{:>8}", "-");
            }
        }
    }
    let _ = writeln!(
        s,
        "deadline {} µs: {} misses, {} missing commands (of {} cycles)",
        r.deadline_us, r.deadline_misses, r.missing_commands, r.cycles
    );
    let per: Vec<String> = r
        .lost_by_process
        .iter()
        .filter(|(_, n)| **n > 0)
        .map(|(k, n)| format!("{k} {n}"))
        .collect();
    let _ = writeln!(
        s,
        "lost samples: {}{}",
        r.lost_samples,
        if per.is_empty() {
            String::new()
        } else {
            format!(" ({})", per.join(", "))
        }
    );
    if let Some(obj) = r.recorder.as_object() {
        let g = |k: &str| obj.get(k).and_then(|v| v.as_u64()).unwrap_or(0);
        let _ = writeln!(
            s,
            "recorder: {} rows, {} incomplete cycles, {} late samples",
            g("rows"),
            g("incomplete_cycles"),
            g("late_samples")
        );
    }
    let _ = writeln!(s, "real-time settings in effect:");
    for name in all_processes() {
        let Some(e) = r.rt.get(name) else { continue };
        match &e.in_effect {
            Some(x) => {
                let _ = writeln!(
                    s,
                    "  {name:<14}{:<12}{:>3}  cpus {:?}  mlockall {}{}",
                    x.policy,
                    x.priority,
                    x.cpus,
                    if x.mlockall { "yes" } else { "no" },
                    if e.refused { "   <-- NOT AS ASKED" } else { "" }
                );
                for w in &x.warnings {
                    let _ = writeln!(s, "  !!! {name}: REAL-TIME SETTING REFUSED: {w}");
                }
            }
            None => {
                let _ = writeln!(s, "  {name:<14}no RT report");
            }
        }
    }
    tracking_rows(&mut s, &r.tracking);
    let bad: Vec<String> = r
        .processes
        .iter()
        .filter(|(_, e)| !e.ok())
        .map(|(k, e)| format!("{k}: {} ({})", e.exit, e.stopped))
        .collect();
    if bad.is_empty() && !r.processes.is_empty() {
        let _ = writeln!(s, "processes: all {} exited 0", r.processes.len());
    } else {
        for b in bad {
            let _ = writeln!(s, "!!! process {b}");
        }
    }
    if !r.faults.is_empty() {
        let opt = |v: Option<f64>, p: usize| v.map_or("-".to_string(), |x| format!("{x:.p$}"));
        let _ = writeln!(
            s,
            "faults (steady bound {} deg):   t [s]  kind    detect  restart  outage [ms]  peak [deg]  recovery [s]",
            opt(r.fault_steady_bound_deg, 3)
        );
        for f in &r.faults {
            let _ = writeln!(
                s,
                "  {:<14}{:>16.3}  {:<7}{:>7.0}{:>9}{:>13}{:>12}{:>14}",
                f.process,
                f.time_s,
                f.kind,
                f.detected_after_ms,
                opt(f.restarted_after_ms, 0),
                opt(f.outage_ms, 0),
                opt(f.peak_excursion_deg, 3),
                opt(f.recovery_s, 2)
            );
        }
        let restarted: Vec<String> = r
            .restarts
            .iter()
            .filter(|(_, n)| **n > 0)
            .map(|(k, n)| format!("{k} {n}"))
            .collect();
        let _ = writeln!(s, "restarts: {}", restarted.join(", "));
    }
    s
}

/// The tracking part of the table, from the metrics as JSON (a metric
/// that is not defined is `null` there and printed as `-`).
fn tracking_rows(s: &mut String, t: &serde_json::Value) {
    if t.is_null() {
        let _ = writeln!(s, "tracking: no trace");
        return;
    }
    let axis3 = |v: &serde_json::Value, prec: usize| -> String {
        (0..3)
            .map(|i| match v.get(i).and_then(serde_json::Value::as_f64) {
                Some(x) => format!("{x:>9.prec$}"),
                None => format!("{:>9}", "-"),
            })
            .collect::<Vec<_>>()
            .join(" ")
    };
    let after = t.get("error_deg").map(|_| "t>=3s").unwrap_or_default();
    let _ = writeln!(
        s,
        "tracking ({} rows recorded):",
        t.get("cycles")
            .and_then(serde_json::Value::as_u64)
            .unwrap_or(0)
    );
    let _ = writeln!(s, "  {:<40}{:>9} {:>9} {:>9}", "", "alpha", "beta", "gamma");
    let rows = [
        (
            format!("tracking error max [deg] {after}"),
            &t["error_deg"]["max_abs_after_3s"],
        ),
        (
            format!("tracking error rms [deg] {after}"),
            &t["error_deg"]["rms_after_3s"],
        ),
        (
            "estimate error max [deg]".to_string(),
            &t["estimate_error_deg"]["max_abs"],
        ),
        (
            "estimate error rms [deg]".to_string(),
            &t["estimate_error_deg"]["rms"],
        ),
    ];
    for (name, v) in rows {
        let _ = writeln!(s, "  {name:<40}{}", axis3(v, 4));
    }
    let tn = &t["tension_n"];
    let f = |v: &serde_json::Value| v.as_f64().map_or("-".to_string(), |x| format!("{x:.2}"));
    let _ = writeln!(
        s,
        "  tensions [N]: min {}  max {}  saturated cycles {}",
        f(&tn["min"]),
        f(&tn["max"]),
        tn["saturated_cycles"].as_u64().unwrap_or(0)
    );
}

/// One row of an `.hgrm` file: value (µs), percentile (0..1), cumulative count.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HgrmRow {
    /// Value (µs).
    pub value_us: f64,
    /// Fraction of samples at or below the value (0..=1).
    pub quantile: f64,
    /// Samples at or below the value.
    pub total: u64,
}

/// Parses an HdrHistogram percentile distribution (`.hgrm`).
pub fn parse_hgrm(text: &str) -> Vec<HgrmRow> {
    text.lines()
        .filter_map(|l| {
            let l = l.trim();
            if l.is_empty() || l.starts_with('#') || l.starts_with("Value") {
                return None;
            }
            let mut it = l.split_whitespace();
            let value_us = it.next()?.parse().ok()?;
            let quantile = it.next()?.parse().ok()?;
            let total = it.next()?.parse().ok()?;
            Some(HgrmRow {
                value_us,
                quantile,
                total,
            })
        })
        .collect()
}

/// Reads `dir/NAME.HIST.hgrm`, if present and not empty.
pub fn read_hgrm(dir: &Path, name: &str, hist: &str) -> Option<Vec<HgrmRow>> {
    let text = std::fs::read_to_string(dir.join(format!("{name}.{hist}.hgrm"))).ok()?;
    let rows = parse_hgrm(&text);
    (!rows.is_empty()).then_some(rows)
}

/// Percentile curve `(percentile 0..100, value µs)` for [`plots::plot_percentiles`].
pub fn percentile_curve(rows: &[HgrmRow]) -> Vec<(f64, f64)> {
    rows.iter()
        .map(|r| (r.quantile * 100.0, r.value_us))
        .collect()
}

/// Uniform histogram buckets `(lower edge µs, count)` from a percentile
/// distribution: the count between two consecutive rows is put in the bucket
/// of the upper row's value (exact to the `.hgrm`'s resolution). About
/// `n_buckets` buckets from 0 to the maximum, on a 1-2-5 width.
pub fn buckets_from_hgrm(rows: &[HgrmRow], n_buckets: usize) -> Vec<(f64, u64)> {
    let max = rows.iter().map(|r| r.value_us).fold(0.0f64, f64::max);
    if rows.is_empty() || max <= 0.0 {
        return Vec::new();
    }
    let width = nice_width(max / n_buckets.max(1) as f64);
    let n = (max / width).floor() as usize + 1;
    let mut counts = vec![0u64; n];
    let mut prev = 0u64;
    for r in rows {
        let c = r.total.saturating_sub(prev);
        prev = prev.max(r.total);
        let k = ((r.value_us / width).floor() as usize).min(n - 1);
        counts[k] += c;
    }
    counts
        .into_iter()
        .enumerate()
        .map(|(k, c)| (k as f64 * width, c))
        .collect()
}

fn nice_width(raw: f64) -> f64 {
    if !(raw.is_finite() && raw > 0.0) {
        return 1.0;
    }
    let mag = 10f64.powf(raw.log10().floor());
    let f = raw / mag;
    let n = if f <= 1.0 {
        1.0
    } else if f <= 2.0 {
        2.0
    } else if f <= 5.0 {
        5.0
    } else {
        10.0
    };
    (n * mag).max(0.001)
}

/// Renders the plots of a run directory: latency percentile curves
/// (`latency_e2e.svg`, `latency_input_age.svg`, `latency_compute.svg`), the
/// tick-jitter histogram (`tick_jitter_hist.svg`) and the tracking plots of
/// `stillwater sim` from `trace.csv`. Missing inputs are skipped with a
/// message in the returned warnings.
pub fn render_plots(dir: &Path, title: &str) -> (Vec<PathBuf>, Vec<String>) {
    let mut out = Vec::new();
    let mut warn = Vec::new();
    let mut push = |r: plots::Result<PathBuf>, what: &str, warn: &mut Vec<String>| match r {
        Ok(p) => out.push(p),
        Err(e) => warn.push(format!("plot {what}: {e}")),
    };
    let hw = "sim-hardware";
    let mut e2e = Vec::new();
    if let Some(rows) = read_hgrm(dir, hw, "e2e_latency") {
        e2e.push((
            "end to end (sample -> winch command)",
            percentile_curve(&rows),
        ));
    }
    if let Some(rows) = read_hgrm(dir, hw, "tick_jitter") {
        e2e.push(("tick jitter", percentile_curve(&rows)));
    }
    if !e2e.is_empty() {
        push(
            plots::plot_percentiles(
                &e2e,
                &dir.join("latency_e2e.svg"),
                &format!("{title}: end-to-end latency and tick jitter"),
            ),
            "latency_e2e",
            &mut warn,
        );
    }
    for (hist, what) in [("input_age", "input age"), ("compute", "compute time")] {
        let series: Vec<(&str, Vec<(f64, f64)>)> = all_processes()
            .into_iter()
            .filter_map(|p| read_hgrm(dir, p, hist).map(|rows| (p, percentile_curve(&rows))))
            .collect();
        if series.is_empty() {
            warn.push(format!("plot {hist}: no .hgrm files"));
            continue;
        }
        push(
            plots::plot_percentiles(
                &series,
                &dir.join(format!("latency_{hist}.svg")),
                &format!("{title}: {what} per stage"),
            ),
            hist,
            &mut warn,
        );
    }
    match read_hgrm(dir, hw, "tick_jitter") {
        Some(rows) => push(
            plots::plot_histogram(
                &buckets_from_hgrm(&rows, 80),
                &dir.join("tick_jitter_hist.svg"),
                &format!("{title}: tick jitter (actual - ideal wake-up)"),
            ),
            "tick_jitter_hist",
            &mut warn,
        ),
        None => warn.push("plot tick_jitter_hist: no sim-hardware.tick_jitter.hgrm".into()),
    }
    match trace::read_trace(&dir.join("trace.csv")) {
        Ok(rows) if !rows.is_empty() => match plots::plot_run(&rows, dir, title) {
            Ok(v) => out.extend(v),
            Err(e) => warn.push(format!("tracking plots: {e}")),
        },
        Ok(_) => warn.push("tracking plots: trace.csv is empty".into()),
        Err(e) => warn.push(format!("tracking plots: {e}")),
    }
    (out, warn)
}

#[cfg(test)]
mod tests {
    use super::*;

    const HGRM: &str = "       Value     Percentile TotalCount 1/(1-Percentile)

       4.000 0.000000000000          1           1.00
       5.000 0.500000000000        500           2.00
       9.000 0.990000000000        990         100.00
      50.000 0.999000000000        999        1000.00
     250.000 1.000000000000       1000
#[Mean    =        5.000, StdDeviation   =        1.000]
#[Max     =      250.000, Total count    =         1000]
#[Buckets =           24, SubBuckets     =         2048]
";

    #[test]
    fn hgrm_parses_and_becomes_curves_and_buckets() {
        let rows = parse_hgrm(HGRM);
        assert_eq!(rows.len(), 5);
        assert_eq!(rows[4].total, 1000);
        assert_eq!(rows[1].quantile, 0.5);
        let c = percentile_curve(&rows);
        assert_eq!(c[2], (99.0, 9.0));
        let b = buckets_from_hgrm(&rows, 50);
        // width 5 µs: 0..250 → 51 buckets, every sample counted once.
        assert_eq!(b.len(), 51);
        assert_eq!(b.iter().map(|x| x.1).sum::<u64>(), 1000);
        assert_eq!(b[0].1, 1); // 4 µs
        assert_eq!(b[1].1, 499 + 490); // 5 and 9 µs
        assert_eq!(b[50].1, 1); // 250 µs
        assert!(buckets_from_hgrm(&[], 10).is_empty());
        assert_eq!(nice_width(3.3), 5.0);
        assert_eq!(nice_width(0.15), 0.2);
    }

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
        // Round trip through report.json.
        write(&dir, &r).unwrap();
        let back = read(&dir).unwrap();
        assert_eq!(back.processes, r.processes);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
