//! The printed tables of metrics: the summary of one run and several runs
//! side by side.

use std::fmt::Write as _;

use super::Metrics;

fn fmt3(v: [f64; 3], prec: usize) -> String {
    v.iter()
        .map(|x| fmt1(*x, prec))
        .collect::<Vec<_>>()
        .join(" ")
}

fn fmt1(x: f64, prec: usize) -> String {
    if x.is_nan() {
        format!("{:>9}", "-")
    } else {
        format!("{x:>9.prec$}")
    }
}

/// Human-readable summary of one run.
pub fn summary_table(m: &Metrics) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "scenario {}  controller {}  cycles {}  wall {:.2} s",
        m.scenario, m.controller, m.cycles, m.wall_s
    );
    let _ = writeln!(s, "{:<32}{:>9} {:>9} {:>9}", "", "alpha", "beta", "gamma");
    let row = |s: &mut String, name: &str, v: [f64; 3], prec: usize| {
        let _ = writeln!(s, "{name:<32}{}", fmt3(v, prec));
    };
    row(
        &mut s,
        "tracking error max [deg] t>=3s",
        m.error_deg.max_abs_after_3s,
        4,
    );
    row(
        &mut s,
        "tracking error rms [deg] t>=3s",
        m.error_deg.rms_after_3s,
        4,
    );
    if let Some(st) = &m.step {
        row(&mut s, "step overshoot [%]", st.overshoot_pct, 2);
        row(&mut s, "step settling 2% [s]", st.settling_2pct_s, 3);
        row(&mut s, "step rise 10-90% [s]", st.rise_10_90_s, 3);
    }
    row(
        &mut s,
        "estimate error rms [deg]",
        m.estimate_error_deg.rms,
        4,
    );
    row(
        &mut s,
        "estimate error max [deg]",
        m.estimate_error_deg.max_abs,
        4,
    );
    // The camera's error in {S} only means something when {S} is the target.
    if m.scenario == "world-hold" {
        row(
            &mut s,
            "camera error in {S} rms [deg] t>=3s",
            m.world_error_deg.rms_after_3s,
            4,
        );
        row(
            &mut s,
            "camera error in {S} max [deg] t>=3s",
            m.world_error_deg.max_abs_after_3s,
            4,
        );
    }
    let _ = writeln!(
        s,
        "tensions [N]: min {:.2}  max {:.2}  saturated cycles {}",
        m.tension_n.min, m.tension_n.max, m.tension_n.saturated_cycles
    );
    if !m.sensor_faults.is_empty() {
        let seen: Vec<String> = m
            .sensor_faults
            .iter()
            .map(|f| format!("{} from {:.3} s ({} cycles)", f.sensor, f.first_s, f.rows))
            .collect();
        let _ = writeln!(
            s,
            "sensor faults: {} found; left out: {}",
            m.sensor_fault_count,
            seen.join(", ")
        );
    }
    s
}

/// Width of a run's column in [`compare_table`].
const COL_W: usize = 26;

/// An axis triple as `α/β/γ` with `prec` decimals (`-` for NaN).
fn cell3(v: [f64; 3], prec: usize) -> String {
    v.iter()
        .map(|x| {
            if x.is_nan() {
                "-".to_string()
            } else {
                format!("{x:.prec$}")
            }
        })
        .collect::<Vec<_>>()
        .join("/")
}

/// One line of [`compare_table`]: the name, then a column per run.
fn line(s: &mut String, name: &str, cells: Vec<String>) {
    let _ = write!(s, "{name:<34}");
    for c in cells {
        let _ = write!(s, "{c:>COL_W$}");
    }
    s.push('\n');
}

/// A line of an axis metric `f` of every run (`-` where a run has none).
fn metric(
    s: &mut String,
    runs: &[Metrics],
    name: &str,
    f: &dyn Fn(&Metrics) -> Option<[f64; 3]>,
    p: usize,
) {
    let cells: Vec<String> = runs
        .iter()
        .map(|m| f(m).map(|v| cell3(v, p)).unwrap_or_else(|| "-".into()))
        .collect();
    line(s, name, cells);
}

/// Side-by-side comparison of several runs (e.g. three controllers on one
/// scenario): one column per run, axis values as `α/β/γ`.
pub fn compare_table(runs: &[Metrics]) -> String {
    let mut s = String::new();
    if runs.is_empty() {
        return s;
    }
    let scenarios: Vec<&str> = runs.iter().map(|m| m.scenario.as_str()).collect();
    let _ = writeln!(s, "scenario: {}", dedup(&scenarios).join(", "));
    line(
        &mut s,
        "controller",
        runs.iter().map(|m| m.controller.clone()).collect(),
    );
    error_lines(&mut s, runs);
    tension_lines(&mut s, runs);
    s
}

/// Tracking error, step response (if any run has one), world error (if any
/// run holds the world) and estimator error.
fn error_lines(s: &mut String, runs: &[Metrics]) {
    metric(
        s,
        runs,
        "err max a/b/g [deg] t>=3s",
        &|m| Some(m.error_deg.max_abs_after_3s),
        3,
    );
    metric(
        s,
        runs,
        "err rms a/b/g [deg] t>=3s",
        &|m| Some(m.error_deg.rms_after_3s),
        3,
    );
    if runs.iter().any(|m| m.step.is_some()) {
        metric(
            s,
            runs,
            "overshoot a/b/g [%]",
            &|m| m.step.as_ref().map(|x| x.overshoot_pct),
            1,
        );
        metric(
            s,
            runs,
            "settling 2% a/b/g [s]",
            &|m| m.step.as_ref().map(|x| x.settling_2pct_s),
            3,
        );
        metric(
            s,
            runs,
            "rise 10-90 a/b/g [s]",
            &|m| m.step.as_ref().map(|x| x.rise_10_90_s),
            3,
        );
    }
    if runs.iter().any(|m| m.scenario == "world-hold") {
        metric(
            s,
            runs,
            "world err rms a/b/g [deg]",
            &|m| Some(m.world_error_deg.rms_after_3s),
            3,
        );
    }
    metric(
        s,
        runs,
        "est err rms a/b/g [deg]",
        &|m| Some(m.estimate_error_deg.rms),
        4,
    );
}

/// The tension range and the saturated cycles of every run.
fn tension_lines(s: &mut String, runs: &[Metrics]) {
    line(
        s,
        "tension min..max [N]",
        runs.iter()
            .map(|m| format!("{:.1}..{:.1}", m.tension_n.min, m.tension_n.max))
            .collect(),
    );
    line(
        s,
        "saturated cycles",
        runs.iter()
            .map(|m| m.tension_n.saturated_cycles.to_string())
            .collect(),
    );
}

fn dedup<'a>(v: &[&'a str]) -> Vec<&'a str> {
    let mut out: Vec<&str> = Vec::new();
    for x in v {
        if !out.contains(x) {
            out.push(x);
        }
    }
    out
}
