//! Computing the metrics of a trace: angle wrapping, the per-axis error
//! accumulators, the metrics of a run and its step response.

use launch_config::LaunchConfig;
use recorder::trace::TraceRow;

use super::{
    ErrorAfter, EstimateError, Metrics, MetricsOpts, SensorFaultSeen, StepMetrics, TensionMetrics,
    WorldError,
};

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
    let mut faults: Vec<SensorFaultSeen> = Vec::new();
    for r in rows {
        let bits = r.sensor_faults as u32;
        for (i, name) in shared_types::SENSOR_FAULT_NAMES.iter().enumerate() {
            if bits & (1 << i) == 0 {
                continue;
            }
            match faults.iter_mut().find(|f| f.sensor == *name) {
                Some(f) => f.rows += 1,
                None => faults.push(SensorFaultSeen {
                    sensor: name.to_string(),
                    first_s: r.t_s,
                    rows: 1,
                }),
            }
        }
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
        sensor_faults: faults,
        sensor_fault_count: rows.last().map_or(0, |r| r.sensor_fault_count as u64),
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
