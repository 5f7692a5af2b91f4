//! The judgement of a fault run's trace against its report: safety, the
//! steady level before the faults, each fault's peak, the recovery computed
//! from the trace, and the steadiness after it, with the host's stalls
//! counted ([`crate::steady`]).

use std::path::Path;

use recorder::trace::{read_trace, TraceRow};
use shared_types::FLAG_BRAKED;

use crate::json;
use crate::steady::{
    assert_tensions_within_range, err_deg, judged, quantile, recovered_at, stalls, Stall,
    README_STEADY_DEG,
};

/// Where the run is steady before its faults: after the start-up
/// transient of the paper's Sim 1 (s).
const STEADY_FROM_S: f64 = 1.5;
/// How long the error must stay under the recovery bound (s), as the
/// report's `recovery_s` counts it.
const RECOVERY_HOLD_S: f64 = 0.5;
/// The shortest stretch after the recovery that is judged steady (s).
const JUDGED_MIN_S: f64 = 1.0;

/// What a fault run's judgement found ([`check`]).
pub struct Judged {
    /// The faults' own excursion: the largest |θ − θ_d| from the first
    /// fault to the recovery, outside the transients of the host's stalls.
    pub excursion_deg: f64,
    /// The host's stalls after the first fault (not a fault's own outage).
    pub host_stalls: Vec<Stall>,
}

/// The safety and recovery checks on a finished run's trace.
///
/// - Every tension finite and in [0, T_max], before, during and after the
///   outage; the trace reaches the end of the run.
/// - Every stall of the host (a gap in the trace, [`crate::steady::stalls`]) is
///   counted and printed, its transient left out of the figures below;
///   every brake onset outside the faults' outage is explained by one. A
///   gap that begins in a fault's outage (from 50 ms before its time to
///   0.1 s after its restart) is the fault's own and is judged.
/// - The run's own steady level before the first fault: the p90 error over
///   [1.5 s, fault), at least 0.5 s of rows.
/// - Each fault's peak excursion, computed here, is the report's.
/// - The recovery of the last fault, computed here, independently of the
///   report: the first time the error stays under max(3 × level, 0.05°)
///   for 0.5 s (outside the host's stalls). The report's `recovery_s`,
///   which sees every row, is not later than the same computed on every
///   row (its bound is no tighter).
/// - From the recovery to the end, at least 1 s of rows: it stays
///   recovered (p99 under the recovery bound: a stall shorter than
///   [`crate::steady::STALL_GAP_S`] may make a blip) and never diverges (max
///   under 0.5°).
/// - The run's last second of judged rows (at least 0.5 s of them, from
///   the last 3 s): back at the level before the fault (p90 within twice
///   the level, at least twice the README's 0.0095°).
pub fn check(out: &Path, duration_s: f64) -> Judged {
    let rows = read_trace(&out.join("trace.csv")).expect("trace.csv");
    assert!(rows.len() > 1000, "{} rows", rows.len());
    assert_tensions_within_range(&rows);
    assert!(
        rows.iter().any(|r| r.t_s >= duration_s - 0.5),
        "the trace does not reach the end of the run"
    );
    let report = json(&out.join("report.json"));
    let faults = report["faults"].as_array().expect("faults");
    assert!(!faults.is_empty(), "no fault recorded");
    let mut times: Vec<f64> = faults
        .iter()
        .map(|f| f["time_s"].as_f64().expect("time_s"))
        .collect();
    times.sort_by(f64::total_cmp);
    let (first, last) = (times[0], times[times.len() - 1]);
    // Each fault's own outage: from its time (less the 50 ms the recorder
    // may lag it) to 0.1 s after it is back.
    let outages: Vec<(f64, f64)> = faults
        .iter()
        .map(|f| {
            let t0 = f["time_s"].as_f64().unwrap();
            let ms = |k: &str| f[k].as_f64().unwrap_or(0.0);
            let back = ms("outage_ms").max(ms("restarted_after_ms")) * 1e-3;
            (t0 - 0.05, t0 + back + 0.1)
        })
        .collect();

    // Stalls before the faults, and the host's after the first one (the
    // outage itself is a gap and a brake of the fault's own).
    let err = |rs: Vec<&TraceRow>| -> Vec<f64> { rs.into_iter().map(err_deg).collect() };
    let early = stalls(&rows, 0.0, first).unwrap_or_else(|e| panic!("{e}"));
    print_stalls(&early);
    let before = err(judged(&rows, STEADY_FROM_S, first, &early));
    assert!(
        before.len() >= 500,
        "{} rows before the fault at {first} s to tell the steady level ({} stalls)",
        before.len(),
        early.len()
    );
    let level = quantile(&before, 0.9);
    let host: Vec<Stall> = stalls(&rows, first, f64::INFINITY)
        .unwrap_or_else(|e| panic!("{e}"))
        .into_iter()
        .filter(|s| !outages.iter().any(|o| (o.0..o.1).contains(&s.gap_from_s)))
        .collect();
    print_stalls(&host);

    // Each fault's peak, as the report defines it.
    for f in faults {
        let t0 = f["time_s"].as_f64().unwrap();
        let t1 = times
            .iter()
            .copied()
            .find(|&t| t > t0 + 1e-9)
            .unwrap_or(f64::INFINITY);
        let peak = rows
            .iter()
            .filter(|r| (t0..t1).contains(&r.t_s))
            .map(err_deg)
            .fold(0.0, f64::max);
        let reported = f["peak_excursion_deg"]
            .as_f64()
            .expect("peak_excursion_deg");
        assert!(
            (peak - reported).abs() < 1e-9,
            "peak from the trace {peak}°, reported {reported}°: {f}"
        );
    }

    let bound_rec = (3.0 * level).max(0.05);
    let calm: Vec<TraceRow> = judged(&rows, 0.0, f64::INFINITY, &host)
        .into_iter()
        .copied()
        .collect();
    let recovered = recovered_at(&calm, last, bound_rec, RECOVERY_HOLD_S).unwrap_or_else(|| {
        panic!(
            "no recovery under {bound_rec:.4}° for {RECOVERY_HOLD_S} s after the fault at {last} s \
             ({} stalls of the host left out)",
            host.len()
        )
    });
    let reported = faults
        .iter()
        .filter(|f| f["time_s"].as_f64() == Some(last))
        .map(|f| f["time_s"].as_f64().unwrap() + f["recovery_s"].as_f64().expect("recovery_s"))
        .fold(f64::INFINITY, f64::min);
    if report["fault_steady_bound_deg"].as_f64().unwrap_or(0.0) >= bound_rec {
        if let Some(raw) = recovered_at(&rows, last, bound_rec, RECOVERY_HOLD_S) {
            assert!(
                reported <= raw + 1e-6,
                "the report's recovery at {reported:.3} s is later than the trace's {raw:.3} s"
            );
        }
    }
    let late: Vec<Stall> = host
        .iter()
        .copied()
        .filter(|s| s.settled_s() > recovered)
        .collect();
    let after = err(judged(&rows, recovered, f64::INFINITY, &late));
    assert!(
        after.len() as f64 >= JUDGED_MIN_S * 1000.0,
        "only {} rows to judge after the recovery at {recovered:.3} s ({} stalls after it)",
        after.len(),
        late.len()
    );
    let (p99, max) = (quantile(&after, 0.99), quantile(&after, 1.0));
    let end_rows = judged(
        &rows,
        (duration_s - 3.0).max(recovered),
        f64::INFINITY,
        &late,
    );
    let end = err(end_rows[end_rows.len().saturating_sub(1000)..].to_vec());
    assert!(
        end.len() >= 500,
        "only {} rows to judge at the end ({} stalls)",
        end.len(),
        late.len()
    );
    let p90_end = quantile(&end, 0.9);
    let bound_end = 2.0 * level.max(README_STEADY_DEG);
    println!(
        "steady before the fault: p90 {level:.4}°; recovered at {recovered:.3} s (report: \
         {reported:.3} s); after it ({} rows, {} stalls left out): p99 {p99:.4}°, max {max:.4}° \
         (bound {bound_rec:.4}°); last {} judged rows p90 {p90_end:.4}° (bound {bound_end:.4}°)",
        after.len(),
        late.len(),
        end.len()
    );
    assert!(
        p99 <= bound_rec && max < 0.5,
        "tracking error from the recovery at {recovered:.3} s: p99 {p99:.4}°, max {max:.4}° \
         (recovered under {bound_rec:.4}°)"
    );
    assert!(
        p90_end <= bound_end,
        "tracking error at the end: p90 {p90_end:.4}°, before the fault {level:.4}° \
         (bound {bound_end:.4}°)"
    );
    let excursion_deg = calm
        .iter()
        .filter(|r| (first..=recovered).contains(&r.t_s))
        .map(err_deg)
        .fold(0.0, f64::max);
    Judged {
        excursion_deg,
        host_stalls: host,
    }
}

/// Every stall, printed: the judgement leaves their transients out.
fn print_stalls(stalls: &[Stall]) {
    for s in stalls {
        println!(
            "a stall of the host: no rows {:.3}..{:.3} s, brake {:?}",
            s.gap_from_s, s.gap_to_s, s.brake_s
        );
    }
}

/// A restarted controller's reference starts where the platform is and
/// blends back into the mode, so the trace's own error hides what the
/// camera did. Against the scenario's reference (the lockstep simulator's,
/// a function of the cycle alone): the trace's reference is that one again
/// from 2 s after the fault at `t0` on (the restart went on with the same
/// sine), and the camera's largest departure from it after `t0` is
/// returned, outside the transients of the host's `stalls`. The run is
/// `tests/faults.rs`' (9 s, ideal sensors).
pub fn against_the_scenario(rows: &[TraceRow], t0: f64, stalls: &[Stall]) -> f64 {
    let sets = [
        "sensors.ideal=true".to_string(),
        "run.duration_s=9".to_string(),
    ];
    let cfg = launch_config::LaunchConfig::load(None, &sets).expect("config");
    let mut chain = launch_lockstep::Chain::new(&cfg).expect("chain");
    let sim: Vec<TraceRow> = (0..9000).map(|_| chain.cycle()).collect();
    let mut worst: f64 = 0.0;
    for r in judged(rows, t0, f64::INFINITY, stalls) {
        let k = (r.t_s * 1000.0).round() as usize;
        let want = sim[k].desired();
        let (a, d) = (r.actual(), r.desired());
        worst = (0..3).map(|i| (a[i] - want[i]).abs()).fold(worst, f64::max);
        if r.t_s >= t0 + 2.0 {
            for i in 0..3 {
                assert!(
                    (d[i] - want[i]).abs() < 1e-6,
                    "at {} s the reference is {:?}, the scenario's {:?}",
                    r.t_s,
                    d,
                    want
                );
            }
        }
    }
    worst
}

/// After a brake the platform is back under 0.05° within this long (s).
pub const SETTLE_S: f64 = 0.3;

/// The judgement of `stall @4s for 30ms` in the run in `out`: the drives
/// brake within 0.2 s of 4 s and leave the brake within 80 ms; after the
/// release the error stays within 0.2° for [`SETTLE_S`] and its p99 is
/// under 0.05° from then on, the host's own stalls left out.
pub fn check_stall(out: &Path) {
    let rows = read_trace(&out.join("trace.csv")).expect("trace.csv");
    assert_tensions_within_range(&rows);
    let braked = |r: &TraceRow| r.flags & FLAG_BRAKED != 0;
    let onset = rows
        .windows(2)
        .position(|w| w[0].t_s >= 3.99 && braked(&w[1]) && !braked(&w[0]))
        .map(|i| i + 1)
        .expect("the stall brakes the drives");
    assert!(
        (4.0..4.2).contains(&rows[onset].t_s),
        "the brake at {} s, not after the stall at 4 s",
        rows[onset].t_s
    );
    let release = onset
        + rows[onset..]
            .iter()
            .position(|r| !braked(r))
            .expect("the drives leave the brake");
    let braked_ms = (rows[release].t_s - rows[onset].t_s) * 1000.0;
    assert!(
        braked_ms <= 80.0,
        "braked for {braked_ms:.0} ms (the stall lasts 30 ms, the release takes 13 ms)"
    );
    let t_rel = rows[release].t_s;
    // A stall of the host after the release (not the planned one) swings
    // the platform on its own: its transient is left out, and printed.
    let host = stalls(&rows, t_rel, f64::INFINITY).unwrap_or_else(|e| panic!("{e}"));
    let peak = judged(&rows, t_rel, t_rel + SETTLE_S, &host)
        .into_iter()
        .map(err_deg)
        .fold(0.0, f64::max);
    let settled: Vec<f64> = judged(&rows, t_rel + SETTLE_S, f64::INFINITY, &host)
        .into_iter()
        .map(err_deg)
        .collect();
    let late = quantile(&settled, 0.99);
    println!(
        "stall: braked {braked_ms:.0} ms from {:.3} s; peak {peak:.3}° in the {SETTLE_S} s after \
         the release; then p99 {late:.4}° ({} rows, {} stalls of the host left out)",
        rows[onset].t_s,
        settled.len(),
        host.len()
    );
    assert!(peak <= 0.2, "{peak:.3}° after the release (bound 0.2°)");
    assert!(
        settled.len() >= 1000,
        "only {} rows to judge",
        settled.len()
    );
    assert!(
        late <= 0.05,
        "p99 {late:.4}° from 0.3 s after the release (bound 0.05°)"
    );
}
