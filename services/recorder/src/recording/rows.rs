//! The trace rows of a recording: the cycles whose four samples
//! (`/hw/truth`, `/est/state`, `/ctrl/torque`, `/hw/winch-cmd`) are all
//! there and valid, made by [`crate::record::row`] as the recorder's join
//! and the lockstep simulator make them, in cycle order. Of two samples of
//! one service for one cycle (a publisher that restarted and published it
//! again) the first counts, as in the join.

use std::collections::BTreeMap;

use shared_types::{EstState, Ranges, TorqueCmd, Truth, Validate, WinchCmd};

use super::read::{Rec, Recording};
use crate::record;
use crate::trace::TraceRow;

/// The four samples of one cycle as far as they came.
type Parts = (
    Option<Truth>,
    Option<EstState>,
    Option<TorqueCmd>,
    Option<WinchCmd>,
);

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

/// The trace rows of `rec`.
pub fn trace_rows(rec: &Recording) -> Vec<TraceRow> {
    let mut map: BTreeMap<u64, Parts> = BTreeMap::new();
    add(&mut map, &rec.truth, |s| s.header.cycle, |p| &mut p.0);
    add(&mut map, &rec.est, |s| s.header.cycle, |p| &mut p.1);
    add(&mut map, &rec.torque, |s| s.header.cycle, |p| &mut p.2);
    add(&mut map, &rec.cmd, |s| s.header.cycle, |p| &mut p.3);
    map.values()
        .filter_map(|p| match p {
            (Some(t), Some(e), Some(q), Some(c)) => Some(record::row(t, e, q, c)),
            _ => None,
        })
        .collect()
}
