//! Fault records of `stillwater run`: a [`FaultRecord`] is one event the
//! supervisor saw (a process killed, dead or hung), with what it cost;
//! [`analyse`] fills in the figures that come from the trace.

use recorder::trace::TraceRow;
use serde::{Deserialize, Serialize};

/// One fault the supervisor saw, in `report.json`'s `faults`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct FaultRecord {
    /// Scenario time of the fault (s), from sim-hardware's cycle.
    pub time_s: f64,
    /// Wall time of the fault since the supervisor started (s).
    pub wall_s: f64,
    /// The process.
    pub process: String,
    /// "killed" (SIGKILL from outside), "died" (any other exit), "hung"
    /// (heartbeat frozen: SIGKILLed by the supervisor).
    pub kind: String,
    /// The planned fault that caused it, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub injected: Option<String>,
    /// The process's exit as seen.
    pub exit: String,
    /// From the fault to its detection (ms).
    pub detected_after_ms: f64,
    /// From the fault to the new process's `.ready` (ms); none if it was
    /// not restarted.
    pub restarted_after_ms: Option<f64>,
    /// From the fault to the first fresh winch command after the gap it
    /// caused (ms; 0: no gap in the commands).
    pub outage_ms: Option<f64>,
    /// Largest |θ − θ_d| (deg, any axis) from the fault to the next fault
    /// or the end of the trace.
    pub peak_excursion_deg: Option<f64>,
    /// From the fault until the tracking error is back under the steady
    /// bound ([`steady_bound_deg`]) and stays there for [`RECOVERY_HOLD_S`]
    /// (s); none: not before the next fault or the end of the trace.
    pub recovery_s: Option<f64>,
    /// The restart count of the process after this fault.
    pub restart: u32,
}

/// How long the error must stay under the bound to count as recovered (s).
pub const RECOVERY_HOLD_S: f64 = 0.5;

/// The tracking error of a row: max over the axes of |θ − θ_d| (deg).
pub fn tracking_error_deg(r: &TraceRow) -> f64 {
    let (a, d) = (r.actual(), r.desired());
    (0..3).map(|i| (a[i] - d[i]).abs()).fold(0.0, f64::max)
}

/// The steady bound of a trace: max(3 × median error for t ≥ 3 s, 0.05°)
/// (the whole trace if it is shorter).
pub fn steady_bound_deg(rows: &[TraceRow]) -> f64 {
    let mut e: Vec<f64> = rows
        .iter()
        .filter(|r| r.t_s >= 3.0)
        .map(tracking_error_deg)
        .filter(|x| x.is_finite())
        .collect();
    if e.is_empty() {
        e = rows.iter().map(tracking_error_deg).collect();
    }
    if e.is_empty() {
        return 0.05;
    }
    e.sort_by(f64::total_cmp);
    (3.0 * e[e.len() / 2]).max(0.05)
}

/// Fills `peak_excursion_deg` and `recovery_s` of every record from the
/// trace (sorted by time), against [`steady_bound_deg`]; returns the bound.
pub fn analyse(rows: &[TraceRow], faults: &mut [FaultRecord]) -> f64 {
    let bound = steady_bound_deg(rows);
    let mut times: Vec<f64> = faults.iter().map(|f| f.time_s).collect();
    times.sort_by(f64::total_cmp);
    for f in faults.iter_mut() {
        let t0 = f.time_s;
        // Until the next fault at a later time (or the end).
        let t1 = times
            .iter()
            .copied()
            .find(|&t| t > t0 + 1e-9)
            .unwrap_or(f64::INFINITY);
        let window: Vec<&TraceRow> = rows.iter().filter(|r| r.t_s >= t0 && r.t_s < t1).collect();
        if window.is_empty() {
            continue;
        }
        let peak = window
            .iter()
            .map(|r| tracking_error_deg(r))
            .fold(0.0, f64::max);
        f.peak_excursion_deg = Some(peak);
        // Recovered at the start of the first stretch of RECOVERY_HOLD_S
        // under the bound (a later, unrelated disturbance does not count).
        let mut good_since: Option<f64> = None;
        f.recovery_s = None;
        for r in &window {
            if tracking_error_deg(r) <= bound {
                let s = *good_since.get_or_insert(r.t_s);
                if r.t_s - s >= RECOVERY_HOLD_S {
                    f.recovery_s = Some((s - t0).max(0.0));
                    break;
                }
            } else {
                good_since = None;
            }
        }
    }
    bound
}
