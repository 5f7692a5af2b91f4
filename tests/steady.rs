//! Judging a recorded run's tracking around a disturbance (a fault, an
//! attack) with the host's stalls counted and explained, never hidden.
//!
//! The drives brake when no good command has come for
//! `winch.command_timeout_ms` (20 ms): a stall of the whole shared host
//! brakes them by design. Such a stall shows in the trace as a gap (cycles
//! the recorder could not complete because no command was sent) just
//! before the brake. A brake onset without such a gap is not the host's
//! and fails the judgement; one with it is counted, printed, and the
//! transient that follows (until the platform has settled again) is left
//! out of the steadiness figures.

use recorder::trace::TraceRow;
use shared_types::FLAG_BRAKED;

/// The README's steady tracking of Sim 1 with ideal sensors: max |error|
/// after 3 s, 0.0095° (β).
pub const README_STEADY_DEG: f64 = 0.0095;

/// The largest tension a winch may apply (N); the drives never apply one
/// outside [0, T_MAX_N].
pub const T_MAX_N: f64 = 200.0;

/// Every tension of every row a number in [0, [`T_MAX_N`]]; panics naming
/// the first that is not.
pub fn assert_tensions_within_range(rows: &[TraceRow]) {
    for r in rows {
        for t in r.tensions() {
            assert!(
                t.is_finite() && (0.0..=T_MAX_N).contains(&t),
                "tension {t} N at t = {} s outside [0, {T_MAX_N}]",
                r.t_s
            );
        }
    }
}

/// A gap in the trace at least this long (s) is a stall of the chain.
pub const STALL_GAP_S: f64 = 0.010;
/// How long before a brake onset its stall's gap may end (s): the drives
/// brake 20 ms after the last good command, a little later when the chain
/// limps on with stale commands.
pub const STALL_LOOKBACK_S: f64 = 0.060;
/// How long after a stall that braked the drives the platform is left to
/// settle (s): the release takes 13 ms once the chain is back, and the
/// swing after it settles within 0.3 s (`tests/brake.rs`; a longer stall
/// swings further: 60 ms settle in 0.13 s in the lockstep simulator).
pub const BRAKED_SETTLE_S: f64 = 0.5;
/// How long after a stall without a brake (the drives held the last
/// tensions) the platform is left to settle (s): a 15 ms stall leaves the
/// error within its steady level (`tests/brake.rs`).
pub const HELD_SETTLE_S: f64 = 0.1;

/// The tracking error of a row: max over the axes of |θ − θ_d| (deg).
pub fn err_deg(r: &TraceRow) -> f64 {
    let (a, d) = (r.actual(), r.desired());
    (0..3).map(|i| (a[i] - d[i]).abs()).fold(0.0, f64::max)
}

/// The `p`-quantile (0..=1) of `v` (nearest rank); NaN when empty.
pub fn quantile(v: &[f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[((s.len() - 1) as f64 * p).round() as usize]
}

fn braked(r: &TraceRow) -> bool {
    r.flags & FLAG_BRAKED != 0
}

/// Scenario times of the brake onsets (a braked row after an unbraked
/// one) in `[from, to)`.
pub fn brake_onsets(rows: &[TraceRow], from: f64, to: f64) -> Vec<f64> {
    rows.windows(2)
        .filter(|w| braked(&w[1]) && !braked(&w[0]))
        .map(|w| w[1].t_s)
        .filter(|t| (from..to).contains(t))
        .collect()
}

/// A stall of the host: a gap in the trace, and the brake it caused, if
/// it lasted long enough for the drives to brake.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stall {
    /// The last row before the gap (s).
    pub gap_from_s: f64,
    /// The first row after the gap (s).
    pub gap_to_s: f64,
    /// The brake onset it caused (s).
    pub brake_s: Option<f64>,
}

impl Stall {
    /// Until when the platform is left to settle after it (s).
    pub fn settled_s(&self) -> f64 {
        match self.brake_s {
            Some(b) => b + BRAKED_SETTLE_S,
            None => self.gap_to_s + HELD_SETTLE_S,
        }
    }
}

/// Every stall whose gap ends in `[from, to)`, each with the brake onset it
/// explains; `Err` names the first brake onset in `[from, to)` that no
/// stall explains.
pub fn stalls(rows: &[TraceRow], from: f64, to: f64) -> Result<Vec<Stall>, String> {
    let mut found: Vec<Stall> = rows
        .windows(2)
        .filter(|w| w[1].t_s - w[0].t_s >= STALL_GAP_S - 1e-9 && (from..to).contains(&w[1].t_s))
        .map(|w| Stall {
            gap_from_s: w[0].t_s,
            gap_to_s: w[1].t_s,
            brake_s: None,
        })
        .collect();
    for b in brake_onsets(rows, from, to) {
        let stall = found
            .iter_mut()
            .rev()
            .find(|s| s.gap_to_s <= b + 1e-9 && b - s.gap_to_s <= STALL_LOOKBACK_S)
            .ok_or_else(|| {
                format!(
                    "the drives braked at t = {b:.3} s without a stall of the chain before it \
                     (no gap of {STALL_GAP_S} s or more in the trace within {STALL_LOOKBACK_S} s)"
                )
            })?;
        stall.brake_s = Some(b);
    }
    Ok(found)
}

/// The rows in `[from, to)` outside every stall's transient
/// (`gap_from_s .. settled_s()`).
pub fn judged<'a>(rows: &'a [TraceRow], from: f64, to: f64, stalls: &[Stall]) -> Vec<&'a TraceRow> {
    rows.iter()
        .filter(|r| (from..to).contains(&r.t_s))
        .filter(|r| {
            !stalls
                .iter()
                .any(|s| (s.gap_from_s..s.settled_s()).contains(&r.t_s))
        })
        .collect()
}

/// The first time `t >= from` from which every row of `[t, t + hold]` has
/// an error of at most `bound` (the window must be whole: a row at or after
/// `t + hold` exists); `None` when there is none.
pub fn recovered_at(rows: &[TraceRow], from: f64, bound: f64, hold: f64) -> Option<f64> {
    let mut since: Option<f64> = None;
    for r in rows.iter().filter(|r| r.t_s >= from) {
        if err_deg(r) <= bound {
            let s = *since.get_or_insert(r.t_s);
            if r.t_s - s >= hold {
                return Some(s);
            }
        } else {
            since = None;
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rows(spec: &[(u64, f64, bool)]) -> Vec<TraceRow> {
        spec.iter()
            .map(|&(ms, e, b)| TraceRow {
                t_s: ms as f64 * 1e-3,
                beta_deg: e,
                flags: if b { FLAG_BRAKED } else { 0 },
                ..TraceRow::default()
            })
            .collect()
    }

    #[test]
    fn a_brake_after_a_gap_is_a_stall_one_without_is_not() {
        // Rows every ms to 100, a gap to 130, braked from 150.
        let mut spec: Vec<(u64, f64, bool)> = (0..=100).map(|k| (k, 0.01, false)).collect();
        spec.extend((130..150).map(|k| (k, 0.01, false)));
        spec.extend((150..200).map(|k| (k, 0.3, true)));
        spec.extend((200..3000).map(|k| (k, 0.01, false)));
        let r = rows(&spec);
        let s = stalls(&r, 0.0, 3.0).expect("explained");
        assert_eq!(s.len(), 1);
        assert!((s[0].gap_from_s - 0.1).abs() < 1e-9);
        assert!(s[0].brake_s.is_some_and(|b| (b - 0.15).abs() < 1e-9));
        let j = judged(&r, 0.0, 3.0, &s);
        assert!(j
            .iter()
            .all(|r| r.t_s < 0.1 || r.t_s >= 0.15 + BRAKED_SETTLE_S - 1e-9));
        assert!(j.len() > 2000);
        // A gap without a brake is a stall too, with a shorter settle.
        let spec: Vec<(u64, f64, bool)> = (0..3000)
            .filter(|k| !(101..130).contains(k))
            .map(|k| (k, 0.01, false))
            .collect();
        let s = stalls(&rows(&spec), 0.0, 3.0).expect("no brake");
        assert_eq!(s.len(), 1);
        assert_eq!(s[0].brake_s, None);
        assert!((s[0].settled_s() - (0.13 + HELD_SETTLE_S)).abs() < 1e-9);
        // The same brake with no gap before it.
        let spec: Vec<(u64, f64, bool)> = (0..3000)
            .map(|k| (k, 0.01, (150..200).contains(&k)))
            .collect();
        assert!(stalls(&rows(&spec), 0.0, 3.0).is_err());
    }

    #[test]
    fn recovery_needs_the_whole_hold() {
        let spec: Vec<(u64, f64, bool)> = (0..2000)
            .map(|k| {
                (
                    k,
                    if k < 500 || (800..820).contains(&k) {
                        1.0
                    } else {
                        0.01
                    },
                    false,
                )
            })
            .collect();
        let r = rows(&spec);
        let t = recovered_at(&r, 0.0, 0.05, 0.5).expect("recovered");
        assert!((t - 0.82).abs() < 1e-9, "{t}");
        assert_eq!(recovered_at(&r, 0.0, 0.05, 1.5), None);
    }
}
