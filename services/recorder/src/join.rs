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
//!
//! With the standby chain on ([`Joiner::with_standby`]) each cycle has two
//! chains' samples, and its row is made of the chain whose command the
//! drives applied: `hw/truth` of cycle `k+1` says which one that was
//! (`FLAG_STANDBY_SERVES`), so a row comes one cycle later. The trace then
//! has the platform's reference and commands through a failover, not a
//! gap while the primary restarts. The scenario's last cycle, which no
//! truth follows, takes the primary's samples if they came, else the
//! standby's.

use serde::Serialize;
use shared_types::{EstState, TorqueCmd, Truth, WinchCmd, FLAG_LAST_CYCLE, FLAG_STANDBY_SERVES};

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
    /// `b/est/state`.
    EstB(EstState),
    /// `b/ctrl/torque`.
    TorqueB(TorqueCmd),
    /// `b/hw/winch-cmd`.
    CmdB(WinchCmd),
}

impl Part {
    /// The hardware cycle the sample descends from.
    pub fn cycle(&self) -> u64 {
        match self {
            Part::Truth(s) => s.header.cycle,
            Part::Est(s) | Part::EstB(s) => s.header.cycle,
            Part::Torque(s) | Part::TorqueB(s) => s.header.cycle,
            Part::Cmd(s) | Part::CmdB(s) => s.header.cycle,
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

/// One chain's samples of a cycle.
#[derive(Debug, Clone, Copy, Default)]
struct ChainParts {
    est: Option<EstState>,
    torque: Option<TorqueCmd>,
    cmd: Option<WinchCmd>,
}

impl ChainParts {
    fn row(&self, t: &Truth) -> Option<TraceRow> {
        match (&self.est, &self.torque, &self.cmd) {
            (Some(e), Some(q), Some(c)) => Some(record::row(t, e, q, c)),
            _ => None,
        }
    }
}

/// Which chain's samples make a cycle's row.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
enum Served {
    /// Not known yet (the next cycle's truth has not come).
    #[default]
    Unknown,
    Primary,
    Standby,
    /// The scenario's last cycle: the primary's if complete, else the standby's.
    Either,
}

#[derive(Debug, Clone, Copy, Default)]
struct Slot {
    open: bool,
    /// Closed with its row written (`cycle` kept): the other chain's
    /// samples of that cycle, still to come, are not a new cycle.
    written: bool,
    cycle: u64,
    truth: Option<Truth>,
    chains: [ChainParts; 2],
    served: Served,
}

impl Slot {
    fn complete(&self) -> Option<TraceRow> {
        let t = self.truth.as_ref()?;
        let [a, b] = &self.chains;
        match self.served {
            Served::Unknown => None,
            Served::Primary => a.row(t),
            Served::Standby => b.row(t),
            Served::Either => a.row(t).or_else(|| b.row(t)),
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
    /// Two chains: a row waits for the next cycle's truth to say which.
    standby: bool,
}

impl Default for Joiner {
    fn default() -> Self {
        Self::new()
    }
}

impl Joiner {
    /// An empty ring of [`RING`] cycles, for one chain.
    pub fn new() -> Self {
        Joiner {
            slots: vec![Slot::default(); RING],
            newest: None,
            last_row: None,
            counters: JoinCounters::default(),
            standby: false,
        }
    }

    /// The same for the primary and the standby chain: each row of the
    /// chain the drives applied.
    pub fn with_standby() -> Self {
        Joiner {
            standby: true,
            ..Self::new()
        }
    }

    /// Adds one sample; returns the trace row it completes, if any: of its
    /// own cycle, or (with the standby chain, a truth) of the cycle before.
    pub fn push(&mut self, part: Part) -> Option<TraceRow> {
        if let (true, Part::Truth(t)) = (self.standby, &part) {
            let served = if t.header.flags & FLAG_STANDBY_SERVES != 0 {
                Served::Standby
            } else {
                Served::Primary
            };
            let before = t.header.cycle.checked_sub(1);
            if let Some(row) = before.and_then(|k| self.decide(k, served)) {
                // the truth itself cannot complete its own cycle yet
                let _ = self.add(part);
                return Some(row);
            }
        }
        self.add(part)
    }

    /// Cycle `k` was served by `served`: its row, if its samples are in.
    fn decide(&mut self, k: u64, served: Served) -> Option<TraceRow> {
        let slot = &mut self.slots[(k % RING as u64) as usize];
        if !slot.open || slot.cycle != k {
            return None;
        }
        slot.served = served;
        self.emit(k)
    }

    /// The row of open cycle `k` if it is complete (the slot freed).
    fn emit(&mut self, k: u64) -> Option<TraceRow> {
        let slot = &mut self.slots[(k % RING as u64) as usize];
        let row = slot.complete()?;
        *slot = Slot {
            written: true,
            cycle: k,
            ..Slot::default()
        };
        self.counters.rows += 1;
        if self.last_row.is_some_and(|l| k <= l) {
            self.counters.out_of_order_rows += 1;
        }
        self.last_row = Some(k);
        Some(row)
    }

    /// Puts `part` into its cycle's slot; the cycle's row if now complete.
    fn add(&mut self, part: Part) -> Option<TraceRow> {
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
        if !slot.open && slot.written && slot.cycle == cycle {
            // The other chain's sample of a cycle already written.
            return None;
        }
        if !slot.open {
            *slot = Slot {
                open: true,
                cycle,
                ..Slot::default()
            };
        }
        let [a, b] = &mut slot.chains;
        let dup = match part {
            Part::Truth(s) => {
                if !self.standby {
                    slot.served = Served::Primary;
                } else if s.header.flags & FLAG_LAST_CYCLE != 0 {
                    slot.served = Served::Either;
                }
                set(&mut slot.truth, s)
            }
            Part::Est(s) => set(&mut a.est, s),
            Part::Torque(s) => set(&mut a.torque, s),
            Part::Cmd(s) => set(&mut a.cmd, s),
            Part::EstB(s) => set(&mut b.est, s),
            Part::TorqueB(s) => set(&mut b.torque, s),
            Part::CmdB(s) => set(&mut b.cmd, s),
        };
        if dup {
            self.counters.duplicate_samples += 1;
            return None;
        }
        self.emit(cycle)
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

    fn served_by_standby(p: Part) -> Part {
        match p {
            Part::Truth(mut s) => {
                s.header.flags |= FLAG_STANDBY_SERVES;
                Part::Truth(s)
            }
            p => p,
        }
    }
    fn chain_b(p: Part) -> Part {
        match p {
            Part::Est(s) => Part::EstB(s),
            Part::Torque(mut s) => {
                s.theta_d = [1.0, 0.0, 0.0];
                Part::TorqueB(s)
            }
            Part::Cmd(s) => Part::CmdB(s),
            p => p,
        }
    }

    #[test]
    fn with_the_standby_each_row_is_of_the_chain_that_served() {
        let mut j = Joiner::with_standby();
        let mut rows = vec![];
        // Cycles 0–9, both chains' samples, but: the standby served 3–7
        // (the truth of the next cycle says so), the primary's samples of
        // 6–7 never came, nor its command of cycle 1 (which it served).
        for c in 0..10u64 {
            let t = truth(c);
            rows.extend(j.push(if (4..=8).contains(&c) {
                served_by_standby(t)
            } else {
                t
            }));
            for p in [est(c), torque(c), cmd(c)] {
                let lost = (6..=7).contains(&c) || (c == 1 && matches!(p, Part::Cmd(_)));
                if !lost {
                    rows.extend(j.push(p));
                }
                rows.extend(j.push(chain_b(p)));
            }
        }
        let cycles: Vec<u64> = rows
            .iter()
            .map(|r| (r.t_s * 1000.0).round() as u64)
            .collect();
        assert_eq!(cycles, [0, 2, 3, 4, 5, 6, 7, 8]);
        let from_b: Vec<bool> = rows.iter().map(|r| r.alpha_d_deg != 0.0).collect();
        assert_eq!(from_b, [false, false, true, true, true, true, true, false]);
        // Cycle 1 (its command lost) and cycle 9 (no truth after it) are open.
        let c = j.finish();
        assert_eq!(
            (c.rows, c.incomplete_cycles, c.out_of_order_rows),
            (8, 2, 0)
        );
    }

    #[test]
    fn with_the_standby_the_other_chains_later_samples_are_not_a_new_cycle() {
        let mut j = Joiner::with_standby();
        let mut rows = 0;
        for p in [truth(0), est(0), torque(0), cmd(0), truth(1)] {
            rows += usize::from(j.push(p).is_some());
        }
        assert_eq!(rows, 1, "cycle 0 from the primary, once truth 1 said so");
        // The standby, lower in priority, delivers its cycle-0 samples after.
        for p in [est(0), torque(0), cmd(0)] {
            assert!(j.push(chain_b(p)).is_none());
        }
        assert_eq!(j.open_cycles(), 1, "only cycle 1");
        let c = j.finish();
        assert_eq!(
            (c.rows, c.incomplete_cycles, c.duplicate_samples),
            (1, 1, 0)
        );
    }

    #[test]
    fn with_the_standby_the_last_cycle_takes_either_chain() {
        let mut j = Joiner::with_standby();
        let mut last = Truth::default();
        last.header.cycle = 0;
        last.header.flags = FLAG_LAST_CYCLE;
        assert!(j.push(Part::Truth(last)).is_none());
        for p in [est(0), torque(0)] {
            assert!(j.push(chain_b(p)).is_none());
        }
        let r = j
            .push(chain_b(cmd(0)))
            .expect("the standby's samples complete it");
        assert_eq!(r.alpha_d_deg, 1.0f64.to_degrees());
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
