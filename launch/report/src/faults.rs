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
    /// (found hung and SIGKILLed by the supervisor, [`Self::detected_by`]).
    pub kind: String,
    /// The planned fault that caused it, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub injected: Option<String>,
    /// The process's exit as seen.
    pub exit: String,
    /// From the fault to its detection (ms).
    pub detected_after_ms: f64,
    /// What found it: "exit" (the process ended), "output lag" (a stage
    /// whose input came and whose output did not), "heartbeat" (its
    /// `diag/stats` heartbeat froze for `supervisor.hang_timeout_ms`).
    #[serde(default)]
    pub detected_by: String,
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
    /// With the standby chain: the cycle at which the drives failed over
    /// to the other chain because of this fault, if they did (a fault of
    /// the chain that was not serving costs no failover).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failover_cycle: Option<u64>,
    /// The cycles no command served before that failover.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub unserved_before_failover: Option<u64>,
    /// The cycle from which the primary chain served again after it (a
    /// handback, or a failover back).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub primary_again_cycle: Option<u64>,
}

/// How long the error must stay under the bound to count as recovered (s).
pub const RECOVERY_HOLD_S: f64 = 0.5;

/// The tracking error of a row: max over the axes of |θ − θ_d| (deg).
pub fn tracking_error_deg(r: &TraceRow) -> f64 {
    let (a, d) = (r.actual(), r.desired());
    (0..3).map(|i| (a[i] - d[i]).abs()).fold(0.0, f64::max)
}

/// Where the steady part of a run may start: after the start-up transient
/// of the paper's scenarios (s).
pub const STEADY_FROM_S: f64 = 1.0;

/// The shortest stretch before the first fault that tells the steady error
/// (s); with less, the steady error comes from the rows from 3 s on.
pub const STEADY_MIN_S: f64 = 1.0;

/// The steady bound of a trace: max(3 × the median error of the steady
/// rows, 0.05°). The steady rows are those from [`STEADY_FROM_S`] to the
/// first fault (`first_fault_s`), the error the platform had before
/// anything went wrong, so that a fault that is never recovered does not
/// raise its own bound; when that stretch is shorter than [`STEADY_MIN_S`],
/// the rows from 3 s on, and the whole trace if it is shorter.
pub fn steady_bound_deg(rows: &[TraceRow], first_fault_s: Option<f64>) -> f64 {
    let errors = |keep: &dyn Fn(f64) -> bool| -> Vec<f64> {
        rows.iter()
            .filter(|r| keep(r.t_s))
            .map(tracking_error_deg)
            .filter(|x| x.is_finite())
            .collect()
    };
    let mut e = match first_fault_s {
        Some(t1) if t1 - STEADY_FROM_S >= STEADY_MIN_S => {
            errors(&|t| (STEADY_FROM_S..t1).contains(&t))
        }
        _ => Vec::new(),
    };
    if e.is_empty() {
        e = errors(&|t| t >= 3.0);
    }
    if e.is_empty() {
        e = errors(&|_| true);
    }
    if e.is_empty() {
        return 0.05;
    }
    e.sort_by(f64::total_cmp);
    (3.0 * e[e.len() / 2]).max(0.05)
}

/// Fills the failover fields of every record from the drives' events
/// (`redundancy.events` of the hardware's counters: `cycle`, `kind`, `to`,
/// `unserved_before`): the first failover from the fault's cycle on,
/// before the next fault's, and the first event after it that gave the
/// lead back to the primary.
pub fn attach_failovers(redundancy: &serde_json::Value, faults: &mut [FaultRecord]) {
    let Some(events) = redundancy.get("events").and_then(|e| e.as_array()) else {
        return;
    };
    let cycle_of = |t: f64| (t * 1000.0).round().max(0.0) as u64;
    let mut starts: Vec<u64> = faults.iter().map(|f| cycle_of(f.time_s)).collect();
    starts.sort_unstable();
    for f in faults.iter_mut() {
        let c0 = cycle_of(f.time_s);
        let c1 = starts.iter().copied().find(|&c| c > c0).unwrap_or(u64::MAX);
        let failover = events.iter().find(|e| {
            e["kind"] == "failover" && e["cycle"].as_u64().is_some_and(|c| (c0..c1).contains(&c))
        });
        let Some(ev) = failover else { continue };
        let at = ev["cycle"].as_u64().unwrap_or(c0);
        f.failover_cycle = Some(at);
        f.unserved_before_failover = ev["unserved_before"].as_u64();
        f.primary_again_cycle = (ev["to"] == "standby")
            .then(|| {
                events
                    .iter()
                    .filter(|e| e["to"] == "primary")
                    .filter_map(|e| e["cycle"].as_u64())
                    .find(|&c| c > at)
            })
            .flatten();
    }
}

/// Fills `peak_excursion_deg` and `recovery_s` of every record from the
/// trace (sorted by time), against [`steady_bound_deg`]; returns the bound.
pub fn analyse(rows: &[TraceRow], faults: &mut [FaultRecord]) -> f64 {
    let mut times: Vec<f64> = faults.iter().map(|f| f.time_s).collect();
    times.sort_by(f64::total_cmp);
    let bound = steady_bound_deg(rows, times.first().copied());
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

#[cfg(test)]
mod tests {

    #[test]
    fn each_fault_gets_its_own_failover_and_the_primarys_return() {
        let red = serde_json::json!({"events": [
            {"cycle": 1500, "kind": "failover", "from": "primary", "to": "standby", "unserved_before": 1},
            {"cycle": 1520, "kind": "failover", "from": "standby", "to": "primary", "unserved_before": 0},
            {"cycle": 3002, "kind": "failover", "from": "primary", "to": "standby", "unserved_before": 2},
            {"cycle": 3300, "kind": "handback", "from": "standby", "to": "primary", "unserved_before": 0},
        ]});
        let fault = |t: f64, p: &str| FaultRecord {
            time_s: t,
            process: p.into(),
            ..FaultRecord::default()
        };
        let mut f = vec![fault(3.0, "controller"), fault(5.0, "estimator-b")];
        attach_failovers(&red, &mut f);
        // the host's failover at 1.5 s is before either fault
        assert_eq!(f[0].failover_cycle, Some(3002));
        assert_eq!(f[0].unserved_before_failover, Some(2));
        assert_eq!(f[0].primary_again_cycle, Some(3300));
        // the standby's hang: the drives saw nothing
        assert_eq!(f[1].failover_cycle, None);
        assert_eq!(f[1].primary_again_cycle, None);
        // without the standby there are no events
        let mut g = vec![fault(3.0, "controller")];
        attach_failovers(&serde_json::Value::Null, &mut g);
        assert_eq!(g[0].failover_cycle, None);
    }

    use super::*;

    /// A 10 s trace at 1 kHz whose tracking error (on β alone) is `e(t)`.
    fn trace(e: impl Fn(f64) -> f64) -> Vec<TraceRow> {
        (0..10_000)
            .map(|k| {
                let t = k as f64 * 1e-3;
                let d = 5.0 * (2.0 * std::f64::consts::PI * 0.5 * t).sin();
                TraceRow {
                    t_s: t,
                    beta_d_deg: d,
                    beta_deg: d - e(t),
                    ..TraceRow::default()
                }
            })
            .collect()
    }

    fn fault(time_s: f64) -> FaultRecord {
        FaultRecord {
            time_s,
            process: "controller".into(),
            kind: "killed".into(),
            ..FaultRecord::default()
        }
    }

    /// Steady error 0.01° (bound 0.05°), a fault at 4 s: the error rises
    /// linearly to 1.2° at 4.1 s and falls linearly to 0.01° at 4.7 s,
    /// where it crosses 0.05° at 4.1 + 0.6·(1.15/1.19) s.
    fn excursion(t: f64) -> f64 {
        match t {
            t if (4.0..4.1).contains(&t) => 0.01 + 11.9 * (t - 4.0),
            t if (4.1..4.7).contains(&t) => 1.2 - (1.19 / 0.6) * (t - 4.1),
            _ => 0.01,
        }
    }

    #[test]
    fn peak_and_recovery_of_a_known_excursion() {
        let rows = trace(excursion);
        let mut faults = [fault(4.0)];
        let bound = analyse(&rows, &mut faults);
        assert!((bound - 0.05).abs() < 1e-12, "bound {bound}");
        let peak = faults[0].peak_excursion_deg.expect("peak");
        assert!((peak - 1.2).abs() < 0.012, "peak {peak}");
        let expected = 0.1 + 0.6 * (1.15 / 1.19);
        let rec = faults[0].recovery_s.expect("recovered");
        assert!(
            (rec - expected).abs() <= 1.5e-3,
            "recovery {rec}, expected {expected}"
        );
    }

    #[test]
    fn the_bound_follows_the_steady_error() {
        // A steady error of 0.1° makes the bound 0.3°: the same excursion
        // recovers when it falls under 0.3°.
        let rows = trace(|t| excursion(t).max(0.1));
        let mut faults = [fault(4.0)];
        let bound = analyse(&rows, &mut faults);
        assert!((bound - 0.3).abs() < 1e-9, "bound {bound}");
        let expected = 0.1 + 0.6 * ((1.2 - 0.3) / 1.19);
        let rec = faults[0].recovery_s.expect("recovered");
        assert!(
            (rec - expected).abs() <= 1.5e-3,
            "recovery {rec}, expected {expected}"
        );
    }

    #[test]
    fn a_dip_shorter_than_the_hold_is_not_a_recovery() {
        // Under the bound for 0.3 s (4.7..5.0 s), out again until 5.2 s.
        let rows = trace(|t| {
            if (5.0..5.2).contains(&t) {
                0.5
            } else {
                excursion(t)
            }
        });
        let mut faults = [fault(4.0)];
        analyse(&rows, &mut faults);
        let rec = faults[0].recovery_s.expect("recovered");
        assert!(
            (rec - 1.2).abs() <= 1.5e-3,
            "recovery {rec}, expected 1.2 s"
        );
    }

    #[test]
    fn each_fault_is_judged_until_the_next_one() {
        // A second fault at 4.3 s, while the first is still out: the first
        // never recovers before it, and its peak is the one before 4.3 s.
        let rows = trace(excursion);
        let mut faults = [fault(4.3), fault(4.0)];
        analyse(&rows, &mut faults);
        let (second, first) = (&faults[0], &faults[1]);
        assert_eq!(first.recovery_s, None, "{first:?}");
        assert!((first.peak_excursion_deg.unwrap() - 1.2).abs() < 0.012);
        // From 4.3 s the error is 1.2 − 1.983·0.2 ≈ 0.80° and falls.
        let p2 = second.peak_excursion_deg.unwrap();
        assert!(
            (p2 - (1.2 - 1.19 / 0.6 * 0.2)).abs() < 0.003,
            "second peak {p2}"
        );
        let rec2 = second.recovery_s.expect("second recovered");
        assert!((rec2 - (0.1 + 0.6 * (1.15 / 1.19) - 0.3)).abs() <= 1.5e-3);
    }

    #[test]
    fn no_recovery_until_the_end_of_the_trace() {
        let rows = trace(|t| {
            if t >= 4.0 {
                0.2 + 0.01 * (t - 4.0)
            } else {
                0.01
            }
        });
        let mut faults = [fault(4.0), fault(20.0)];
        analyse(&rows, &mut faults);
        assert_eq!(faults[0].recovery_s, None);
        assert!((faults[0].peak_excursion_deg.unwrap() - 0.26).abs() < 1e-3);
        // A fault after the trace has nothing to judge.
        assert_eq!(faults[1].peak_excursion_deg, None);
        assert_eq!(faults[1].recovery_s, None);
    }

    #[test]
    fn with_too_little_before_the_first_fault_the_bound_comes_from_3_s_on() {
        // Fault at 1.5 s: 0.5 s before it is too little; the rows from 3 s
        // on (error 0.03°) make the bound 0.09°.
        let rows = trace(|t| if t >= 3.0 { 0.03 } else { 0.01 });
        let mut faults = [fault(1.5)];
        let bound = analyse(&rows, &mut faults);
        assert!((bound - 0.09).abs() < 1e-9, "bound {bound}");
        // Fault at 4 s: the rows from 1 s to 4 s (mostly 0.01°) decide.
        let mut faults = [fault(4.0)];
        assert!((analyse(&rows, &mut faults) - 0.05).abs() < 1e-12);
    }
}
