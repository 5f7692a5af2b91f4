//! The monitor's IPC: a node of its own on the run's prefix with four
//! polled subscribers (no listener, so no publisher ever spends a
//! notification on it) on `diag/stats`, `op/status`, `ctrl/torque` and
//! `hw/state`, drained once per refresh into a [`History`].
//!
//! The monitor holds the run's shared memory only while the stack runs: it
//! subscribes while the supervisor is alive and sim-hardware is alive (or
//! not started yet), and lets go as soon as sim-hardware (or every child)
//! is not alive (a restart, or the end of the run) or the supervisor is
//! gone. At the end of
//! a run the supervisor removes the prefix's resources only when no node of
//! it is alive; sim-hardware ends the run first, and the drain grace that
//! follows is the monitor's time to drop its node.
//!
//! The operator's last answer also comes from the run's `operator.jsonl`
//! (its last line), so a command answered before the monitor subscribed
//! is shown too.
//!
//! Only the present instances' samples are taken: `diag/stats` by the pid
//! in the sample, the others by the publisher's epoch in
//! `supervisor.json` (the controller's for `ctrl/torque` and `op/status`,
//! sim-hardware's for `hw/state`), so a foreign publisher on a service does
//! not reach the screen.

use std::path::{Path, PathBuf};

use runtime::ipc::{Input, IpcError, IpcNode};
use shared_types::services::{CTRL_TORQUE, DIAG_STATS, HW_STATE, OP_STATUS};
use shared_types::topology;
use shared_types::{OpStatus, PlantSnapshot, Stats, TorqueCmd};

use crate::history::{History, Windows};
use crate::run::{read_run, RunInfo};
use crate::snapshot::{Link, Snapshot};

/// The iceoryx2 node name of the monitor.
pub const NODE_NAME: &str = "monitor";
/// Buffer of `diag/stats`: five processes at 10 Hz between two drains.
const STATS_BUFFER: usize = 64;
/// Buffer of `op/status`: its 10 Hz status and every command's answer.
const STATUS_BUFFER: usize = 32;
/// Buffer of the 1 kHz services: only the newest sample is wanted.
const NEWEST_BUFFER: usize = 2;
/// How much of the end of `operator.jsonl` is read for its last line.
const JOURNAL_TAIL: u64 = 4096;
/// Time between two attempts to subscribe after one failed.
const RETRY_NS: u64 = 1_000_000_000;

/// The monitor's ports.
struct Ports {
    stats: Input<Stats>,
    status: Input<OpStatus>,
    torque: Input<TorqueCmd>,
    state: Input<PlantSnapshot>,
    // Dropped last: the ports above belong to it.
    _node: IpcNode,
}

impl Ports {
    fn open(prefix: &str) -> Result<Self, IpcError> {
        let node = IpcNode::new(NODE_NAME, Some(prefix))?;
        Ok(Ports {
            stats: node.input_polled(DIAG_STATS, STATS_BUFFER)?,
            status: node.input_polled(OP_STATUS, STATUS_BUFFER)?,
            torque: node.input_polled(CTRL_TORQUE, NEWEST_BUFFER)?,
            state: node.input_polled(HW_STATE, NEWEST_BUFFER)?,
            _node: node,
        })
    }
}

/// Watches one run.
pub struct Collector {
    dir: PathBuf,
    run: RunInfo,
    history: History,
    ports: Option<Ports>,
    link: Link,
    error: Option<String>,
    last_attempt_ns: Option<u64>,
    /// The length of `operator.jsonl` when its last line was last read.
    journal_len: u64,
}

impl Collector {
    /// Watches the run in `dir` from `now_ns`. `Err`: no stack runs there
    /// (what to tell the user).
    pub fn open(dir: &Path, now_ns: u64) -> Result<Self, String> {
        let mut run = read_run(dir)?;
        run.check_liveness();
        if !run.supervisor_alive {
            return Err(format!(
                "no stack is running in {}: its supervisor (pid {}) is gone",
                dir.display(),
                run.supervisor_pid
            ));
        }
        Ok(Collector {
            dir: dir.to_path_buf(),
            run,
            history: History::new(now_ns),
            ports: None,
            link: Link::Starting,
            error: None,
            last_attempt_ns: None,
            journal_len: 0,
        })
    }

    /// The run as last read.
    pub fn run(&self) -> &RunInfo {
        &self.run
    }

    /// The monitor's link now.
    pub fn link(&self) -> Link {
        self.link
    }

    /// Why subscribing failed, if it did.
    pub fn error(&self) -> Option<&str> {
        self.error.as_deref()
    }

    /// True once any `diag/stats` sample arrived.
    pub fn has_stats(&self) -> bool {
        self.history.has_stats()
    }

    /// Re-reads `supervisor.json` (a restart changes a pid and an epoch;
    /// an unreadable file keeps what was known), looks at every pid and
    /// subscribes or lets go accordingly. Cheap: for every pass of the
    /// loop, so that the monitor lets go within a pass of sim-hardware's
    /// end.
    pub fn check(&mut self, now_ns: u64) {
        if let Ok(run) = read_run(&self.dir) {
            if run.supervisor_pid == self.run.supervisor_pid && run.prefix == self.run.prefix {
                self.run = run;
            }
        }
        self.run.check_liveness();
        self.history.note_run(&self.run, now_ns);
        let hw = self.run.child(topology::hardware().name);
        let any_alive = self.run.children.values().any(|c| c.alive);
        let wanted = if !self.run.supervisor_alive {
            Link::Ended
        } else if hw.is_some_and(|c| !c.alive) || (!self.run.children.is_empty() && !any_alive) {
            Link::Down
        } else if hw.is_none() {
            Link::Starting
        } else {
            Link::Connected
        };
        let may_subscribe = matches!(wanted, Link::Connected | Link::Starting);
        if !may_subscribe {
            self.ports = None;
            self.link = wanted;
            return;
        }
        if self.ports.is_none() {
            let due = self
                .last_attempt_ns
                .is_none_or(|t| now_ns.saturating_sub(t) >= RETRY_NS);
            if due {
                self.last_attempt_ns = Some(now_ns);
                // iceoryx2 cleans dead nodes of the prefix when a node is
                // created, and its cleanup may panic on a torn resource
                // (cf. iceoryx2 #1880): a failure to retry, not a crash.
                let prefix = self.run.prefix.as_str();
                let opened =
                    std::panic::catch_unwind(|| Ports::open(prefix)).unwrap_or_else(|_| {
                        Err(IpcError::Node {
                            node: NODE_NAME.to_string(),
                            reason: "iceoryx2 panicked while creating the node".into(),
                        })
                    });
                match opened {
                    Ok(p) => {
                        self.ports = Some(p);
                        self.error = None;
                        // Only failures are rate-limited.
                        self.last_attempt_ns = None;
                    }
                    Err(e) => self.error = Some(e.to_string()),
                }
            }
        }
        self.link = if self.ports.is_some() {
            wanted
        } else {
            Link::Failed
        };
    }

    /// Takes everything the ports hold (the newest of each, every stats
    /// sample and every answer), received at `now_ns`.
    pub fn drain(&mut self, now_ns: u64) {
        self.read_journal();
        let Some(p) = &self.ports else { return };
        let (history, run) = (&mut self.history, &self.run);
        let _ = p.stats.drain_each(|s| history.take_stats(&s, run, now_ns));
        let epoch = |name: &str| run.child(name).map(|c| c.epoch);
        let ctrl = epoch(topology::CONTROLLER);
        let hw = epoch(topology::hardware().name);
        if let Ok(Some(t)) = p.torque.drain_valid(|t| Some(t.header.epoch) == ctrl) {
            history.take_torque(t, now_ns);
        }
        if let Ok(Some(s)) = p.state.drain_valid(|s| Some(s.header.epoch) == hw) {
            history.take_plant(s, now_ns);
        }
        let _ = p.status.drain_each(|s| {
            let ours = Some(s.header.epoch) == ctrl;
            if ours {
                history.take_status(s, now_ns);
            }
            ours
        });
    }

    /// The last line of `DIR/operator.jsonl` (the recorder's record of
    /// every answered command) into the history, when the file grew.
    fn read_journal(&mut self) {
        use std::io::{Read, Seek, SeekFrom};
        let path = self.dir.join("operator.jsonl");
        let Ok(mut f) = std::fs::File::open(&path) else {
            return;
        };
        let len = f.metadata().map_or(0, |m| m.len());
        if len == self.journal_len {
            return;
        }
        self.journal_len = len;
        // Its tail: a line is a few hundred bytes.
        let from = len.saturating_sub(JOURNAL_TAIL);
        let mut tail = String::new();
        if f.seek(SeekFrom::Start(from)).is_err() || f.read_to_string(&mut tail).is_err() {
            return;
        }
        if let Some(last) = tail.lines().rev().find(|l| !l.trim().is_empty()) {
            self.history.take_journal_line(last);
        }
    }

    /// [`Self::check`], then [`Self::drain`].
    pub fn poll(&mut self, now_ns: u64) {
        self.check(now_ns);
        self.drain(now_ns);
    }

    /// The snapshot at `now_ns` over the windows `w`.
    pub fn snapshot(&self, now_ns: u64, w: Windows) -> Snapshot {
        self.history
            .snapshot(&self.run, self.link, self.error.clone(), now_ns, w)
    }

    /// Since when the monitor observes (ns).
    pub fn started_ns(&self) -> u64 {
        self.history.started_ns()
    }

    /// Lets go of the run's shared memory now.
    pub fn release(&mut self) {
        self.ports = None;
    }
}
