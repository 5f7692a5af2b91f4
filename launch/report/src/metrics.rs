//! Run metrics computed from a trace: tracking error, step response, cable
//! tensions, estimator error and world-frame camera error.
//!
//! Angle differences are wrapped to (-180°, 180°]. A metric that is not
//! defined (no samples, a step that never settles, an axis without a step)
//! is `NaN`, which `serde_json` writes as `null`.

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

use launch_config::LaunchConfig;
use recorder::trace::TraceRow;

/// Parameters of the metrics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MetricsOpts {
    /// Time after which tracking/world errors are counted (transient
    /// excluded), s. Default 3.0.
    pub after_s: f64,
    /// Time of the step in step scenarios, s. Default 2.0.
    pub step_time_s: f64,
    /// Attitude before the step per axis [α, β, γ], deg. Default 0.
    pub step_from_deg: [f64; 3],
    /// Attitude after the step per axis [α, β, γ], deg. Default 5.
    pub step_to_deg: [f64; 3],
    /// Settling band as a fraction of the step size. Default 0.02.
    pub settling_band: f64,
    /// Flag bit(s) marking a cycle with saturated tensions.
    /// Default [`shared_types::flags::FLAG_TENSION_SATURATED`].
    pub saturated_flag: u32,
    /// Camera attitude target in {S} for world-hold, deg. Default 0.
    pub world_target_deg: [f64; 3],
    /// Wall-clock duration of the run, s (given by the caller).
    pub wall_s: f64,
    /// Number of control cycles run; `None` → the number of trace rows
    /// (correct unless the trace was decimated).
    pub cycles: Option<u64>,
}

impl Default for MetricsOpts {
    fn default() -> Self {
        MetricsOpts {
            after_s: 3.0,
            step_time_s: 2.0,
            step_from_deg: [0.0; 3],
            step_to_deg: [5.0; 3],
            settling_band: 0.02,
            saturated_flag: shared_types::flags::FLAG_TENSION_SATURATED,
            world_target_deg: [0.0; 3],
            wall_s: f64::NAN,
            cycles: None,
        }
    }
}

/// Per-axis error statistics after the transient, deg.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ErrorAfter {
    /// max |error| for t >= `after_s`, per axis.
    pub max_abs_after_3s: [f64; 3],
    /// RMS error for t >= `after_s`, per axis.
    pub rms_after_3s: [f64; 3],
}

/// Step-response metrics per axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepMetrics {
    /// max over t >= step of (y - final)/(final - initial)·100, clamped at 0.
    pub overshoot_pct: [f64; 3],
    /// Time from the step after which |y - final| stays within the band
    /// for the rest of the run, s; NaN (null) if it never settles.
    pub settling_2pct_s: [f64; 3],
    /// Time from the first 10 % crossing to the first 90 % crossing, s.
    pub rise_10_90_s: [f64; 3],
}

/// Cable tension statistics over the whole run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TensionMetrics {
    /// Smallest tension of any cable, N.
    pub min: f64,
    /// Largest tension of any cable, N.
    pub max: f64,
    /// Rows whose flags contain `saturated_flag`.
    pub saturated_cycles: u64,
}

/// Estimator error (estimate minus true) over the whole run, deg.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EstimateError {
    /// RMS per axis.
    pub rms: [f64; 3],
    /// max |error| per axis.
    pub max_abs: [f64; 3],
}

/// Camera attitude in {S} minus the world target, after the transient, deg.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorldError {
    /// RMS per axis for t >= `after_s`.
    pub rms_after_3s: [f64; 3],
    /// max |error| per axis for t >= `after_s`.
    pub max_abs_after_3s: [f64; 3],
}

/// The metrics of one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// Scenario name.
    pub scenario: String,
    /// Controller name.
    pub controller: String,
    /// True attitude minus desired, after the transient.
    pub error_deg: ErrorAfter,
    /// Step response; only for step scenarios.
    pub step: Option<StepMetrics>,
    /// Cable tensions.
    pub tension_n: TensionMetrics,
    /// Estimator error.
    pub estimate_error_deg: EstimateError,
    /// World-frame camera error.
    pub world_error_deg: WorldError,
    /// Control cycles run.
    pub cycles: u64,
    /// Wall-clock duration, s.
    pub wall_s: f64,
}

/// Wrap an angle difference to (-180, 180] degrees.
pub fn wrap_deg(d: f64) -> f64 {
    if (-180.0..=180.0).contains(&d) && d != -180.0 {
        return d;
    }
    let w = (d + 180.0).rem_euclid(360.0) - 180.0;
    if w == -180.0 {
        180.0
    } else {
        w
    }
}

/// Running RMS / max-abs accumulator per axis.
#[derive(Default, Clone, Copy)]
struct Acc {
    sum_sq: [f64; 3],
    max_abs: [f64; 3],
    n: u64,
}

impl Acc {
    fn push(&mut self, e: [f64; 3]) {
        for (i, e) in e.iter().enumerate() {
            self.sum_sq[i] += e * e;
            // NaN propagates into max so a non-finite sample is visible.
            let a = e.abs();
            if a > self.max_abs[i] || a.is_nan() {
                self.max_abs[i] = a;
            }
        }
        self.n += 1;
    }
    fn rms(&self) -> [f64; 3] {
        if self.n == 0 {
            return [f64::NAN; 3];
        }
        self.sum_sq.map(|s| (s / self.n as f64).sqrt())
    }
    fn max_abs(&self) -> [f64; 3] {
        if self.n == 0 {
            [f64::NAN; 3]
        } else {
            self.max_abs
        }
    }
}

fn diff(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        wrap_deg(a[0] - b[0]),
        wrap_deg(a[1] - b[1]),
        wrap_deg(a[2] - b[2]),
    ]
}

/// Whether `scenario` is a step scenario (its name contains "step").
pub fn is_step_scenario(scenario: &str) -> bool {
    scenario.to_ascii_lowercase().contains("step")
}

/// The metrics of a run of `cfg`: its scenario, controller and step or
/// world-hold targets; `wall_s` the run's wall-clock time, `cycles` the
/// cycles it ran. The one place `sim`, `run`/`report` and the tests build
/// their [`MetricsOpts`].
pub fn of_launch(rows: &[TraceRow], cfg: &LaunchConfig, wall_s: f64, cycles: u64) -> Metrics {
    let opts = MetricsOpts {
        step_time_s: cfg.reference.step_time_s,
        step_from_deg: cfg.reference.step_from_deg,
        step_to_deg: cfg.reference.step_to_deg,
        world_target_deg: cfg.reference.hold_deg,
        wall_s,
        cycles: Some(cycles),
        ..MetricsOpts::default()
    };
    compute(
        rows,
        cfg.reference.scenario.name(),
        cfg.controller.kind.name(),
        &opts,
    )
}

/// Compute the metrics of one run from its trace.
///
/// Step metrics are computed when [`is_step_scenario`] holds for `scenario`.
pub fn compute(rows: &[TraceRow], scenario: &str, controller: &str, opts: &MetricsOpts) -> Metrics {
    let mut track = Acc::default();
    let mut est = Acc::default();
    let mut world = Acc::default();
    let mut t_min = f64::INFINITY;
    let mut t_max = f64::NEG_INFINITY;
    let mut saturated = 0u64;
    for r in rows {
        est.push(diff(r.estimate(), r.actual()));
        if r.t_s >= opts.after_s {
            track.push(diff(r.actual(), r.desired()));
            world.push(diff(r.camera_world(), opts.world_target_deg));
        }
        for t in r.tensions() {
            t_min = t_min.min(t);
            t_max = t_max.max(t);
        }
        if opts.saturated_flag != 0 && r.flags & opts.saturated_flag != 0 {
            saturated += 1;
        }
    }
    if rows.is_empty() {
        t_min = f64::NAN;
        t_max = f64::NAN;
    }
    let step = is_step_scenario(scenario).then(|| step_metrics(rows, opts));
    Metrics {
        scenario: scenario.to_string(),
        controller: controller.to_string(),
        error_deg: ErrorAfter {
            max_abs_after_3s: track.max_abs(),
            rms_after_3s: track.rms(),
        },
        step,
        tension_n: TensionMetrics {
            min: t_min,
            max: t_max,
            saturated_cycles: saturated,
        },
        estimate_error_deg: EstimateError {
            rms: est.rms(),
            max_abs: est.max_abs(),
        },
        world_error_deg: WorldError {
            rms_after_3s: world.rms(),
            max_abs_after_3s: world.max_abs(),
        },
        cycles: opts.cycles.unwrap_or(rows.len() as u64),
        wall_s: opts.wall_s,
    }
}

/// Step metrics of the true attitude, per axis.
pub fn step_metrics(rows: &[TraceRow], opts: &MetricsOpts) -> StepMetrics {
    let after: Vec<&TraceRow> = rows.iter().filter(|r| r.t_s >= opts.step_time_s).collect();
    let mut m = StepMetrics {
        overshoot_pct: [f64::NAN; 3],
        settling_2pct_s: [f64::NAN; 3],
        rise_10_90_s: [f64::NAN; 3],
    };
    for axis in 0..3 {
        let (y0, y1) = (opts.step_from_deg[axis], opts.step_to_deg[axis]);
        let span = y1 - y0;
        if span == 0.0 || !span.is_finite() || after.is_empty() {
            continue;
        }
        let y = |r: &TraceRow| r.actual()[axis];
        // Overshoot, signed towards the step direction.
        let peak = after
            .iter()
            .map(|r| (y(r) - y1) / span * 100.0)
            .fold(f64::NEG_INFINITY, f64::max);
        m.overshoot_pct[axis] = peak.max(0.0);
        // Settling: the sample after the last one outside the band.
        let band = opts.settling_band * span.abs();
        // NaN counts as outside the band.
        let inside = |r: &TraceRow| (y(r) - y1).abs() <= band;
        let outside = |r: &TraceRow| !inside(r);
        m.settling_2pct_s[axis] = match after.iter().rposition(|r| outside(r)) {
            None => after[0].t_s - opts.step_time_s,
            Some(i) if i + 1 < after.len() => after[i + 1].t_s - opts.step_time_s,
            Some(_) => f64::NAN,
        };
        // Rise time 10 % → 90 % of the step (first crossings).
        let frac = |r: &TraceRow| (y(r) - y0) / span;
        let t10 = after.iter().find(|r| frac(r) >= 0.1).map(|r| r.t_s);
        let t90 = after.iter().find(|r| frac(r) >= 0.9).map(|r| r.t_s);
        if let (Some(a), Some(b)) = (t10, t90) {
            m.rise_10_90_s[axis] = b - a;
        }
    }
    m
}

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
    s
}

/// Side-by-side comparison of several runs (e.g. three controllers on one
/// scenario): one column per run, axis values as `α/β/γ`.
pub fn compare_table(runs: &[Metrics]) -> String {
    const W: usize = 26;
    let mut s = String::new();
    if runs.is_empty() {
        return s;
    }
    let cell3 = |v: [f64; 3], prec: usize| {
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
    };
    let line = |s: &mut String, name: &str, cells: Vec<String>| {
        let _ = write!(s, "{name:<34}");
        for c in cells {
            let _ = write!(s, "{c:>W$}");
        }
        s.push('\n');
    };
    let scenarios: Vec<&str> = runs.iter().map(|m| m.scenario.as_str()).collect();
    let _ = writeln!(s, "scenario: {}", dedup(&scenarios).join(", "));
    line(
        &mut s,
        "controller",
        runs.iter().map(|m| m.controller.clone()).collect(),
    );
    let metric =
        |s: &mut String, name: &str, f: &dyn Fn(&Metrics) -> Option<[f64; 3]>, p: usize| {
            let cells: Vec<String> = runs
                .iter()
                .map(|m| f(m).map(|v| cell3(v, p)).unwrap_or_else(|| "-".into()))
                .collect();
            line(s, name, cells);
        };
    metric(
        &mut s,
        "err max a/b/g [deg] t>=3s",
        &|m| Some(m.error_deg.max_abs_after_3s),
        3,
    );
    metric(
        &mut s,
        "err rms a/b/g [deg] t>=3s",
        &|m| Some(m.error_deg.rms_after_3s),
        3,
    );
    if runs.iter().any(|m| m.step.is_some()) {
        metric(
            &mut s,
            "overshoot a/b/g [%]",
            &|m| m.step.as_ref().map(|x| x.overshoot_pct),
            1,
        );
        metric(
            &mut s,
            "settling 2% a/b/g [s]",
            &|m| m.step.as_ref().map(|x| x.settling_2pct_s),
            3,
        );
        metric(
            &mut s,
            "rise 10-90 a/b/g [s]",
            &|m| m.step.as_ref().map(|x| x.rise_10_90_s),
            3,
        );
    }
    if runs.iter().any(|m| m.scenario == "world-hold") {
        metric(
            &mut s,
            "world err rms a/b/g [deg]",
            &|m| Some(m.world_error_deg.rms_after_3s),
            3,
        );
    }
    metric(
        &mut s,
        "est err rms a/b/g [deg]",
        &|m| Some(m.estimate_error_deg.rms),
        4,
    );
    line(
        &mut s,
        "tension min..max [N]",
        runs.iter()
            .map(|m| format!("{:.1}..{:.1}", m.tension_n.min, m.tension_n.max))
            .collect(),
    );
    line(
        &mut s,
        "saturated cycles",
        runs.iter()
            .map(|m| m.tension_n.saturated_cycles.to_string())
            .collect(),
    );
    s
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

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.001;

    /// A second-order step response y(t) on all three axes with the given
    /// damping and natural frequency.
    fn step_run(zeta: f64, wn: f64, t_end: f64) -> Vec<TraceRow> {
        let n = (t_end / DT).round() as usize;
        (0..=n)
            .map(|k| {
                let t = k as f64 * DT;
                let (d, y) = if t < 2.0 {
                    (0.0, 0.0)
                } else {
                    let tau = t - 2.0;
                    let wd = wn * (1.0 - zeta * zeta).sqrt();
                    let phi = (zeta / (1.0 - zeta * zeta).sqrt()).atan();
                    let env = (-zeta * wn * tau).exp() / (1.0 - zeta * zeta).sqrt();
                    (
                        5.0,
                        5.0 * (1.0 - env * (wd * tau + std::f64::consts::FRAC_PI_2 - phi).sin()),
                    )
                };
                TraceRow {
                    t_s: t,
                    alpha_d_deg: d,
                    beta_d_deg: d,
                    gamma_d_deg: d,
                    alpha_deg: y,
                    beta_deg: y,
                    gamma_deg: y,
                    alpha_est_deg: y + 0.1,
                    beta_est_deg: y - 0.2,
                    gamma_est_deg: y,
                    t1_n: 10.0 + y,
                    t2_n: 20.0,
                    t3_n: 5.0 - y * 0.1,
                    t4_n: 12.0,
                    flags: if k % 10 == 0 { 1 << 6 } else { 1 },
                    ..Default::default()
                }
            })
            .collect()
    }

    #[test]
    fn step_metrics_match_second_order_theory() {
        let zeta: f64 = 0.5;
        let wn = 10.0;
        let rows = step_run(zeta, wn, 6.0);
        let m = compute(&rows, "step", "pid", &MetricsOpts::default());
        let st = m.step.clone().expect("step scenario has step metrics");
        let os_theory = 100.0 * (-zeta * std::f64::consts::PI / (1.0 - zeta * zeta).sqrt()).exp();
        for a in 0..3 {
            assert!(
                (st.overshoot_pct[a] - os_theory).abs() < 0.05,
                "{}",
                st.overshoot_pct[a]
            );
            // 2 % settling of an underdamped 2nd-order system ≈ 4/(ζ ωn) = 0.8 s;
            // the envelope bound is an approximation, allow a wide band.
            assert!(
                st.settling_2pct_s[a] > 0.5 && st.settling_2pct_s[a] < 0.9,
                "{}",
                st.settling_2pct_s[a]
            );
            // Rise 10-90 for ζ=0.5, ωn=10: ≈ 0.164 s.
            assert!(
                (st.rise_10_90_s[a] - 0.164).abs() < 0.01,
                "{}",
                st.rise_10_90_s[a]
            );
        }
        // Tension and flags.
        assert_eq!(m.tension_n.max, 20.0);
        assert!((m.tension_n.min - (5.0 - 0.1 * (5.0 + 5.0 * os_theory / 100.0))).abs() < 1e-3);
        assert_eq!(m.tension_n.saturated_cycles, 601);
        assert_eq!(m.cycles, 6001);
        // Estimate error is a constant offset per axis.
        assert!((m.estimate_error_deg.rms[0] - 0.1).abs() < 1e-9);
        assert!((m.estimate_error_deg.max_abs[1] - 0.2).abs() < 1e-9);
        assert!(m.estimate_error_deg.rms[2].abs() < 1e-12);
        // JSON has the step and a finite settling time.
        let j = serde_json::to_value(&m).unwrap();
        assert!(j["step"]["settling_2pct_s"][0].is_f64());
    }

    #[test]
    fn settling_time_is_exact_on_a_ramp() {
        // y ramps 0 → 5 linearly over 1 s after the step, then holds: it
        // enters the 2 % band (|y-5| <= 0.1) at y = 4.9, t = 2.98 s.
        let rows: Vec<TraceRow> = (0..=5000)
            .map(|k| {
                let t = k as f64 * DT;
                let y = ((t - 2.0).clamp(0.0, 1.0)) * 5.0;
                TraceRow {
                    t_s: t,
                    alpha_deg: y,
                    beta_deg: y,
                    gamma_deg: y,
                    ..Default::default()
                }
            })
            .collect();
        let st = step_metrics(&rows, &MetricsOpts::default());
        for a in 0..3 {
            assert!(
                (st.settling_2pct_s[a] - 0.98).abs() < 1.5e-3,
                "{}",
                st.settling_2pct_s[a]
            );
            assert!((st.rise_10_90_s[a] - 0.8).abs() < 1.5e-3);
            assert_eq!(st.overshoot_pct[a], 0.0);
        }
    }

    #[test]
    fn never_settled_is_null_in_json() {
        let zeta = 0.02; // barely damped: still ringing at the end
        let rows = step_run(zeta, 10.0, 4.0);
        let m = compute(&rows, "step", "smc", &MetricsOpts::default());
        let st = m.step.as_ref().unwrap();
        assert!(st.settling_2pct_s[0].is_nan());
        let j = serde_json::to_value(&m).unwrap();
        assert!(j["step"]["settling_2pct_s"][0].is_null());
        assert!(!summary_table(&m).is_empty());
    }

    #[test]
    fn non_step_scenario_has_no_step_and_errors_are_after_3s() {
        // Large error before 3 s, constant 0.5/-1/2 deg error afterwards.
        let rows: Vec<TraceRow> = (0..=6000)
            .map(|k| {
                let t = k as f64 * DT;
                let e = if t < 3.0 { [90.0; 3] } else { [0.5, -1.0, 2.0] };
                TraceRow {
                    t_s: t,
                    alpha_d_deg: 1.0,
                    beta_d_deg: 1.0,
                    gamma_d_deg: 179.0,
                    alpha_deg: 1.0 + e[0],
                    beta_deg: 1.0 + e[1],
                    // wraps: 179 + 2 = 181 ≡ -179
                    gamma_deg: wrap_deg(179.0 + e[2]),
                    cam_alpha_s_deg: 0.25,
                    cam_beta_s_deg: if t < 3.0 { 30.0 } else { -0.5 },
                    cam_gamma_s_deg: 10.0,
                    ..Default::default()
                }
            })
            .collect();
        let opts = MetricsOpts {
            world_target_deg: [0.0, 0.0, 10.0],
            wall_s: 1.5,
            ..Default::default()
        };
        let m = compute(&rows, "world-hold", "adrc", &opts);
        assert!(m.step.is_none());
        for (a, want) in [0.5, 1.0, 2.0].iter().enumerate() {
            assert!((m.error_deg.max_abs_after_3s[a] - want).abs() < 1e-9, "{a}");
            assert!((m.error_deg.rms_after_3s[a] - want).abs() < 1e-9, "{a}");
        }
        assert!((m.world_error_deg.rms_after_3s[0] - 0.25).abs() < 1e-12);
        assert!((m.world_error_deg.max_abs_after_3s[1] - 0.5).abs() < 1e-12);
        assert!(m.world_error_deg.rms_after_3s[2].abs() < 1e-12);
        assert_eq!(m.tension_n.saturated_cycles, 0);
        assert_eq!(m.wall_s, 1.5);
        let j = serde_json::to_value(&m).unwrap();
        assert!(j["step"].is_null());
    }

    #[test]
    fn wrap() {
        assert_eq!(wrap_deg(181.0), -179.0);
        assert_eq!(wrap_deg(-181.0), 179.0);
        assert_eq!(wrap_deg(-180.0), 180.0);
        assert_eq!(wrap_deg(540.0), 180.0);
        assert_eq!(wrap_deg(10.0), 10.0);
        assert!(wrap_deg(f64::NAN).is_nan());
    }

    #[test]
    fn empty_trace_is_all_nan_not_panic() {
        let m = compute(&[], "step", "pid", &MetricsOpts::default());
        assert!(m.error_deg.rms_after_3s[0].is_nan());
        assert!(m.tension_n.min.is_nan());
        assert_eq!(m.cycles, 0);
    }

    #[test]
    fn compare_table_has_a_column_per_controller() {
        let rows = step_run(0.6, 12.0, 5.0);
        let ms: Vec<Metrics> = ["pid", "smc", "adrc"]
            .iter()
            .map(|c| compute(&rows, "step", c, &MetricsOpts::default()))
            .collect();
        let t = compare_table(&ms);
        let header = t.lines().nth(1).unwrap();
        for c in ["pid", "smc", "adrc"] {
            assert!(header.contains(c), "{t}");
        }
        assert!(t.contains("overshoot"));
        assert_eq!(t.lines().nth(1).unwrap().split_whitespace().count(), 4);
    }
}
