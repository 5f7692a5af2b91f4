//! `stillwater cmd`: one operator command to a running stack and its
//! answer, over the stack's own `op/command` and `op/status` services
//! (found through the run directory's `supervisor.json`).
//!
//! Who may command: the run's iceoryx2 resources in `/dev/shm` belong to
//! the user who runs the stack and are readable and writable by that user
//! alone, so only that user's processes can open them (docs/operating.md
//! says how to let a group in).

use std::path::Path;
use std::time::Duration;

use anyhow::Context;
use runtime::clock::monotonic_ns;
use runtime::ipc::{Input, IpcNode, Output};
use shared_types::services::{OP_COMMAND, OP_STATUS};
use shared_types::{Header, OpCommand, OpMode, OpStatus, PointingState, Refusal};

/// How long `stillwater cmd` waits for the answer.
pub const ANSWER_TIMEOUT: Duration = Duration::from_secs(1);

/// Why no answer came.
#[derive(Debug, thiserror::Error)]
pub enum CmdError {
    /// There is no running stack there (or it cannot be opened).
    #[error("{0}")]
    NoStack(String),
    /// The command went out, but nothing answered in time.
    #[error(
        "no answer from the controller within {0:?} (is the stack running, the controller up?)"
    )]
    NoAnswer(Duration),
}

/// A connection to the operator services of the stack in a run directory.
pub struct Client {
    commands: Output<OpCommand>,
    answers: Input<OpStatus>,
    _node: IpcNode,
}

/// The iceoryx2 prefix of the running stack in `run_dir` (its
/// `supervisor.json`, whose supervisor must be alive).
pub fn running_prefix(run_dir: &Path) -> Result<String, CmdError> {
    let path = run_dir.join("supervisor.json");
    let no = |m: String| CmdError::NoStack(m);
    let text = std::fs::read_to_string(&path).map_err(|e| {
        no(format!(
            "cannot read {}: {e} (is a stack running there?)",
            path.display()
        ))
    })?;
    let v: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| no(format!("{}: {e}", path.display())))?;
    let pid = v["pid"]
        .as_u64()
        .ok_or_else(|| no(format!("{} has no pid", path.display())))?;
    if !Path::new(&format!("/proc/{pid}")).exists() {
        return Err(no(format!(
            "the supervisor (pid {pid}) of {} is not running",
            run_dir.display()
        )));
    }
    v["prefix"]
        .as_str()
        .map(str::to_string)
        .ok_or_else(|| no(format!("{} has no prefix", path.display())))
}

impl Client {
    /// Opens the operator services of the stack whose prefix is `prefix`.
    pub fn open(prefix: &str) -> Result<Self, CmdError> {
        let no = |e: &dyn std::fmt::Display| {
            CmdError::NoStack(format!("cannot open the stack's services: {e}"))
        };
        let node = IpcNode::new("stillwater-cmd", Some(prefix)).map_err(|e| no(&e))?;
        let commands = node.output::<OpCommand>(OP_COMMAND).map_err(|e| no(&e))?;
        let answers = node
            .input_polled::<OpStatus>(OP_STATUS, 64)
            .map_err(|e| no(&e))?;
        Ok(Client {
            commands,
            answers,
            _node: node,
        })
    }

    /// A command of `mode` to `target` (rad) at `slew` (rad/s, 0: the
    /// limit), stamped now, with this process's pid and a sequence number
    /// from the clock (newer than any this process sent before).
    pub fn command(mode: u32, target: [f64; 3], slew: f64) -> OpCommand {
        let now = monotonic_ns();
        OpCommand {
            header: Header {
                seq: now,
                cycle: 0,
                origin_ns: now,
                stamp_ns: now,
                epoch: 0,
                flags: 0,
            },
            issuer_pid: std::process::id(),
            mode,
            target,
            slew_rad_s: slew,
        }
    }

    /// Publishes `cmd` as it is and waits up to `timeout` for its answer
    /// (the `op/status` sample with its sequence number and issuer).
    pub fn send(&mut self, cmd: &OpCommand, timeout: Duration) -> Result<OpStatus, CmdError> {
        // Answers to earlier commands are not this one's.
        let _ = self.answers.drain_each(|_| true);
        let deadline = monotonic_ns() + timeout.as_nanos() as u64;
        // The controller's subscriber must be connected before a sample
        // can reach it (no history on the service). The recorder
        // subscribes too, so a subscriber is not yet the controller (it
        // may be restarting): whenever one more subscriber connects while
        // the answer is awaited, the command goes out again (the same
        // sequence number: a controller that had it refuses it as replayed,
        // and its first answer is the one taken).
        let mut reached = 0;
        let publish = |c: &mut runtime::ipc::Output<OpCommand>| -> Result<usize, CmdError> {
            let n = c.number_of_subscribers();
            c.publish(*cmd).or_else(|e| match e {
                runtime::ipc::IpcError::Notify { .. } => Ok(()),
                e => Err(CmdError::NoStack(format!(
                    "cannot publish the command: {e}"
                ))),
            })?;
            Ok(n)
        };
        loop {
            let n = self.commands.number_of_subscribers();
            if n > reached {
                reached = publish(&mut self.commands)?;
            }
            let mut found = None;
            let _ = self.answers.drain_each(|s| {
                if s.command_seq == cmd.header.seq && s.issuer_pid == cmd.issuer_pid {
                    found.get_or_insert(s);
                }
                true
            });
            if let Some(s) = found {
                return Ok(s);
            }
            if monotonic_ns() > deadline {
                return Err(CmdError::NoAnswer(timeout));
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }
}

/// The run directory of `--run`, else the newest running stack's.
pub fn run_dir(run: Option<&Path>) -> anyhow::Result<std::path::PathBuf> {
    match run {
        Some(d) => Ok(d.to_path_buf()),
        None => crate::registry::newest_registered_run().context(
            "no running stack found in /tmp/stillwater-runs (start one with \
             `stillwater run --until-stopped --out DIR`, or name it with --run DIR)",
        ),
    }
}

/// One line for a human: the answer and what is in force now.
pub fn describe(s: &OpStatus) -> String {
    let deg = |v: [f64; 3]| {
        format!(
            "({:.2}, {:.2}, {:.2})°",
            v[0].to_degrees(),
            v[1].to_degrees(),
            v[2].to_degrees()
        )
    };
    let cmd = OpMode::from_code(s.command_mode).map_or("unknown-mode", |m| m.name());
    let state = PointingState::from_code(s.state).map_or("unknown", |m| m.name());
    let heading = if s.heading == 1 {
        format!("heading follow (τ {:.1} s)", s.follow_tau_s)
    } else {
        "heading lock".to_string()
    };
    let now = format!(
        "now {state}, target {}, slew {:.1}°/s, {heading}{}",
        deg(s.target),
        s.slew_rad_s.to_degrees(),
        if s.moving != 0 { ", moving" } else { "" }
    );
    if s.accepted == 1 {
        format!("accepted: {cmd}; {now}")
    } else {
        let why = Refusal::from_code(s.reason).map_or("unknown reason", |r| r.name());
        format!("refused: {cmd}: {why}; {now}")
    }
}

/// The answer as JSON (degrees at this edge).
pub fn answer_json(s: &OpStatus) -> serde_json::Value {
    let deg = |v: [f64; 3]| v.map(f64::to_degrees);
    serde_json::json!({
        "accepted": s.accepted == 1,
        "reason": Refusal::from_code(s.reason).map(|r| r.name()),
        "command": OpMode::from_code(s.command_mode).map(|m| m.name()),
        "state": PointingState::from_code(s.state).map(|m| m.name()),
        "target_deg": deg(s.target),
        "slew_deg_s": s.slew_rad_s.to_degrees(),
        "moving": s.moving != 0,
        "heading": if s.heading == 1 { "follow" } else { "lock" },
        "follow_tau_s": s.follow_tau_s,
        "reference_deg": deg(s.reference),
        "cycle": s.header.cycle,
    })
}
