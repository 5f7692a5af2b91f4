//! The watchdog of a run: the supervisor's own polled ports (heartbeats on
//! `diag/stats`, the hardware's snapshots on `hw/state`, the winch commands
//! for the outage figures), death and hang detection, bounded restarts with
//! back-off and a budget (the hardware resumed from its last snapshot), the
//! fault plan's injections, and the fault records.

use std::os::unix::process::ExitStatusExt;
use std::process::ExitStatus;
use std::time::Duration;

use launch_config::faults::PlannedFault;
use launch_config::SupervisorConfig;
use launch_report::faults::FaultRecord;
use nix::sys::signal::Signal;
use runtime::clock::monotonic_ns;
use runtime::ipc::{remove_dead_nodes, Input, IpcError, IpcNode};
use shared_types::services::{B_HW_WINCH_CMD, DIAG_STATS, HW_STATE, HW_WINCH_CMD, OP_STATUS};
use shared_types::topology;
use shared_types::{OpStatus, PlantSnapshot, Stats, WinchCmd, FLAG_LAST_CYCLE};

use crate::children::{describe, Stack, Stop};
use crate::{HW_EXTRA_TIMEOUT, READY_TIMEOUT, WATCH_POLL};

mod lag;
mod outage;
mod plan;
/// A (re)started process that has published no heartbeat at all this long
/// after its `.ready` counts as hung (sim-hardware publishes none while it
/// waits for the chain to connect).
const FIRST_HEARTBEAT_GRACE_NS: u64 = 2_000_000_000;

/// The supervisor's own iceoryx2 ports: the heartbeats, the plant's state,
/// the winch commands (for the outage figures) and the chain's services
/// (for the hang detection by output lag, [`lag`]).
pub struct Ipc {
    stats: Input<Stats>,
    state: Input<PlantSnapshot>,
    cmds: Input<WinchCmd>,
    /// The standby's commands (nothing comes without it).
    cmds_b: Input<WinchCmd>,
    status: Input<OpStatus>,
    lag: lag::LagWatch,
    // Dropped last: the ports above belong to it.
    _node: IpcNode,
}

impl Ipc {
    /// Opens the supervisor's node and its polled inputs; `cfg` says how
    /// a stage's output lag makes a hang.
    pub fn new(prefix: &str, cfg: &SupervisorConfig) -> Result<Self, IpcError> {
        let node = IpcNode::new("supervisor", Some(prefix))?;
        Ok(Ipc {
            stats: node.input_polled(DIAG_STATS, 64)?,
            state: node.input_polled(HW_STATE, 16)?,
            cmds: node.input_polled(HW_WINCH_CMD, 256)?,
            cmds_b: node.input_polled(B_HW_WINCH_CMD, 256)?,
            status: node.input_polled(OP_STATUS, 16)?,
            lag: lag::LagWatch::new(&node, cfg.lag_cycles, cfg.lag_ms)?,
            _node: node,
        })
    }
}

/// Where a supervised process is in its life.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Phase {
    /// Ready and watched.
    Running,
    /// Dead; restarted at `until_ns`.
    Backoff { until_ns: u64, fault: usize },
    /// Restarted; waiting for its `.ready`.
    Starting { since_ns: u64, fault: usize },
}

/// The supervision state of one process.
#[derive(Debug)]
pub struct Watch {
    /// Where it is in its life.
    pub phase: Phase,
    /// Restarts so far.
    pub restarts: u32,
    /// Restarts within the present budget window (`supervisor.restart_window_s`).
    pub recent: u32,
    /// When the present budget window began (ns).
    pub window_start_ns: u64,
    /// (heartbeat, when it last progressed) of the present instance.
    pub heartbeat: Option<(u64, u64)>,
    /// When the present instance started running (ns).
    pub running_since_ns: u64,
    /// Its last heartbeat said the scenario is done ([`FLAG_LAST_CYCLE`]:
    /// sim-hardware after its last cycle): the exit that follows is watched
    /// for death only, however long its histograms and teardown take.
    pub finished: bool,
}

impl Watch {
    /// A fault at `now`: whether a restart is within the budget of
    /// `budget` restarts per `window_ns` (then it is counted). The budget is
    /// per window: a run until stopped lives through any number of rare
    /// faults, and stops on a process that keeps failing.
    pub fn count_restart(&mut self, now: u64, window_ns: u64, budget: u32) -> bool {
        if now.saturating_sub(self.window_start_ns) > window_ns {
            self.recent = 0;
            self.window_start_ns = now;
        }
        if self.recent >= budget {
            return false;
        }
        self.restarts += 1;
        self.recent += 1;
        true
    }
}

/// A planned fault done to a process, waiting to be seen by the detector.
#[derive(Debug, Clone)]
struct Injection {
    process: &'static str,
    pid: u32,
    t_ns: u64,
    cycle: Option<u64>,
    text: String,
}

/// A process found hung.
#[derive(Debug, Clone, Copy)]
struct Hang {
    /// The hang's onset as the detector saw it (ns).
    since_ns: u64,
    /// When the detector decided (ns).
    detected_ns: u64,
    /// Which: "output lag" or "heartbeat".
    by: &'static str,
}

/// How the supervision loop ended.
pub enum Ended {
    /// sim-hardware finished the scenario.
    Finished,
    /// Stopped early.
    Stopped(Stop),
}

pub struct Supervisor<'c> {
    cfg: &'c SupervisorConfig,
    duration_s: Option<f64>,
    /// Its ports (none: no hang detection, no resume).
    pub ipc: Option<Ipc>,
    /// One per child, in start order.
    pub watch: Vec<Watch>,
    plan: Vec<PlannedFault>,
    next_planned: usize,
    injections: Vec<Injection>,
    conts: Vec<(u64, &'static str, u32)>,
    /// The faults seen so far.
    pub faults: Vec<FaultRecord>,
    fault_t_ns: Vec<u64>,
    outages: outage::Outages,
    snapshot: Option<PlantSnapshot>,
    /// The controller's last `op/status` (its present epoch): what a
    /// restarted controller resumes.
    pointing: Option<OpStatus>,
    /// `intervals.jsonl` (none: not written).
    pub intervals: Option<crate::intervals::Intervals>,
    /// When supervision started (ns).
    pub t0_ns: u64,
    hw_down_ns: u64,
}

fn ms(ns: u64) -> f64 {
    ns as f64 / 1e6
}

/// Whether a child's exit with `st` is part of a stop of the whole stack:
/// the supervisor's own SIGTERM/SIGINT came, or comes within 100 ms of a
/// child's clean exit or death by SIGTERM/SIGINT (a signal to the whole
/// process group reaches the children one by one, the supervisor among
/// them).
fn stop_signalled(st: ExitStatus) -> bool {
    if runtime::shutdown::shutdown_requested() {
        return true;
    }
    let by_stop_signal = st.code() == Some(0)
        || st.signal() == Some(Signal::SIGTERM as i32)
        || st.signal() == Some(Signal::SIGINT as i32);
    if !by_stop_signal {
        return false;
    }
    let until = monotonic_ns() + 100_000_000;
    while monotonic_ns() < until {
        if runtime::shutdown::shutdown_requested() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    false
}

/// True for the processes the drives depend on (an observer such as the
/// recorder is restarted without an outage).
fn is_on_control_path(name: &str) -> bool {
    topology::process(name).is_some_and(|p| p.on_control_path())
}

impl<'c> Supervisor<'c> {
    /// A supervisor of a run of `duration_s` (`None`: until stopped) with
    /// its fault `plan`.
    pub fn new(
        cfg: &'c SupervisorConfig,
        duration_s: Option<f64>,
        ipc: Option<Ipc>,
        plan: Vec<PlannedFault>,
    ) -> Self {
        Supervisor {
            cfg,
            duration_s,
            ipc,
            watch: Vec::new(),
            plan,
            next_planned: 0,
            injections: Vec::new(),
            conts: Vec::new(),
            faults: Vec::new(),
            fault_t_ns: Vec::new(),
            outages: outage::Outages::default(),
            snapshot: None,
            pointing: None,
            intervals: None,
            t0_ns: monotonic_ns(),
            hw_down_ns: 0,
        }
    }

    /// Starts watching every started process, from now.
    pub fn watch_all(&mut self, stack: &Stack<'_>) {
        let now = monotonic_ns();
        self.watch = stack
            .procs
            .iter()
            .map(|_| Watch {
                phase: Phase::Running,
                restarts: 0,
                recent: 0,
                window_start_ns: now,
                heartbeat: None,
                running_since_ns: now,
                finished: false,
            })
            .collect();
        self.t0_ns = now;
    }

    /// The restarts of process `name`.
    pub fn restarts_of(&self, stack: &Stack<'_>, name: &str) -> u32 {
        stack
            .index(name)
            .and_then(|i| self.watch.get(i))
            .map_or(0, |w| w.restarts)
    }

    fn wall_s(&self, t_ns: u64) -> f64 {
        t_ns.saturating_sub(self.t0_ns) as f64 / 1e9
    }

    fn cycle(&self) -> Option<u64> {
        self.snapshot.map(|s| s.header.cycle)
    }

    /// Takes everything the supervisor's inputs hold.
    pub fn drain(&mut self, stack: &Stack<'_>) {
        let Some(ipc) = &mut self.ipc else { return };
        ipc.lag.drain();
        let now = monotonic_ns();
        let mut stats: Vec<Stats> = Vec::new();
        let _ = ipc.stats.drain_each(|s| {
            stats.push(s);
            true
        });
        for s in stats {
            let Some(spec) = topology::by_code(s.process) else {
                continue;
            };
            let Some(i) = stack.index(spec.name) else {
                continue;
            };
            let w = &mut self.watch[i];
            if stack.procs[i].pid != s.pid || w.phase != Phase::Running {
                continue;
            }
            if let Some(iv) = self.intervals.as_mut() {
                iv.observe(&s);
            }
            match w.heartbeat {
                Some((hb, _)) if s.heartbeat <= hb => {}
                _ => w.heartbeat = Some((s.heartbeat, now)),
            }
            w.finished |= s.header.flags & FLAG_LAST_CYCLE != 0;
        }
        // The plant snapshot to resume from: only sim-hardware's own (its
        // present epoch), and only numbers.
        let hw_epoch = stack
            .index(topology::hardware().name)
            .map(|i| stack.procs[i].epoch);
        let ours = |s: &PlantSnapshot| Some(s.header.epoch) == hw_epoch && s.is_finite();
        while let Ok(Some(s)) = ipc.state.drain_valid(ours) {
            self.snapshot = Some(s);
        }
        let ctl_epoch = stack
            .index(topology::CONTROLLER)
            .map(|i| stack.procs[i].epoch);
        let theirs = |s: &OpStatus| Some(s.header.epoch) == ctl_epoch;
        while let Ok(Some(s)) = ipc.status.drain_valid(theirs) {
            self.pointing = Some(s);
        }
        // Either chain's command reaches the drives: an outage is a gap in
        // both.
        let mut heads: Vec<shared_types::Header> = Vec::new();
        for (service, input) in [(HW_WINCH_CMD, &ipc.cmds), (B_HW_WINCH_CMD, &ipc.cmds_b)] {
            let _ = input.drain_each(|c| {
                ipc.lag.observe_cmd(service, &c.header, now);
                heads.push(c.header);
                true
            });
        }
        heads.sort_by_key(|h| h.stamp_ns);
        for h in &heads {
            self.outages.command(h.stamp_ns, &mut self.faults);
        }
    }

    /// Records the fault of process `i` (exited with `st`; `hung`: found
    /// hung, [`Hang`]), and schedules its restart, or stops the run when its
    /// budget is spent.
    fn on_fault(
        &mut self,
        stack: &mut Stack<'_>,
        i: usize,
        st: ExitStatus,
        hung: Option<Hang>,
    ) -> Result<(), Stop> {
        // A hang is detected when it is decided, before the kill and reap.
        let now = hung.map_or_else(monotonic_ns, |h| h.detected_ns);
        let p = &stack.procs[i];
        let name = p.name;
        let (inj, t_fault, cycle) = self.when(name, p.pid, hung.map(|h| h.since_ns), now);
        let kind = if hung.is_some() {
            "hung"
        } else if st.signal() == Some(Signal::SIGKILL as i32) {
            "killed"
        } else {
            "died"
        };
        let wall_s = self.wall_s(t_fault);
        let w = &mut self.watch[i];
        let window_ns = (self.cfg.restart_window_s * 1e9) as u64;
        let budget_spent = !w.count_restart(now, window_ns, self.cfg.restart_budget);
        let rec = FaultRecord {
            time_s: cycle.map_or(0.0, |c| c as f64 / 1000.0),
            wall_s,
            process: name.to_string(),
            kind: kind.to_string(),
            injected: inj.map(|j| j.text),
            exit: describe(st),
            detected_after_ms: ms(now - t_fault),
            detected_by: hung.map_or("exit", |h| h.by).to_string(),
            restart: w.restarts,
            ..FaultRecord::default()
        };
        tracing::info!(
            t = self.wall_s(now),
            scenario_s = rec.time_s,
            process = name,
            kind,
            exit = %rec.exit,
            detected_after_ms = rec.detected_after_ms,
            "fault detected"
        );
        self.faults.push(rec);
        self.fault_t_ns.push(t_fault);
        let fault = self.faults.len() - 1;
        self.outages.open(fault, t_fault);
        if budget_spent {
            let msg = format!(
                "{name} failed again ({kind}, {}) after {} restart(s) within {} s: its restart \
                 budget (supervisor.restart_budget = {} per supervisor.restart_window_s) is \
                 spent; stopping the stack (the winches brake by themselves)",
                describe(st),
                self.watch[i].recent,
                self.cfg.restart_window_s,
                self.cfg.restart_budget
            );
            tracing::error!(t = self.wall_s(now), "{msg}");
            return Err(Stop::Failed(msg));
        }
        self.schedule_restart(i, fault, name, now);
        Ok(())
    }

    /// The planned injection that caused a fault of `name` (pid `pid`), if
    /// any, the fault's time (the injection's, else the hang's onset, else
    /// now) and its scenario cycle.
    fn when(
        &mut self,
        name: &str,
        pid: u32,
        hung: Option<u64>,
        now: u64,
    ) -> (Option<Injection>, u64, Option<u64>) {
        let inj = self
            .injections
            .iter()
            .position(|j| j.process == name && j.pid == pid)
            .map(|k| self.injections.remove(k));
        let t_fault = inj
            .as_ref()
            .map(|j| j.t_ns)
            .or(hung)
            .unwrap_or(now)
            .min(now);
        let cycle = inj.as_ref().and_then(|j| j.cycle).or_else(|| {
            // The clock went on since the fault unless sim-hardware is the one.
            self.cycle().map(|c| {
                if name == topology::hardware().name {
                    c
                } else {
                    c.saturating_sub((now - t_fault) / 1_000_000)
                }
            })
        });
        (inj, t_fault, cycle)
    }

    /// Restart `i` after an exponential back-off.
    fn schedule_restart(&mut self, i: usize, fault: usize, name: &str, now: u64) {
        let n = self.watch[i].recent.max(1);
        let backoff_ms = self
            .cfg
            .backoff_initial_ms
            .saturating_mul(1u64 << (n - 1).min(30))
            .min(self.cfg.backoff_max_ms);
        self.watch[i].phase = Phase::Backoff {
            until_ns: now + backoff_ms * 1_000_000,
            fault,
        };
        tracing::info!(
            t = self.wall_s(now),
            process = name,
            restart = n,
            backoff_ms,
            "restart scheduled"
        );
    }

    /// Cleans the dead node and starts process `i` again.
    fn restart(&mut self, stack: &mut Stack<'_>, i: usize, fault: usize) -> Result<(), Stop> {
        let name = stack.procs[i].name;
        match remove_dead_nodes(&stack.prefix, Some(name)) {
            Ok(n) => tracing::debug!(process = name, dead_nodes = n, "cleaned"),
            Err(e) => tracing::warn!(process = name, "cleaning its dead node: {e}"),
        }
        let _ = std::fs::remove_file(stack.dir.join(format!("{name}.ready")));
        let mut resume = None;
        if name == topology::hardware().name {
            // The newest state it published.
            self.drain(stack);
            let Some(snap) = self.snapshot else {
                return Err(Stop::Failed(
                    "sim-hardware died before it published its state: cannot resume it".into(),
                ));
            };
            let file = stack.dir.join("sim-hardware.resume.json");
            let text = serde_json::to_string_pretty(&snap).unwrap_or_default() + "\n";
            std::fs::write(&file, text)
                .map_err(|e| Stop::Failed(format!("cannot write {}: {e}", file.display())))?;
            resume = Some(file);
        }
        if topology::process(name).is_some_and(|p| p.program == topology::CONTROLLER) {
            // The operator's pointing in force when it died (the primary's
            // status: both chains' controllers follow the same commands).
            self.drain(stack);
            if let Some(r) = self
                .pointing
                .as_ref()
                .and_then(controller::PointingResume::from_status)
            {
                let file = stack.dir.join(format!("{name}.resume.json"));
                let text = serde_json::to_string_pretty(&r).unwrap_or_default() + "\n";
                std::fs::write(&file, text)
                    .map_err(|e| Stop::Failed(format!("cannot write {}: {e}", file.display())))?;
                resume = Some(file);
            }
        }
        let p = stack.start(name, resume.as_deref(), true)?;
        let now = monotonic_ns();
        tracing::info!(
            t = self.wall_s(now),
            process = name,
            pid = p.pid,
            epoch = p.epoch,
            resume_after_cycle = resume.as_ref().and(self.cycle()),
            "restarted"
        );
        stack.procs[i] = p;
        stack.write_supervisor_json();
        self.watch[i].phase = Phase::Starting {
            since_ns: now,
            fault,
        };
        Ok(())
    }

    /// SIGKILLs process `i`, found hung, reaps it and records the fault.
    fn kill_hung(&mut self, stack: &mut Stack<'_>, i: usize, hang: Hang) -> Result<(), Stop> {
        let p = &mut stack.procs[i];
        p.signal(Signal::SIGKILL);
        p.stopped = "SIGKILL (hung)";
        let st = p
            .reap()
            .map_err(|e| Stop::Failed(format!("cannot reap {}: {e}", p.name)))?;
        self.on_fault(stack, i, st, Some(hang))
    }

    /// One pass over every process: deaths, hangs, back-offs, start-ups.
    /// `Ok(true)`: sim-hardware finished the scenario.
    fn check(&mut self, stack: &mut Stack<'_>) -> Result<bool, Stop> {
        let hang_ns = self.cfg.hang_timeout_ms * 1_000_000;
        let watch = &self.watch;
        let lagging = self
            .ipc
            .as_mut()
            .and_then(|ipc| ipc.lag.hung(stack, |i| watch[i].phase == Phase::Running));
        for i in 0..stack.procs.len() {
            let now = monotonic_ns();
            match self.watch[i].phase {
                Phase::Running => {
                    if let Some(st) = stack.procs[i].poll() {
                        if stop_signalled(st) {
                            // SIGTERM to the whole group (systemd's default
                            // KillMode): the stop, not a fault.
                            return Err(Stop::Interrupted);
                        }
                        let p = &stack.procs[i];
                        if p.name == topology::hardware().name && st.code() == Some(0) {
                            return Ok(true);
                        }
                        tracing::warn!(
                            "{} exited during the run ({}): see {}",
                            p.name,
                            describe(st),
                            p.log.display()
                        );
                        self.on_fault(stack, i, st, None)?;
                        continue;
                    }
                    if !is_on_control_path(stack.procs[i].name) {
                        continue; // no diag/stats: death detection only
                    }
                    if self.watch[i].finished {
                        continue; // the scenario is done: it is exiting
                    }
                    if let Some(h) = lagging.filter(|h| h.proc == i) {
                        tracing::warn!(
                            "{} hung: its input is {} cycles ahead of its output, the first \
                             unanswered one {:.1} ms old: SIGKILL",
                            stack.procs[i].name,
                            h.lag_cycles,
                            ms(now.saturating_sub(h.since_ns))
                        );
                        let hang = Hang {
                            since_ns: h.since_ns,
                            detected_ns: now,
                            by: "output lag",
                        };
                        self.kill_hung(stack, i, hang)?;
                        continue;
                    }
                    let w = &self.watch[i];
                    let (since, limit) = match w.heartbeat {
                        Some((_, t)) => (t, hang_ns),
                        None => (w.running_since_ns, hang_ns.max(FIRST_HEARTBEAT_GRACE_NS)),
                    };
                    if now.saturating_sub(since) > limit {
                        tracing::warn!(
                            "{} hung: no heartbeat for {:.0} ms: SIGKILL",
                            stack.procs[i].name,
                            ms(now - since)
                        );
                        let hang = Hang {
                            since_ns: since,
                            detected_ns: now,
                            by: "heartbeat",
                        };
                        self.kill_hung(stack, i, hang)?;
                    }
                }
                Phase::Backoff { until_ns, fault } => {
                    if now >= until_ns {
                        self.restart(stack, i, fault)?;
                    }
                }
                Phase::Starting { since_ns, fault } => {
                    let p = &mut stack.procs[i];
                    if let Some(st) = p.poll() {
                        tracing::warn!("{} exited while starting ({})", p.name, describe(st));
                        self.on_fault(stack, i, st, None)?;
                        continue;
                    }
                    let ready =
                        std::fs::read_to_string(stack.dir.join(format!("{}.ready", p.name)))
                            .ok()
                            .and_then(|t| t.trim().parse::<u32>().ok());
                    if ready == Some(p.pid) {
                        let t_fault = self.fault_t_ns[fault];
                        self.faults[fault].restarted_after_ms = Some(ms(now - t_fault));
                        tracing::info!(
                            t = self.wall_s(now),
                            process = p.name,
                            restarted_after_ms = ms(now - t_fault),
                            "ready again"
                        );
                        let w = &mut self.watch[i];
                        w.phase = Phase::Running;
                        w.heartbeat = None;
                        w.running_since_ns = now;
                        w.finished = false;
                    } else if now - since_ns > READY_TIMEOUT.as_nanos() as u64 {
                        tracing::warn!("{} did not get ready again: SIGKILL", p.name);
                        p.signal(Signal::SIGKILL);
                        let st = p
                            .reap()
                            .map_err(|e| Stop::Failed(format!("cannot reap {}: {e}", p.name)))?;
                        self.on_fault(stack, i, st, None)?;
                    }
                }
            }
        }
        Ok(false)
    }

    /// Watches the stack until the hardware ends the scenario, the run
    /// fails or the supervisor is interrupted (a run until stopped, whose
    /// `duration_s` is `None`, ends only so).
    pub fn run(&mut self, stack: &mut Stack<'_>) -> Ended {
        let base = self
            .duration_s
            .map(|d| Duration::from_secs_f64(d) + HW_EXTRA_TIMEOUT);
        let mut last = monotonic_ns();
        loop {
            if runtime::shutdown::shutdown_requested() {
                return Ended::Stopped(Stop::Interrupted);
            }
            self.drain(stack);
            if let Some(iv) = self.intervals.as_mut() {
                iv.tick(monotonic_ns());
            }
            self.inject(stack);
            match self.check(stack) {
                Ok(true) => return Ended::Finished,
                Ok(false) => {}
                Err(s) => return Ended::Stopped(s),
            }
            if runtime::shutdown::shutdown_requested() {
                return Ended::Stopped(Stop::Interrupted);
            }
            let now = monotonic_ns();
            if let Some(hw) = stack.index(topology::hardware().name) {
                if self.watch[hw].phase != Phase::Running {
                    self.hw_down_ns += now - last;
                }
            }
            last = now;
            let Some(base) = base else {
                std::thread::sleep(WATCH_POLL);
                continue;
            };
            let limit = base.as_nanos() as u64 + self.hw_down_ns;
            if now - self.t0_ns > limit {
                return Ended::Stopped(Stop::Failed(format!(
                    "sim-hardware did not finish within {:?}: see {}",
                    Duration::from_nanos(limit),
                    stack.dir.join("sim-hardware.log").display()
                )));
            }
            std::thread::sleep(WATCH_POLL);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_restart_budget_is_per_window() {
        let mut w = Watch {
            phase: Phase::Running,
            restarts: 0,
            recent: 0,
            window_start_ns: 0,
            heartbeat: None,
            running_since_ns: 0,
            finished: false,
        };
        let s = 1_000_000_000u64;
        // two allowed per 10 s: the third within the window is refused
        assert!(w.count_restart(s, 10 * s, 2));
        assert!(w.count_restart(2 * s, 10 * s, 2));
        assert!(!w.count_restart(3 * s, 10 * s, 2));
        // a window later the budget is back, the total goes on
        assert!(w.count_restart(12 * s, 10 * s, 2));
        assert_eq!((w.restarts, w.recent), (3, 1));
    }
}
