//! The fault plan's side of the watchdog: the planned faults done when
//! their scenario time comes (SIGKILL, SIGSTOP and the SIGCONT after it,
//! the same for every stage at once, SIGKILL of the supervisor itself),
//! each remembered as an injection that the detector then attributes its
//! fault to.

use launch_config::faults::{FaultKind, PlannedFault};
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use runtime::clock::monotonic_ns;
use shared_types::topology::{self, Role};
use std::time::Duration;

use super::{Injection, Supervisor};
use crate::children::Stack;

impl Supervisor<'_> {
    /// Does the planned faults that are due (scenario time) and the
    /// SIGCONTs of the stops.
    pub(super) fn inject(&mut self, stack: &mut Stack<'_>) {
        let now = monotonic_ns();
        let conts = std::mem::take(&mut self.conts);
        for (at, name, pid) in conts {
            if now < at {
                self.conts.push((at, name, pid));
                continue;
            }
            if let Some(i) = stack.index(name) {
                let p = &mut stack.procs[i];
                if p.pid == pid && p.poll().is_none() {
                    p.signal(Signal::SIGCONT);
                    tracing::info!(
                        t = self.wall_s(now),
                        process = name,
                        "fault plan: SIGCONT (the stop was not detected as a hang)"
                    );
                }
            }
            // Resumed in time (or already handled): nothing to attribute any more.
            self.injections
                .retain(|j| !(j.process == name && j.pid == pid));
        }
        let Some(cycle) = self.cycle() else { return };
        while let Some(f) = self.plan.get(self.next_planned).cloned() {
            if (cycle as f64) < (f.at_s * 1000.0).round() {
                break;
            }
            self.next_planned += 1;
            let t = self.wall_s(now);
            match (f.kind, f.process) {
                (FaultKind::KillSupervisor, _) => {
                    tracing::info!(t, cycle, "fault plan: {}: SIGKILL to myself", f.text);
                    eprintln!(
                        "stillwater: fault plan: {}: the supervisor kills itself",
                        f.text
                    );
                    let _ = kill(Pid::from_raw(std::process::id() as i32), Signal::SIGKILL);
                    std::thread::sleep(Duration::from_secs(1));
                }
                (FaultKind::Stall, _) => {
                    // Every process of the control path, back to back, the
                    // hardware's first (it feeds the rest): the chain stalls
                    // as one, as on a host that runs none of it. On SIGCONT
                    // the hardware's clock catches up cycle by cycle (the
                    // plant integrated over the stall, the drives timing out
                    // on its clock as real drives would).
                    let stages = topology::PROCESSES
                        .iter()
                        .filter(|s| s.role != Role::Observer)
                        .map(|s| s.name);
                    for name in stages {
                        self.signal_planned(stack, name, Signal::SIGSTOP, &f, now, cycle);
                    }
                }
                (FaultKind::Stop, Some(name)) => {
                    self.signal_planned(stack, name, Signal::SIGSTOP, &f, now, cycle)
                }
                (FaultKind::Kill, Some(name)) => {
                    self.signal_planned(stack, name, Signal::SIGKILL, &f, now, cycle)
                }
                (_, None) => {}
            }
        }
    }

    /// Sends the planned fault `f`'s `sig` to `name`, remembers the
    /// injection, and plans the SIGCONT of a SIGSTOP.
    fn signal_planned(
        &mut self,
        stack: &mut Stack<'_>,
        name: &'static str,
        sig: Signal,
        f: &PlannedFault,
        now: u64,
        cycle: u64,
    ) {
        let t = self.wall_s(now);
        let Some(i) = stack.index(name) else { return };
        let p = &mut stack.procs[i];
        if p.poll().is_some() {
            tracing::warn!(t, "fault plan: {}: {name} is not running", f.text);
            return;
        }
        p.signal(sig);
        tracing::info!(
            t,
            cycle,
            pid = p.pid,
            process = name,
            "fault plan: {}: {sig}",
            f.text
        );
        self.injections.push(Injection {
            process: name,
            pid: p.pid,
            t_ns: now,
            cycle: Some(cycle),
            text: f.text.clone(),
        });
        if sig == Signal::SIGSTOP {
            self.conts.push((now + f.for_ms * 1_000_000, name, p.pid));
        }
    }
}
