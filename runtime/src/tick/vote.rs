//! How the drives choose, cycle by cycle, between the two chains' winch
//! commands ([`Vote`]): pure, no IO, no allocation.
//!
//! One chain *leads* (the primary, at the start). In cycle `k`:
//!
//! - the leader's valid command of cycle `k` is applied the moment it
//!   comes;
//! - a valid command of cycle `k` from the other chain that comes first is
//!   held until the leader's comes (then the leader's is applied and the
//!   held one compared with it) or until `failover_ns` after the tick, when
//!   it is applied and its chain leads from then on (a *failover*). It is
//!   applied at once when the leader already answered the cycle with a
//!   degraded command;
//! - never a mix: once a command served cycle `k`, the other chain's
//!   command of `k`, whenever it comes, is only compared with it. The two
//!   *disagree* when a cable's tensions differ by more than `disagree_n`;
//! - after a failover to the standby, the primary leads again (a
//!   *handback*) once its commands agreed with the standby's in
//!   `rejoin_cycles` cycles in a row: a restarted stage rejoins as the
//!   standby and takes over only when it computes what the serving chain
//!   computes, so the handback does not jolt the camera.
//!
//! The standby runs below every primary stage on the other CPU and its
//! sensor polls the hardware's sample 50 µs after the tick, so its command
//! comes after the primary's: it comes first when the primary chain
//! stopped answering (a dead, hung or degraded stage) or the host held the
//! primary's CPU back. Its commands wake the drives only while it serves
//! (`shared_types::services::wake_only_flagged`): while the primary
//! leads, a standby command waits in its port until the drives drain it
//! at the primary's wake, at the failover time, or once the cycle is served
//! (the standby's command of the cycle before, compared with the command
//! that served that cycle).

use serde::Serialize;
use shared_types::topology::{Chain, RedundancyConfig};
use shared_types::WinchCmd;

/// The two chains' commands are compared averaged over about this many
/// cycles (an exponential mean). A sliding-mode law's switching term
/// chatters from cycle to cycle, and its sign follows the slightest
/// difference of the two estimates (one sample one chain missed, after a
/// stall), so single cycles of two sound chains differ by several N;
/// what the camera feels of a difference is its mean over the platform's
/// response time (tens of ms), which a sound pair keeps small and a
/// chain that computes something else does not.
pub const COMPARE_CYCLES: u32 = 20;
const COMPARE_GAIN: f64 = 1.0 / COMPARE_CYCLES as f64;

/// How many failovers and handbacks [`RedundancyCounters::events`] keeps
/// (the newest; `failovers` and `handbacks` count them all).
pub const EVENTS_KEPT: usize = 32;

/// A change of the leading chain.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct LeadChange {
    /// The first cycle the new leader served.
    pub cycle: u64,
    /// The chain that led before.
    pub from: Chain,
    /// The chain that leads now.
    pub to: Chain,
    /// "failover" (the leader's command did not come in time, or was
    /// degraded) or "handback" (the primary agreed again).
    pub kind: &'static str,
    /// Cycles before `cycle` that no command served (since the last served
    /// one).
    pub unserved_before: u64,
}

/// What the drives did with the two chains (`redundancy` of the hardware's
/// counters and of `report.json`).
#[derive(Debug, Clone, Serialize)]
pub struct RedundancyCounters {
    /// The standby chain ran (`[redundancy] standby`).
    pub standby: bool,
    /// Cycles each chain's command served: `[primary, standby]`.
    pub served_by: [u64; 2],
    /// Cycles no command served.
    pub unserved: u64,
    /// Cycles whose two commands were compared.
    pub compared: u64,
    /// Compared cycles whose commands disagreed by more than `disagree_n`.
    pub disagreements: u64,
    /// The bound (N).
    pub disagree_n: f64,
    /// The largest difference of a compared cycle (N).
    pub max_difference_n: f64,
    /// Failovers (the other chain took the lead).
    pub failovers: u64,
    /// Handbacks (the primary led again).
    pub handbacks: u64,
    /// The leading chain at the end.
    pub lead: Chain,
    /// The newest [`EVENTS_KEPT`] failovers and handbacks, oldest first
    /// when serialised.
    #[serde(serialize_with = "events_in_order")]
    pub events: EventRing,
}

/// A fixed ring of the newest lead changes.
#[derive(Debug, Clone, Copy)]
pub struct EventRing {
    items: [Option<LeadChange>; EVENTS_KEPT],
    next: usize,
}

impl EventRing {
    fn push(&mut self, e: LeadChange) {
        self.items[self.next] = Some(e);
        self.next = (self.next + 1) % EVENTS_KEPT;
    }

    /// Oldest first.
    pub fn iter(&self) -> impl Iterator<Item = &LeadChange> {
        self.items[self.next..]
            .iter()
            .chain(&self.items[..self.next])
            .flatten()
    }
}

fn events_in_order<S: serde::Serializer>(r: &EventRing, s: S) -> Result<S::Ok, S::Error> {
    s.collect_seq(r.iter())
}

/// What to do with a command a chain's allocator sent for the present
/// cycle, checked valid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Offer {
    /// Apply it: it serves the cycle ([`Vote::served`] next).
    Apply,
    /// Keep it ([`Vote::hold`]); [`Vote::take_due`] says when to apply it.
    Hold,
    /// The cycle is served already: compare it ([`Vote::compare`]).
    Compare,
}

/// The drives' choice between the chains, cycle by cycle (module docs).
#[derive(Debug, Clone)]
pub struct Vote {
    standby: bool,
    failover_ns: u64,
    disagree_n: f64,
    rejoin_cycles: u32,
    lead: Chain,
    cycle: u64,
    /// The command that served the present cycle, and its chain.
    served: Option<(Chain, [f64; 4])>,
    /// The same for the cycle before (the standby's command of a cycle
    /// comes after its cycle's wait ended).
    prev: Option<(u64, Chain, [f64; 4])>,
    /// The other chain's command of the present cycle, waiting for the
    /// leader's.
    held: Option<(Chain, WinchCmd)>,
    /// The chains that answered the present cycle with a degraded command.
    degraded: [bool; 2],
    last_served_cycle: Option<u64>,
    agree_run: u32,
    /// The primary's minus the standby's tensions, averaged over the
    /// compared cycles ([`COMPARE_CYCLES`]).
    mean_diff: [f64; 4],
    counters: RedundancyCounters,
}

impl Vote {
    /// The primary leads; `cfg.standby` false: the primary alone (every
    /// valid command of a cycle is applied, nothing is held).
    pub fn new(cfg: &RedundancyConfig) -> Self {
        Vote {
            standby: cfg.standby,
            failover_ns: u64::from(cfg.failover_us) * 1000,
            disagree_n: cfg.disagree_n,
            rejoin_cycles: cfg.rejoin_cycles.max(1),
            lead: Chain::Primary,
            cycle: 0,
            served: None,
            prev: None,
            held: None,
            degraded: [false; 2],
            last_served_cycle: None,
            agree_run: 0,
            mean_diff: [0.0; 4],
            counters: RedundancyCounters {
                standby: cfg.standby,
                served_by: [0; 2],
                unserved: 0,
                compared: 0,
                disagreements: 0,
                disagree_n: cfg.disagree_n,
                max_difference_n: 0.0,
                failovers: 0,
                handbacks: 0,
                lead: Chain::Primary,
                events: EventRing {
                    items: [None; EVENTS_KEPT],
                    next: 0,
                },
            },
        }
    }

    /// Whether the standby chain runs.
    pub fn standby(&self) -> bool {
        self.standby
    }

    /// The leading chain.
    pub fn lead(&self) -> Chain {
        self.lead
    }

    /// The chain whose command served the last cycle that was served.
    pub fn last_served(&self) -> Option<Chain> {
        self.served.map(|s| s.0).or(self.prev.map(|p| p.1))
    }

    /// The counters so far.
    pub fn counters(&self) -> &RedundancyCounters {
        &self.counters
    }

    /// Cycle `k` begins: the last one is closed (counted unserved if nothing
    /// served it).
    pub fn begin(&mut self, k: u64) {
        if k != self.cycle || self.served.is_some() {
            self.close();
        }
        self.cycle = k;
    }

    fn close(&mut self) {
        match self.served.take() {
            Some((c, t)) => self.prev = Some((self.cycle, c, t)),
            None => {
                self.counters.unserved += 1;
                self.prev = None;
            }
        }
        self.held = None;
        self.degraded = [false; 2];
    }

    /// When a held command is due (ns after the tick).
    pub fn failover_ns(&self) -> u64 {
        self.failover_ns
    }

    /// Whether the present cycle is served.
    pub fn is_served(&self) -> bool {
        self.served.is_some()
    }

    /// Whether the wait for the present cycle's command can end: it is
    /// served, or every running chain answered it degraded.
    pub fn is_done(&self) -> bool {
        self.served.is_some() || (self.degraded[0] && (!self.standby || self.degraded[1]))
    }

    /// A valid command of the present cycle from `chain`; `past_failover`:
    /// the failover time of the cycle has passed.
    pub fn offer(&self, chain: Chain, past_failover: bool) -> Offer {
        if self.served.is_some() {
            Offer::Compare
        } else if !self.standby
            || chain == self.lead
            || past_failover
            || self.degraded[self.lead.index()]
        {
            Offer::Apply
        } else {
            Offer::Hold
        }
    }

    /// Keep `cmd` of `chain` until the leader's comes or the failover time.
    pub fn hold(&mut self, chain: Chain, cmd: WinchCmd) {
        self.held = Some((chain, cmd));
    }

    /// The held command, to apply now: the failover time has passed, or the
    /// leader answered degraded. Taken out of the vote; apply it, then call
    /// [`Self::served`].
    pub fn take_due(&mut self, past_failover: bool) -> Option<(Chain, WinchCmd)> {
        if self.served.is_some() {
            return None;
        }
        if past_failover || self.degraded[self.lead.index()] {
            self.held.take()
        } else {
            None
        }
    }

    /// `chain` answered the present cycle with a degraded command.
    pub fn degraded(&mut self, chain: Chain) {
        self.degraded[chain.index()] = true;
    }

    /// `cmd` of `chain` was applied and serves the present cycle. A held
    /// command of the other chain is compared with it.
    pub fn served(&mut self, chain: Chain, cmd: &WinchCmd) {
        if self.served.is_some() {
            return;
        }
        self.served = Some((chain, cmd.tension));
        self.counters.served_by[chain.index()] += 1;
        if chain != self.lead {
            self.change_lead(chain, "failover");
        }
        self.last_served_cycle = Some(self.cycle);
        if let Some((c, held)) = self.held.take() {
            if c != chain {
                self.compare(c, &held);
            }
        }
    }

    fn change_lead(&mut self, to: Chain, kind: &'static str) {
        let unserved_before = match self.last_served_cycle {
            Some(last) => self.cycle.saturating_sub(last + 1),
            None => 0,
        };
        self.counters.events.push(LeadChange {
            cycle: self.cycle,
            from: self.lead,
            to,
            kind,
            unserved_before,
        });
        match kind {
            "handback" => self.counters.handbacks += 1,
            _ => self.counters.failovers += 1,
        }
        self.lead = to;
        self.counters.lead = to;
        self.agree_run = 0;
    }

    /// A valid command of `chain` for a cycle another command served (the
    /// present one, or the one before): compared with it, and counted as a
    /// disagreement beyond the bound. The primary's agreement while the
    /// standby leads counts towards the handback. A command of a cycle
    /// whose served command is not known any more is ignored.
    pub fn compare(&mut self, chain: Chain, cmd: &WinchCmd) {
        let cycle = cmd.header.cycle;
        let served = match (self.served, self.prev) {
            (Some((c, t)), _) if cycle == self.cycle => (c, t),
            (_, Some((k, c, t))) if cycle == k => (c, t),
            _ => return,
        };
        if served.0 == chain {
            return;
        }
        // The difference of this cycle's commands, averaged over the last
        // COMPARE_CYCLES compared cycles (the sign of the other chain's
        // minus the serving one's kept: the primary's minus the standby's).
        let sign = if chain == Chain::Primary { 1.0 } else { -1.0 };
        let a = COMPARE_GAIN;
        for ((d, t), s) in self.mean_diff.iter_mut().zip(&cmd.tension).zip(&served.1) {
            *d += a * (sign * (t - s) - *d);
        }
        let diff = self.mean_diff.iter().map(|d| d.abs()).fold(0.0, f64::max);
        self.counters.compared += 1;
        if diff > self.counters.max_difference_n {
            self.counters.max_difference_n = diff;
        }
        if diff > self.disagree_n {
            self.counters.disagreements += 1;
            self.agree_run = 0;
        } else if chain == Chain::Primary && self.lead == Chain::Standby {
            self.agree_run += 1;
            if self.agree_run >= self.rejoin_cycles {
                self.change_lead(Chain::Primary, "handback");
            }
        }
    }

    /// The end of the run: the last cycle is closed.
    pub fn finish(&mut self) -> &RedundancyCounters {
        if self.served.is_some() {
            self.close();
        }
        &self.counters
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> RedundancyConfig {
        RedundancyConfig {
            standby: true,
            failover_us: 500,
            disagree_n: 1.0,
            rejoin_cycles: 3,
        }
    }

    fn cmd(cycle: u64, t: f64) -> WinchCmd {
        let mut c = WinchCmd::default();
        c.header.cycle = cycle;
        c.tension = [t; 4];
        c
    }

    /// One cycle: `a` and `b` the two chains' tensions in arrival order
    /// (None: it does not come); returns the chain that served.
    fn cycle(
        v: &mut Vote,
        k: u64,
        first: (Chain, Option<f64>),
        second: (Chain, Option<f64>),
    ) -> Option<Chain> {
        v.begin(k);
        let mut served = None;
        for (chain, t) in [first, second] {
            let Some(t) = t else { continue };
            let c = cmd(k, t);
            match v.offer(chain, false) {
                Offer::Apply => {
                    v.served(chain, &c);
                    served = Some(chain);
                }
                Offer::Hold => v.hold(chain, c),
                Offer::Compare => v.compare(chain, &c),
            }
        }
        if let Some((chain, c)) = v.take_due(true) {
            v.served(chain, &c);
            served = Some(chain);
        }
        served
    }

    #[test]
    fn the_primary_serves_and_the_standby_is_compared() {
        let mut v = Vote::new(&cfg());
        for k in 0..10 {
            let s = cycle(
                &mut v,
                k,
                (Chain::Primary, Some(50.0)),
                (Chain::Standby, Some(50.5)),
            );
            assert_eq!(s, Some(Chain::Primary));
        }
        v.finish();
        let c = v.counters();
        assert_eq!(c.served_by, [10, 0]);
        assert_eq!((c.compared, c.disagreements, c.failovers), (10, 0, 0));
        // the mean of a steady 0.5 N over 10 of its 20 cycles
        let mean = 0.5 * (1.0 - (1.0 - COMPARE_GAIN).powi(10));
        assert!(
            (c.max_difference_n - mean).abs() < 1e-12,
            "{}",
            c.max_difference_n
        );
    }

    #[test]
    fn a_missing_primary_fails_over_at_once_and_never_mixes() {
        let mut v = Vote::new(&cfg());
        assert_eq!(
            cycle(
                &mut v,
                0,
                (Chain::Primary, Some(50.0)),
                (Chain::Standby, Some(50.0))
            ),
            Some(Chain::Primary)
        );
        // The primary is gone: the standby's command is held, then due.
        v.begin(1);
        let b = cmd(1, 51.0);
        assert_eq!(v.offer(Chain::Standby, false), Offer::Hold);
        v.hold(Chain::Standby, b);
        assert!(v.take_due(false).is_none(), "not before the failover time");
        let (c, held) = v.take_due(true).unwrap();
        assert_eq!((c, held.tension), (Chain::Standby, [51.0; 4]));
        v.served(c, &held);
        // The primary's late command of the same cycle is only compared.
        assert_eq!(v.offer(Chain::Primary, true), Offer::Compare);
        v.compare(Chain::Primary, &cmd(1, 200.0));
        assert_eq!(v.lead(), Chain::Standby);
        let c = v.counters();
        assert_eq!((c.served_by, c.failovers, c.disagreements), ([1, 1], 1, 1));
        let e: Vec<_> = c.events.iter().collect();
        assert_eq!(
            (e[0].cycle, e[0].kind, e[0].unserved_before),
            (1, "failover", 0)
        );
    }

    #[test]
    fn the_primary_leads_again_after_agreeing_in_a_row() {
        let mut v = Vote::new(&cfg());
        cycle(
            &mut v,
            0,
            (Chain::Standby, Some(50.0)),
            (Chain::Primary, None),
        );
        assert_eq!(v.lead(), Chain::Standby);
        // Back, but far off: held, the standby serves, a disagreement.
        let off = (Chain::Primary, Some(100.0));
        assert_eq!(
            cycle(&mut v, 1, off, (Chain::Standby, Some(50.0))),
            Some(Chain::Standby)
        );
        assert_eq!(v.counters().disagreements, 1);
        // Agreeing: once the mean difference is within the bound in three
        // cycles in a row it leads again; the standby serves until then.
        let near = (Chain::Primary, Some(50.2));
        let mut k = 2;
        while v.lead() == Chain::Standby {
            assert_eq!(
                cycle(&mut v, k, near, (Chain::Standby, Some(50.0))),
                Some(Chain::Standby)
            );
            k += 1;
            assert!(k < 200, "never agreed");
        }
        let c = v.counters();
        // cycles 1..k compared: the disagreeing ones, then three agreeing
        assert_eq!(k - 1 - c.disagreements, 3);
        assert_eq!(
            cycle(&mut v, k, near, (Chain::Standby, Some(50.0))),
            Some(Chain::Primary)
        );
        let c = v.counters();
        assert_eq!((c.failovers, c.handbacks), (1, 1));
        let kinds: Vec<_> = c.events.iter().map(|e| (e.cycle, e.kind)).collect();
        assert_eq!(kinds, [(0, "failover"), (k - 1, "handback")]);
    }

    #[test]
    fn a_degraded_leader_hands_the_cycle_over_at_once() {
        let mut v = Vote::new(&cfg());
        v.begin(0);
        v.degraded(Chain::Primary);
        assert!(!v.is_done(), "the standby may still answer");
        assert_eq!(v.offer(Chain::Standby, false), Offer::Apply);
        v.served(Chain::Standby, &cmd(0, 50.0));
        assert!(v.is_done());
        // Both degraded: done, unserved.
        v.begin(1);
        v.degraded(Chain::Standby);
        v.degraded(Chain::Primary);
        assert!(v.is_done() && !v.is_served());
        v.begin(2);
        assert_eq!(v.counters().unserved, 1);
    }

    #[test]
    fn the_standby_late_after_its_cycle_is_compared_with_the_one_before() {
        let mut v = Vote::new(&cfg());
        v.begin(0);
        v.served(Chain::Primary, &cmd(0, 50.0));
        v.begin(1);
        v.compare(Chain::Standby, &cmd(0, 100.0));
        v.compare(Chain::Standby, &cmd(7, 100.0)); // unknown: ignored
        assert_eq!((v.counters().compared, v.counters().disagreements), (1, 1));
    }

    #[test]
    fn without_the_standby_nothing_is_held() {
        let mut v = Vote::new(&RedundancyConfig {
            standby: false,
            ..cfg()
        });
        v.begin(0);
        assert_eq!(v.offer(Chain::Primary, false), Offer::Apply);
        v.degraded(Chain::Primary);
        assert!(v.is_done());
    }

    #[test]
    fn the_event_ring_keeps_the_newest_in_order() {
        let mut v = Vote::new(&RedundancyConfig {
            rejoin_cycles: 1,
            ..cfg()
        });
        for k in 0..(EVENTS_KEPT as u64 + 8) {
            // alternate: the standby serves alone, then the primary agrees
            if k % 2 == 0 {
                cycle(
                    &mut v,
                    k,
                    (Chain::Standby, Some(50.0)),
                    (Chain::Primary, None),
                );
            } else {
                cycle(
                    &mut v,
                    k,
                    (Chain::Primary, Some(50.0)),
                    (Chain::Standby, Some(50.0)),
                );
            }
        }
        let c = v.counters();
        let cycles: Vec<u64> = c.events.iter().map(|e| e.cycle).collect();
        assert_eq!(cycles.len(), EVENTS_KEPT);
        assert!(cycles.windows(2).all(|w| w[0] <= w[1]), "{cycles:?}");
        assert_eq!(c.failovers + c.handbacks, EVENTS_KEPT as u64 + 8);
    }
}
