//! The trace rows of a recording: the cycles whose four samples
//! (`/hw/truth`, `/est/state`, `/ctrl/torque`, `/hw/winch-cmd`) are all
//! there and valid, made by [`crate::record::row`] as the recorder's join
//! and the lockstep simulator make them, in cycle order. Of two samples of
//! one service for one cycle (a publisher that restarted and published it
//! again) the first counts, as in the join.
//!
//! A recording with the standby chain's samples (`/b/...`) takes each
//! cycle's from the chain the drives applied, as the join does: the next
//! cycle's truth says which (`FLAG_STANDBY_SERVES`); without a next truth,
//! the primary's if complete, else the standby's.

use std::collections::BTreeMap;

use shared_types::{EstState, Ranges, TorqueCmd, Truth, Validate, WinchCmd, FLAG_STANDBY_SERVES};

use super::read::{Rec, Recording};
use crate::record;
use crate::trace::TraceRow;

/// One chain's samples of a cycle as far as they came.
type ChainParts = (Option<EstState>, Option<TorqueCmd>, Option<WinchCmd>);

/// The samples of one cycle: the truth, the primary's, the standby's.
type Parts = (Option<Truth>, [ChainParts; 2]);

fn add<T: Validate + Copy>(
    map: &mut BTreeMap<u64, Parts>,
    v: &[Rec<T>],
    cycle: impl Fn(&T) -> u64,
    slot: impl Fn(&mut Parts) -> &mut Option<T>,
) {
    let ranges = Ranges::default();
    for r in v {
        if r.sample.validate(&ranges).is_ok() {
            let p = map.entry(cycle(&r.sample)).or_default();
            slot(p).get_or_insert(r.sample);
        }
    }
}

fn row(t: &Truth, c: &ChainParts) -> Option<TraceRow> {
    match c {
        (Some(e), Some(q), Some(w)) => Some(record::row(t, e, q, w)),
        _ => None,
    }
}

/// The trace rows of `rec`.
pub fn trace_rows(rec: &Recording) -> Vec<TraceRow> {
    let mut map: BTreeMap<u64, Parts> = BTreeMap::new();
    add(&mut map, &rec.truth, |s| s.header.cycle, |p| &mut p.0);
    add(&mut map, &rec.est, |s| s.header.cycle, |p| &mut p.1[0].0);
    add(&mut map, &rec.torque, |s| s.header.cycle, |p| &mut p.1[0].1);
    add(&mut map, &rec.cmd, |s| s.header.cycle, |p| &mut p.1[0].2);
    add(&mut map, &rec.est_b, |s| s.header.cycle, |p| &mut p.1[1].0);
    add(
        &mut map,
        &rec.torque_b,
        |s| s.header.cycle,
        |p| &mut p.1[1].1,
    );
    add(&mut map, &rec.cmd_b, |s| s.header.cycle, |p| &mut p.1[1].2);
    let two_chains = !(rec.est_b.is_empty() && rec.torque_b.is_empty() && rec.cmd_b.is_empty());
    map.iter()
        .filter_map(|(&k, (truth, [a, b]))| {
            let t = truth.as_ref()?;
            if !two_chains {
                return row(t, a);
            }
            let next = k.checked_add(1).and_then(|n| map.get(&n)).and_then(|p| p.0);
            match next.map(|n| n.header.flags & FLAG_STANDBY_SERVES != 0) {
                Some(false) => row(t, a),
                Some(true) => row(t, b),
                None => row(t, a).or_else(|| row(t, b)),
            }
        })
        .collect()
}
