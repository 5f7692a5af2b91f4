//! The printed table of a [`Report`]: latencies, compute times, deadlines
//! and losses, real-time settings, tracking, process exits and faults.

use std::fmt::Write as _;

use runtime::timing::Summary;

use super::{all_processes, Report};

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
        "stillwater run: {} of {} cycles, {:.1} s, prefix {}, {}",
        r.cycles,
        r.cycles_planned,
        r.duration_s,
        r.prefix,
        r.build.name()
    );
    latency_rows(&mut s, r);
    compute_rows(&mut s, r);
    deadline_and_loss_rows(&mut s, r);
    rt_rows(&mut s, r);
    tracking_rows(&mut s, &r.tracking);
    process_rows(&mut s, r);
    fault_rows(&mut s, r);
    s
}

/// End to end, tick jitter and every stage's input age.
fn latency_rows(s: &mut String, r: &Report) {
    let _ = writeln!(
        s,
        "  {:<26}{:>8} {:>8} {:>8} {:>8} {:>8} {:>8}",
        "latency [µs]", "count", "p50", "p99", "p99.9", "p99.99", "max"
    );
    lat_row(s, "end to end (sample->cmd)", r.e2e_latency_us.as_ref());
    lat_row(s, "tick jitter", r.tick_jitter_us.as_ref());
    for name in all_processes() {
        if name == "sim-hardware" {
            continue;
        }
        let st = r.stages.get(name);
        lat_row(
            s,
            &format!("input age {name}"),
            st.and_then(|h| h.get("input_age_us")),
        );
    }
}

/// Every process's compute time.
fn compute_rows(s: &mut String, r: &Report) {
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
}

/// The drives' choice between the chains, when the standby ran.
fn redundancy_row(s: &mut String, red: &serde_json::Value) {
    if red.get("standby").and_then(serde_json::Value::as_bool) != Some(true) {
        return;
    }
    let n = |k: &str| red.get(k).and_then(serde_json::Value::as_u64).unwrap_or(0);
    let served = |i: usize| {
        red.get("served_by")
            .and_then(|v| v.get(i))
            .and_then(serde_json::Value::as_u64)
            .unwrap_or(0)
    };
    let events: Vec<String> = red
        .get("events")
        .and_then(serde_json::Value::as_array)
        .map(|e| {
            e.iter()
                .map(|e| {
                    format!(
                        "{} to {} at cycle {}",
                        e["kind"].as_str().unwrap_or("?"),
                        e["to"].as_str().unwrap_or("?"),
                        e["cycle"]
                    )
                })
                .collect()
        })
        .unwrap_or_default();
    let _ = writeln!(
        s,
        "standby chain: primary served {} cycles, standby {}, none {}; {} of {} compared \
         cycles disagreed by more than {} N; {} failovers, {} handbacks{}",
        served(0),
        served(1),
        n("unserved"),
        n("disagreements"),
        n("compared"),
        red.get("disagree_n")
            .and_then(serde_json::Value::as_f64)
            .unwrap_or(0.0),
        n("failovers"),
        n("handbacks"),
        if events.is_empty() {
            String::new()
        } else {
            format!(" ({})", events.join(", "))
        }
    );
}

/// Deadline misses, lost samples and the recorder's counters.
fn deadline_and_loss_rows(s: &mut String, r: &Report) {
    let _ = writeln!(
        s,
        "deadline {} µs: {} misses, {} missing commands (of {} cycles)",
        r.deadline_us, r.deadline_misses, r.missing_commands, r.cycles
    );
    redundancy_row(s, &r.redundancy);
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
}

/// The real-time settings in effect per process, refusals flagged.
fn rt_rows(s: &mut String, r: &Report) {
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
    if let Some(seen) = t["sensor_faults"].as_array().filter(|a| !a.is_empty()) {
        let seen: Vec<String> = seen
            .iter()
            .map(|f| {
                format!(
                    "{} from {:.3} s ({} cycles)",
                    f["sensor"].as_str().unwrap_or("?"),
                    f["first_s"].as_f64().unwrap_or(f64::NAN),
                    f["rows"].as_u64().unwrap_or(0)
                )
            })
            .collect();
        let _ = writeln!(
            s,
            "  sensor faults: {} found; left out: {}",
            t["sensor_fault_count"].as_u64().unwrap_or(0),
            seen.join(", ")
        );
    }
}

/// "all N exited 0", or one line per process that did not.
fn process_rows(s: &mut String, r: &Report) {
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
}

/// `v` with `p` decimals, `-` if none.
fn opt(v: Option<f64>, p: usize) -> String {
    v.map_or("-".to_string(), |x| format!("{x:.p$}"))
}

/// One line per fault and the restarts, if there were faults.
fn fault_rows(s: &mut String, r: &Report) {
    if r.faults.is_empty() {
        return;
    }
    // With the standby chain: where the drives failed over, and after how
    // many unserved cycles.
    let standby = r.redundancy["standby"] == true;
    let _ = writeln!(
        s,
        "faults (steady bound {} deg):   t [s]  kind    detect  restart  outage [ms]  peak [deg]  recovery [s]{}",
        opt(r.fault_steady_bound_deg, 3),
        if standby { "  failover at (unserved)" } else { "" }
    );
    for f in &r.faults {
        let failover = match (standby, f.failover_cycle) {
            (false, _) => String::new(),
            (true, None) => format!("{:>24}", "none"),
            (true, Some(c)) => format!(
                "{:>24}",
                format!("{c} ({})", f.unserved_before_failover.unwrap_or(0))
            ),
        };
        let _ = writeln!(
            s,
            "  {:<14}{:>16.3}  {:<7}{:>7.0}{:>9}{:>13}{:>12}{:>14}{failover}",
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
