//! The fault plan's side of the watchdog: the planned faults done when
//! their scenario time comes (SIGKILL, SIGSTOP and the SIGCONT after it,
//! SIGKILL of the supervisor itself), each remembered as an injection that
//! the detector then attributes its fault to.

use launch_config::faults::FaultKind;
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use runtime::clock::monotonic_ns;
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
                (kind, Some(name)) => {
                    let Some(i) = stack.index(name) else { continue };
                    let p = &mut stack.procs[i];
                    if p.poll().is_some() {
                        tracing::warn!(t, "fault plan: {}: {name} is not running", f.text);
                        continue;
                    }
                    let sig = if kind == FaultKind::Stop {
                        Signal::SIGSTOP
                    } else {
                        Signal::SIGKILL
                    };
                    p.signal(sig);
                    tracing::info!(t, cycle, pid = p.pid, "fault plan: {}: {sig}", f.text);
                    self.injections.push(Injection {
                        process: name,
                        pid: p.pid,
                        t_ns: now,
                        cycle: Some(cycle),
                        text: f.text.clone(),
                    });
                    if kind == FaultKind::Stop {
                        self.conts.push((now + f.for_ms * 1_000_000, name, p.pid));
                    }
                }
                (_, None) => {}
            }
        }
    }
}
