//! The drives while they serve one cycle ([`Drives`]): every command that
//! arrives is checked, then applied, held or compared as the
//! [`super::vote::Vote`] says, with its latency and deadline accounted.

use shared_types::hardware::{Arrival, Hardware, Refusal};
use shared_types::topology::Chain;
use shared_types::{WinchCmd, PERIOD_NS};

use super::{vote, ClockHists, TickCounters};
use crate::clock::{age_ns, monotonic_ns};
use crate::ipc::Input;
use crate::process::RateLimited;
use crate::timing::StageTimers;

/// The drives while they serve cycle `k` (ticked at `t_k`): the hardware,
/// the accounting and the vote.
pub(super) struct Drives<'a, H: Hardware> {
    pub(super) hw: &'a mut H,
    pub(super) timers: &'a mut StageTimers,
    pub(super) c: &'a mut TickCounters,
    pub(super) hists: ClockHists,
    pub(super) deadline_ns: u64,
    pub(super) vote: &'a mut vote::Vote,
    pub(super) k: u64,
    pub(super) t_k: u64,
}

impl<H: Hardware> Drives<'_, H> {
    /// The arrival of a command of `chain` now, at its scenario time kept
    /// inside cycle `k`.
    pub(super) fn now(&self, chain: Chain) -> Arrival {
        let t_a = monotonic_ns();
        let offset = age_ns(t_a, self.t_k).min(PERIOD_NS - 1);
        Arrival {
            t_ns: self.k * PERIOD_NS + offset,
            now_ns: t_a,
            chain,
        }
    }

    /// A command of `chain` that arrived during cycle `k`: checked, then
    /// applied, held or compared as the vote says. Returns false for one
    /// refused as broken or foreign (not the chain's own stream).
    pub(super) fn take(&mut self, chain: Chain, cmd: WinchCmd, past_failover: bool) -> bool {
        let at = self.now(chain);
        self.c.commands_received += 1;
        let age = age_ns(at.now_ns, cmd.header.origin_ns);
        match self.hw.check(&cmd, at) {
            Ok(()) => {}
            Err(r) => {
                self.c.rejected += 1;
                match r {
                    Refusal::Payload(why) | Refusal::Header(why) => {
                        self.c.rejected_by_reason.count(&why);
                        return false;
                    }
                    Refusal::Flagged => {
                        // The chain answered: degraded.
                        self.c.rejected_fatal_flag += 1;
                        self.timers.record(StageTimers::INPUT_AGE, age);
                        if cmd.header.cycle == self.k {
                            self.vote.degraded(chain);
                        }
                        return true;
                    }
                }
            }
        }
        self.timers.record(StageTimers::INPUT_AGE, age);
        if cmd.header.cycle == self.k {
            if let Some(by_chain) = self.hists.by_chain {
                self.timers.record(by_chain[chain.index()], age);
            }
            match self.vote.offer(chain, past_failover) {
                vote::Offer::Apply => self.serve(chain, &cmd, at),
                vote::Offer::Hold => self.vote.hold(chain, cmd),
                vote::Offer::Compare => self.vote.compare(chain, &cmd),
            }
        } else {
            if cmd.header.cycle < self.k {
                if chain == self.vote.lead() {
                    self.c.late_commands += 1;
                } else {
                    self.c.late_commands_other_chain += 1;
                }
            }
            // A late command of the leader is the freshest the drives have
            // while this cycle has none; any other is compared with what
            // served its cycle.
            if chain == self.vote.lead() && !self.vote.is_served() {
                self.hw.apply(&cmd, at);
                self.c.commands_applied += 1;
            } else {
                self.vote.compare(chain, &cmd);
            }
        }
        true
    }

    /// Every command queued on `chain`'s port `input`, oldest first,
    /// through [`Self::take`]; a receive error counted and warned of (at
    /// most once per second).
    pub(super) fn take_queued(
        &mut self,
        chain: Chain,
        input: &Input<WinchCmd>,
        past_failover: bool,
        io_warn: &mut RateLimited,
    ) {
        if let Err(e) = input.drain_each(|cmd| self.take(chain, cmd, past_failover)) {
            self.c.receive_errors += 1;
            if let Some(n) = io_warn.hit(monotonic_ns()) {
                tracing::warn!(count = n, "receive failed: {e}");
            }
        }
    }

    /// Applies `cmd` of `chain`: it serves cycle `k`; its end-to-end
    /// latency is recorded and a deadline miss counted.
    fn serve(&mut self, chain: Chain, cmd: &WinchCmd, at: Arrival) {
        self.hw.apply(cmd, at);
        self.c.commands_applied += 1;
        self.vote.served(chain, cmd);
        let age = age_ns(at.now_ns, cmd.header.origin_ns);
        self.timers.record(self.hists.e2e, age);
        if age > self.deadline_ns {
            self.c.deadline_misses += 1;
        }
    }

    /// Applies the held command when it is due.
    pub(super) fn apply_due(&mut self, past_failover: bool) {
        if let Some((chain, cmd)) = self.vote.take_due(past_failover) {
            let at = self.now(chain);
            self.serve(chain, &cmd, at);
        }
    }
}
