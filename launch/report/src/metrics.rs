//! Run metrics computed from a trace: tracking error, step response, cable
//! tensions, estimator error and world-frame camera error.
//!
//! Angle differences are wrapped to (-180°, 180°]. A metric that is not
//! defined (no samples, a step that never settles, an axis without a step)
//! is `NaN`, which `serde_json` writes as `null`.

use serde::{Deserialize, Serialize};

mod compute;
mod table;

pub use compute::{compute, is_step_scenario, of_launch, step_metrics, wrap_deg};
pub use table::{compare_table, summary_table};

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

/// A sensor the estimator left out during the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SensorFaultSeen {
    /// Its name (`gyro_p`, ..., `heading`, `gyros-disagree`, ...).
    pub sensor: String,
    /// When it was first left out (s of the scenario).
    pub first_s: f64,
    /// Rows it was left out in.
    pub rows: u64,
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
    /// The sensors the estimator left out, by name (`SENSOR_FAULT_NAMES`),
    /// in the order they were first found.
    #[serde(default)]
    pub sensor_faults: Vec<SensorFaultSeen>,
    /// Sensor faults found (the estimator's count at the last row).
    #[serde(default)]
    pub sensor_fault_count: u64,
    /// Control cycles run.
    pub cycles: u64,
    /// Wall-clock duration, s.
    pub wall_s: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    use recorder::trace::TraceRow;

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
