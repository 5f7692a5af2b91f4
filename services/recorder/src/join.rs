//! The recorder's join: the four samples of one hardware cycle (`hw/truth`,
//! `est/state`, `ctrl/torque`, `hw/winch-cmd`), matched by `header.cycle`
//! in a small fixed ring, become one trace row ([`crate::record::row`], the
//! same function as the lockstep simulator's).
//!
//! A cycle is emitted the moment its fourth sample arrives. A cycle that
//! falls out of the ring before it is complete (a sample never came: lost,
//! rejected downstream, a stage restarted) is counted in
//! [`JoinCounters::incomplete_cycles`] and not written; a sample older than
//! the ring is counted as late. Nothing allocates after [`Joiner::new`].
//!
//! Rows come out in cycle order: every input delivers its samples in cycle
//! order, so cycle `k+1`'s last sample cannot arrive before cycle `k`'s.

use serde::Serialize;
use shared_types::{EstState, TorqueCmd, Truth, WinchCmd};

use crate::record;
use crate::trace::TraceRow;

/// Cycles the join keeps open: 64 ms at 1 kHz, far more than the chain's
/// latency, far less than the subscriber buffers.
pub const RING: usize = 64;

/// One sample for the join.
#[derive(Debug, Clone, Copy)]
pub enum Part {
    /// `hw/truth`.
    Truth(Truth),
    /// `est/state`.
    Est(EstState),
    /// `ctrl/torque`.
    Torque(TorqueCmd),
    /// `hw/winch-cmd`.
    Cmd(WinchCmd),
}

impl Part {
    /// The hardware cycle the sample descends from.
    pub fn cycle(&self) -> u64 {
        match self {
            Part::Truth(s) => s.header.cycle,
            Part::Est(s) => s.header.cycle,
            Part::Torque(s) => s.header.cycle,
            Part::Cmd(s) => s.header.cycle,
        }
    }
}

/// What the join did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct JoinCounters {
    /// Rows emitted (complete cycles).
    pub rows: u64,
    /// Cycles that left the ring (or were open at the end) incomplete: not written.
    pub incomplete_cycles: u64,
    /// Samples of a cycle already out of the ring: dropped.
    pub late_samples: u64,
    /// A second sample of the same service for an open cycle: the first is kept.
    pub duplicate_samples: u64,
    /// Rows whose cycle was not above the previous row's (a publisher restart).
    pub out_of_order_rows: u64,
}

#[derive(Debug, Clone, Copy, Default)]
struct Slot {
    open: bool,
    cycle: u64,
    truth: Option<Truth>,
    est: Option<EstState>,
    torque: Option<TorqueCmd>,
    cmd: Option<WinchCmd>,
}

impl Slot {
    fn complete(&self) -> Option<TraceRow> {
        match (&self.truth, &self.est, &self.torque, &self.cmd) {
            (Some(t), Some(e), Some(q), Some(c)) => Some(record::row(t, e, q, c)),
            _ => None,
        }
    }
}

/// The join ring.
#[derive(Debug, Clone)]
pub struct Joiner {
    slots: Vec<Slot>,
    newest: Option<u64>,
    last_row: Option<u64>,
    counters: JoinCounters,
}

impl Default for Joiner {
    fn default() -> Self {
        Self::new()
    }
}

impl Joiner {
    /// An empty ring of [`RING`] cycles.
    pub fn new() -> Self {
        Joiner {
            slots: vec![Slot::default(); RING],
            newest: None,
            last_row: None,
            counters: JoinCounters::default(),
        }
    }

    /// Adds one sample; returns the trace row of its cycle if that cycle is
    /// now complete.
    pub fn push(&mut self, part: Part) -> Option<TraceRow> {
        let cycle = part.cycle();
        if let Some(n) = self.newest {
            if cycle.saturating_add(RING as u64) <= n {
                self.counters.late_samples += 1;
                return None;
            }
        }
        self.newest = Some(self.newest.map_or(cycle, |n| n.max(cycle)));
        let slot = &mut self.slots[(cycle % RING as u64) as usize];
        if slot.open && slot.cycle != cycle {
            if slot.cycle > cycle {
                // Only after a publisher restart that reset its cycle count.
                self.counters.late_samples += 1;
                return None;
            }
            self.counters.incomplete_cycles += 1;
            *slot = Slot::default();
        }
        if !slot.open {
            *slot = Slot {
                open: true,
                cycle,
                ..Slot::default()
            };
        }
        let dup = match part {
            Part::Truth(s) => set(&mut slot.truth, s),
            Part::Est(s) => set(&mut slot.est, s),
            Part::Torque(s) => set(&mut slot.torque, s),
            Part::Cmd(s) => set(&mut slot.cmd, s),
        };
        if dup {
            self.counters.duplicate_samples += 1;
            return None;
        }
        let row = slot.complete()?;
        *slot = Slot::default();
        self.counters.rows += 1;
        if self.last_row.is_some_and(|l| cycle <= l) {
            self.counters.out_of_order_rows += 1;
        }
        self.last_row = Some(cycle);
        Some(row)
    }

    /// Closes the join at the end of the run: every cycle still open is
    /// incomplete. Returns the final counters.
    pub fn finish(&mut self) -> JoinCounters {
        for slot in &mut self.slots {
            if slot.open {
                self.counters.incomplete_cycles += 1;
                *slot = Slot::default();
            }
        }
        self.counters
    }

    /// The counters so far.
    pub fn counters(&self) -> JoinCounters {
        self.counters
    }

    /// Cycles open (waiting for samples) now.
    pub fn open_cycles(&self) -> usize {
        self.slots.iter().filter(|s| s.open).count()
    }
}

/// Stores `v` unless the field is taken; true if it was (a duplicate).
fn set<T>(field: &mut Option<T>, v: T) -> bool {
    if field.is_some() {
        return true;
    }
    *field = Some(v);
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    fn truth(c: u64) -> Part {
        let mut s = Truth::default();
        s.header.cycle = c;
        s.theta = [0.01 * c as f64, 0.0, 0.0];
        Part::Truth(s)
    }
    fn est(c: u64) -> Part {
        let mut s = EstState::default();
        s.header.cycle = c;
        Part::Est(s)
    }
    fn torque(c: u64) -> Part {
        let mut s = TorqueCmd::default();
        s.header.cycle = c;
        Part::Torque(s)
    }
    fn cmd(c: u64) -> Part {
        let mut s = WinchCmd::default();
        s.header.cycle = c;
        s.header.flags = 1 << 6;
        Part::Cmd(s)
    }

    #[test]
    fn complete_cycles_become_rows_in_any_arrival_order() {
        let mut j = Joiner::new();
        // Interleaved as the processes deliver them: truth runs ahead.
        assert!(j.push(truth(0)).is_none());
        assert!(j.push(truth(1)).is_none());
        assert!(j.push(est(0)).is_none());
        assert!(j.push(torque(0)).is_none());
        assert!(j.push(est(1)).is_none());
        let r0 = j.push(cmd(0)).expect("cycle 0 complete");
        assert_eq!(r0.t_s, 0.0);
        assert_eq!(r0.flags, 1 << 6);
        assert!(j.push(torque(1)).is_none());
        let r1 = j.push(cmd(1)).expect("cycle 1 complete");
        assert!((r1.t_s - 0.001).abs() < 1e-12);
        assert!((r1.alpha_deg - 0.01f64.to_degrees()).abs() < 1e-12);
        // Order within a cycle does not matter.
        assert!(j.push(cmd(2)).is_none());
        assert!(j.push(torque(2)).is_none());
        assert!(j.push(est(2)).is_none());
        assert!(j.push(truth(2)).is_some());
        let c = j.finish();
        assert_eq!(c.rows, 3);
        assert_eq!(c.incomplete_cycles, 0);
        assert_eq!(c.out_of_order_rows, 0);
    }

    #[test]
    fn an_incomplete_cycle_falls_out_of_the_ring_counted_not_written() {
        let mut j = Joiner::new();
        let mut rows = vec![];
        for c in 0..200u64 {
            for p in [truth(c), est(c), torque(c)] {
                rows.extend(j.push(p));
            }
            // Cycle 10's command is lost.
            if c != 10 {
                rows.extend(j.push(cmd(c)));
            }
        }
        assert_eq!(rows.len(), 199);
        assert!(rows.windows(2).all(|w| w[0].t_s < w[1].t_s));
        // Cycle 10 is still counted open until its slot is reused (cycle 74).
        assert_eq!(j.counters().incomplete_cycles, 1);
        // Its command arriving now is late.
        assert!(j.push(cmd(10)).is_none());
        let c = j.finish();
        assert_eq!(c.late_samples, 1);
        assert_eq!(c.incomplete_cycles, 1);
        assert_eq!(c.rows, 199);
    }

    #[test]
    fn open_cycles_at_the_end_are_incomplete_and_duplicates_are_counted() {
        let mut j = Joiner::new();
        j.push(truth(5));
        j.push(truth(5));
        j.push(est(6));
        assert_eq!(j.open_cycles(), 2);
        let c = j.finish();
        assert_eq!(c.duplicate_samples, 1);
        assert_eq!(c.incomplete_cycles, 2);
        assert_eq!(c.rows, 0);
        assert_eq!(j.open_cycles(), 0);
    }

    #[test]
    fn a_gap_larger_than_the_ring_evicts_lazily() {
        let mut j = Joiner::new();
        j.push(truth(0));
        // Cycle 1000 maps to another slot; cycle 0 stays open until finish.
        for p in [truth(1000), est(1000), torque(1000), cmd(1000)] {
            j.push(p);
        }
        // A sample of cycle 0 is now far too old.
        assert!(j.push(est(0)).is_none());
        let c = j.finish();
        assert_eq!(c.rows, 1);
        assert_eq!(c.late_samples, 1);
        assert_eq!(c.incomplete_cycles, 1);
    }
}
