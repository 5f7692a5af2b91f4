//! Millisecond hang detection: a stage whose input comes and whose output
//! does not.
//!
//! The supervisor polls every service of the control path off the control
//! path (its own subscribers, on the recorder's CPU, every
//! [`crate::WATCH_POLL`]) and notes when it first saw each cycle of each.
//! A stage (`Role::Stage`: woken by its first input, publishing its first
//! output) is hung when, with `lag_cycles` = N and `lag_ms` = T
//! (`[supervisor]`):
//!
//! 1. its present instance has published an output, and has done so since
//!    the present instance of its upstream began (a new instance, or one
//!    whose upstream restarted, is watched by its heartbeat until then:
//!    start-ups and reconnections take longer);
//! 2. its input has come N cycles past its last output, and the N-th of
//!    those inputs was seen T ago or more; and
//! 3. its input still comes: the newest was seen less than T ago; and
//! 4. at the clock's pace: since that N-th input it has come no more
//!    cycles than milliseconds passed (and [`CATCH_UP_SLACK`]); and
//! 5. and for T the stage has neither slept and woken (a voluntary context
//!    switch, `/proc/PID/status`), nor waited for a CPU for half the time
//!    (`/proc/PID/schedstat`), nor been in the kernel for I/O (state `D`).
//!    A stage wakes and sleeps again for every input it takes: one that
//!    refuses its inputs (stale after a stall, say) publishes nothing and
//!    is alive, and so is one asleep past a lost wake-up, which its
//!    silence deadline (5 periods, shorter than T) wakes; one that the
//!    higher priorities of the chain pre-empt while
//!    they catch up after a stall is starved, not hung. A stopped,
//!    deadlocked or spinning stage is none of these.
//! 6. T is `lag_ms` for a stopped stage (state `T`: a signal or a
//!    debugger stopped it, it cannot answer), [`SLEEPING_FACTOR`] times
//!    that for a sleeping or running one: on a host that stalls (a shared
//!    vCPU), live stages go without a wake-up for several ms now and then.
//!
//! A stall of the host stops the stage's upstream as well (the whole chain
//! shares one CPU, and a driver of real hardware is a process of the same
//! host), so its input stops coming (3); the clock then catches up cycle
//! by cycle in a burst, pre-empting the stages for as long as it lasts (6
//! ms after a 150 ms stall), faster than its pace (4). A hung stage downstream of
//! another gets no input (3): only the first stage that stops answering is
//! found. The hardware's process, whose input is the chain's output, and
//! the observers are watched by their heartbeat alone.
//!
//! Only samples under the publisher's present epoch count, with stamps
//! within a second of the supervisor's clock, each cycle at its first
//! sighting: a copy of a real sample under another epoch or with a forged
//! time stamp changes nothing.

use runtime::clock::monotonic_ns;
use runtime::ipc::{Input, IpcError, IpcNode};
use shared_types::services::{
    B_CTRL_TORQUE, B_EST_STATE, B_HW_WINCH_CMD, B_SENSE_SAMPLE, CTRL_TORQUE, EST_STATE, HW_RAW,
    HW_WINCH_CMD, SENSE_SAMPLE,
};
use shared_types::topology::{self, Role};
use shared_types::{EstState, HasHeader, Header, RawHw, SenseSample, TorqueCmd, PERIOD_NS};

use crate::children::Stack;

/// How many sightings of a service the detector keeps: 64 ms at 1 kHz,
/// more than the longest wait of rule 6 (3 × `lag_ms` ≤ 60 ms, the launch
/// file's bound).
const RING: usize = 64;
/// A stamp further than this from the supervisor's clock is not believed.
const PLAUSIBLE_NS: u64 = 1_000_000_000;
/// How many times `lag_ms` a stage that is not stopped (sleeping or
/// running) must have been silent: a host delays a live stage so for a
/// while, it never stops one.
const SLEEPING_FACTOR: u64 = 3;
/// Cycles the input may run ahead of the clock's pace and still count as
/// ticking (the supervisor's look and the publisher's wake-up jitter).
const CATCH_UP_SLACK: u64 = 2;

/// The last [`RING`] cycles seen on one service: (cycle, publisher's
/// epoch, when the supervisor first saw it).
#[derive(Debug, Clone)]
struct Sightings {
    service: &'static str,
    seen: [Option<(u64, u32, u64)>; RING],
    next: usize,
}

impl Sightings {
    fn new(service: &'static str) -> Self {
        Sightings {
            service,
            seen: [None; RING],
            next: 0,
        }
    }

    fn observe(&mut self, h: &Header, now: u64) {
        if h.stamp_ns > now + PLAUSIBLE_NS || h.stamp_ns + PLAUSIBLE_NS < now {
            return;
        }
        if self
            .seen
            .iter()
            .flatten()
            .any(|&(c, e, _)| c == h.cycle && e == h.epoch)
        {
            return;
        }
        self.seen[self.next] = Some((h.cycle, h.epoch, now));
        self.next = (self.next + 1) % RING;
    }

    fn of_epoch(&self, epoch: u32) -> impl Iterator<Item = (u64, u64)> + '_ {
        self.seen
            .iter()
            .flatten()
            .filter(move |s| s.1 == epoch)
            .map(|&(c, _, t)| (c, t))
    }

    /// The newest cycle under `epoch`, and when it was seen.
    fn newest(&self, epoch: u32) -> Option<(u64, u64)> {
        self.of_epoch(epoch).max_by_key(|s| s.0)
    }
}

/// A stage found hung.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hung {
    /// Its index in the stack.
    pub proc: usize,
    /// When its first unanswered input was seen (ns): the hang's onset.
    pub since_ns: u64,
    /// Cycles its input is ahead of its last output.
    pub lag_cycles: u64,
}

/// A stage under suspicion: its input is `lag_cycles` past its output.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Suspect {
    proc: usize,
    pid: u32,
    /// Its last output when the suspicion began.
    out_cycle: u64,
    /// Its voluntary context switches then (it sleeps once per input it
    /// takes, refused or not).
    switches: u64,
    /// Its time on a run queue then, waiting for a CPU (ns).
    waited_ns: u64,
    since_ns: u64,
}

/// What the scheduler says of a process (a stage is one thread).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Activity {
    /// `/proc/PID/status` `State:` letter.
    state: char,
    /// Voluntary context switches.
    switches: u64,
    /// Time spent runnable on a run queue, waiting for a CPU
    /// (`/proc/PID/schedstat`, ns).
    waited_ns: u64,
}

fn activity(pid: u32) -> Option<Activity> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let field = |key: &str| {
        text.lines()
            .find_map(|l| l.strip_prefix(key))
            .map(str::trim)
    };
    let sched = std::fs::read_to_string(format!("/proc/{pid}/schedstat")).ok()?;
    Some(Activity {
        state: field("State:")?.chars().next()?,
        switches: field("voluntary_ctxt_switches:")?.parse().ok()?,
        waited_ns: sched.split_whitespace().nth(1)?.parse().ok()?,
    })
}

/// The detector's subscriptions to the chain's services.
struct LagPorts {
    raw: Input<RawHw>,
    sense: Input<SenseSample>,
    est: Input<EstState>,
    torque: Input<TorqueCmd>,
    /// The standby chain's (nothing comes without it).
    sense_b: Input<SenseSample>,
    est_b: Input<EstState>,
    torque_b: Input<TorqueCmd>,
}

/// The detector's ports and sightings.
pub struct LagWatch {
    /// None when the detector is off: a subscriber costs every publish on
    /// the control path a little (each loan reclaims from every
    /// subscriber's connection, each send pushes to each).
    ports: Option<LagPorts>,
    /// One per service of the chain (the winch command's come from the
    /// supervisor's own port, [`LagWatch::observe_cmd`]).
    services: Vec<Sightings>,
    lag_cycles: u64,
    lag_ns: u64,
    suspects: Vec<Suspect>,
}

impl LagWatch {
    /// Subscribes `node` to the chain's services; `lag_cycles` 0: off.
    pub fn new(node: &IpcNode, lag_cycles: u32, lag_ms: u64) -> Result<Self, IpcError> {
        let ports = if lag_cycles == 0 {
            None
        } else {
            Some(LagPorts {
                raw: node.input_polled(HW_RAW, 16)?,
                sense: node.input_polled(SENSE_SAMPLE, 16)?,
                est: node.input_polled(EST_STATE, 16)?,
                torque: node.input_polled(CTRL_TORQUE, 16)?,
                sense_b: node.input_polled(B_SENSE_SAMPLE, 16)?,
                est_b: node.input_polled(B_EST_STATE, 16)?,
                torque_b: node.input_polled(B_CTRL_TORQUE, 16)?,
            })
        };
        Ok(LagWatch {
            ports,
            services: [
                HW_RAW,
                SENSE_SAMPLE,
                EST_STATE,
                CTRL_TORQUE,
                HW_WINCH_CMD,
                B_SENSE_SAMPLE,
                B_EST_STATE,
                B_CTRL_TORQUE,
                B_HW_WINCH_CMD,
            ]
            .into_iter()
            .map(Sightings::new)
            .collect(),
            lag_cycles: u64::from(lag_cycles),
            lag_ns: lag_ms * 1_000_000,
            suspects: Vec::new(),
        })
    }

    fn sightings(&mut self, service: &str) -> Option<&mut Sightings> {
        self.services.iter_mut().find(|s| s.service == service)
    }

    /// A winch command of `service` (either chain's) the supervisor
    /// drained from its own port.
    pub fn observe_cmd(&mut self, service: &str, h: &Header, now: u64) {
        if let Some(s) = self.sightings(service) {
            s.observe(h, now);
        }
    }

    /// Takes what the chain's services hold.
    pub fn drain(&mut self) {
        let Some(p) = &self.ports else {
            return;
        };
        let now = monotonic_ns();
        let services = &mut self.services;
        macro_rules! take {
            ($input:expr, $service:expr) => {
                let _ = $input.drain_each(|s| {
                    if let Some(seen) = services.iter_mut().find(|x| x.service == $service) {
                        seen.observe(s.header(), now);
                    }
                    true
                });
            };
        }
        take!(p.raw, HW_RAW);
        take!(p.sense, SENSE_SAMPLE);
        take!(p.est, EST_STATE);
        take!(p.torque, CTRL_TORQUE);
        take!(p.sense_b, B_SENSE_SAMPLE);
        take!(p.est_b, B_EST_STATE);
        take!(p.torque_b, B_CTRL_TORQUE);
    }

    /// The stage of `stack` (among those `watched`) that is hung now, if
    /// any (the first along the data path).
    pub fn hung(&mut self, stack: &Stack<'_>, watched: impl Fn(usize) -> bool) -> Option<Hung> {
        if self.lag_cycles == 0 {
            return None;
        }
        let now = monotonic_ns();
        let epoch_of = |name: &str| stack.index(name).map(|i| stack.procs[i].epoch);
        let mut found = None;
        let mut suspects = Vec::new();
        for spec in topology::PROCESSES.iter().filter(|s| s.role == Role::Stage) {
            let Some(i) = stack.index(spec.name) else {
                continue;
            };
            if !watched(i) || found.is_some() {
                continue;
            }
            let (Some(&input), Some(&output)) = (spec.inputs.first(), spec.outputs.first()) else {
                continue;
            };
            let Some(upstream) = topology::PROCESSES
                .iter()
                .find(|p| p.outputs.first() == Some(&input))
                .and_then(|p| epoch_of(p.name))
            else {
                continue;
            };
            let find = |svc: &str| self.services.iter().find(|s| s.service == svc);
            let (Some(ins), Some(outs)) = (find(input), find(output)) else {
                continue;
            };
            // 1. an output of the present instance, since the present
            // upstream's first input
            let Some((out, out_seen)) = outs.newest(stack.procs[i].epoch) else {
                continue;
            };
            let Some(upstream_since) = ins.of_epoch(upstream).map(|s| s.1).min() else {
                continue;
            };
            if out_seen < upstream_since {
                continue;
            }
            // 3. the input still comes
            let Some((_, newest_seen)) = ins.newest(upstream) else {
                continue;
            };
            if now.saturating_sub(newest_seen) >= self.lag_ns {
                continue;
            }
            // 2. N inputs unanswered, the N-th of them T old
            let unanswered = || ins.of_epoch(upstream).filter(|s| s.0 > out);
            let Some(nth) = unanswered()
                .filter(|s| s.0 >= out + self.lag_cycles)
                .min_by_key(|s| s.0)
            else {
                continue;
            };
            // 5. neither woken for an input (refused or not), nor waiting
            // for a CPU (starved by the higher priorities), nor in the
            // kernel for I/O, for T
            let pid = stack.procs[i].pid;
            let Some(act) = activity(pid) else {
                continue;
            };
            let fresh = Suspect {
                proc: i,
                pid,
                out_cycle: out,
                switches: act.switches,
                waited_ns: act.waited_ns,
                since_ns: now,
            };
            let same = |s: &&Suspect| s.proc == i && s.pid == pid && s.out_cycle == out;
            let sus = match self.suspects.iter().find(same) {
                Some(s)
                    if s.switches == act.switches
                        && act.state != 'D'
                        && act.waited_ns.saturating_sub(s.waited_ns)
                            < now.saturating_sub(s.since_ns) / 2 =>
                {
                    *s
                }
                _ => fresh,
            };
            suspects.push(sus);
            // 6. stopped (a signal or a debugger: it cannot answer) for T;
            // sleeping or running, which a host can make of a live stage
            // for a while, for 3 T
            let need_ns = match act.state {
                'T' | 't' => self.lag_ns,
                _ => SLEEPING_FACTOR * self.lag_ns,
            };
            let old_ns = now.saturating_sub(nth.1);
            if old_ns < need_ns || now - sus.since_ns < need_ns {
                continue;
            }
            // 4. at the clock's pace: the clock catching up after a stall
            // runs ahead of the stage (which it pre-empts) for a while
            let newest = unanswered().map(|s| s.0).max().unwrap_or(nth.0);
            if newest - nth.0 > old_ns / PERIOD_NS + CATCH_UP_SLACK {
                continue;
            }
            let first = unanswered().min_by_key(|s| s.0).unwrap_or(nth);
            found = Some(Hung {
                proc: i,
                since_ns: first.1,
                lag_cycles: newest - out,
            });
        }
        self.suspects = suspects;
        found
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn h(cycle: u64, epoch: u32, stamp_ns: u64) -> Header {
        Header {
            cycle,
            epoch,
            stamp_ns,
            origin_ns: stamp_ns,
            ..Header::default()
        }
    }

    #[test]
    fn sightings_keep_the_first_of_each_cycle_and_refuse_forged_stamps() {
        let now = 10_000_000_000;
        let mut s = Sightings::new(HW_RAW);
        s.observe(&h(5, 1, now), now);
        s.observe(&h(5, 1, now), now + 3_000_000);
        assert_eq!(s.newest(1), Some((5, now)));
        // another epoch is another publisher
        s.observe(&h(9, 2, now), now);
        assert_eq!(s.newest(1), Some((5, now)));
        assert_eq!(s.newest(2), Some((9, now)));
        // a second old, or from the future: not believed
        s.observe(&h(6, 1, now - 2_000_000_000), now);
        s.observe(&h(7, 1, now + 2_000_000_000), now);
        assert_eq!(s.newest(1), Some((5, now)));
        // the ring forgets the oldest
        for c in 100..100 + RING as u64 {
            s.observe(&h(c, 1, now), now);
        }
        assert_eq!(s.of_epoch(1).count() + s.of_epoch(2).count(), RING);
        assert!(s.of_epoch(1).all(|(c, _)| c >= 100));
    }
}
