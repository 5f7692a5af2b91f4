//! `stillwater-recorder`: records the run of the process stack as
//! `RUN_DIR/run.mcap`, every sample of every service with the run's
//! context and events (`recording.rs`, `[record]`), as `RUN_DIR/trace.csv`,
//! the same columns as `stillwater sim` (a run until stopped: decimated
//! and rotated, `recorder::rotate`), and the operator's commands with
//! their answers (`op/status`) as `RUN_DIR/operator.jsonl`.
//!
//! It only subscribes (every service, each with the recorder buffer
//! depth; the services
//! overflow safely), so it can never block a publisher, and it polls them
//! every 5 ms without a listener, so no publisher spends a notification on
//! it either. When it falls behind, its own buffers overwrite their oldest
//! samples and it counts them as lost. Like every process it trusts no
//! input: a sample that is
//! not a number, or out of order, or from a foreign publisher (see
//! `shared_types::SeqTracker`) is counted and left out of the trace, which
//! records what the stack acted on. See `docs/process-contract.md`.

use std::process::ExitCode;

use std::io::Write;

mod recording;

use recording::{Any, McapRecorder};

use recorder::join::{JoinCounters, Joiner, Part};
use recorder::rotate::{RotatingTrace, Rotation};
use recorder::trace::TraceRow;
use runtime::clock::{age_ns, monotonic_ns, sleep_until_ns, Wake};
use runtime::ipc::{Input, InputCounters, IpcNode};
use runtime::process::{own_cpu_s, process_main, Process};
use runtime::shutdown::shutdown_requested;
use runtime::timing::StageTimers;
use serde::Deserialize;
use serde::Serialize;
use shared_types::services::{
    B_CTRL_TORQUE, B_EST_STATE, B_HW_WINCH_CMD, CTRL_TORQUE, EST_STATE, HW_TRUTH, HW_WINCH_CMD,
    OP_STATUS, RECORDER_SUBSCRIBER_BUFFER,
};
use shared_types::topology::{RedundancyConfig, RECORDER};
use shared_types::{
    EstState, HasHeader, OpMode, OpStatus, PointingState, Ranges, Refusal, SeqTracker, TorqueCmd,
    Truth, Validate, WinchCmd,
};

/// `[run]`: how the trace is bounded in a run until stopped.
#[derive(Deserialize)]
struct Run {
    until_stopped: bool,
    trace_decimation: u32,
    trace_segment_s: f64,
    trace_segments_kept: u32,
}

#[derive(Deserialize)]
struct Cfg {
    run: Run,
    #[serde(default)]
    record: recorder::recording::RecordConfig,
    #[serde(default)]
    redundancy: RedundancyConfig,
}

impl Run {
    fn rotation(&self) -> Option<Rotation> {
        self.until_stopped.then(|| {
            let d = self.trace_decimation.max(1);
            Rotation {
                decimation: d,
                segment_rows: ((self.trace_segment_s * 1000.0) as u64 / u64::from(d)).max(1),
                kept: self.trace_segments_kept,
            }
        })
    }
}

/// `recorder.counters.json`.
#[derive(Debug, Serialize)]
struct RecorderCounters {
    process: &'static str,
    /// Rows written (as `cycles` for the report).
    cycles: u64,
    #[serde(flatten)]
    join: JoinCounters,
    /// Samples published that the recorder never received (its buffers
    /// overflowed), all four inputs.
    lost: u64,
    /// Receive errors, all inputs.
    receive_errors: u64,
    inputs: Inputs,
    /// Samples refused (not numbers, out of order, foreign), per input.
    rejected: Rejected,
    /// The standby chain's inputs (`b/est/state`, `b/ctrl/torque`,
    /// `b/hw/winch-cmd`), with the standby on.
    #[serde(skip_serializing_if = "Option::is_none")]
    standby_inputs: Option<Inputs>,
    #[serde(skip_serializing_if = "Option::is_none")]
    standby_rejected: Option<Rejected>,
    /// Operator answers written to `operator.jsonl`.
    operator_answers: u64,
    /// The MCAP recording.
    recording: recording::RecordingCounters,
    /// CPU time the recorder used (user + system, s) over its life
    /// (`wall_s`): its share of one CPU is their ratio.
    cpu_s: f64,
    wall_s: f64,
}

#[derive(Debug, Default, Serialize)]
struct Rejected {
    truth: u64,
    est: u64,
    torque: u64,
    cmd: u64,
}

/// The recorder drains its inputs this often (ns): 5 samples per input at
/// 1 kHz, far inside its buffers of 256.
const POLL_NS: u64 = 5_000_000;

/// Older samples than this are refused (ns): the recorder may lag, but its
/// buffers hold 256 ms at 1 kHz, so anything older is not the stack's.
const MAX_AGE_NS: u64 = 500_000_000;

/// The check every recorded sample passes: its payload's [`Validate`] and
/// its header's order, epoch and age ([`MAX_AGE_NS`]).
#[derive(Default)]
struct Gate {
    tracker: SeqTracker,
    rejected: u64,
}

impl Gate {
    fn pass<T: Validate + HasHeader>(&mut self, s: &T, now_ns: u64) -> bool {
        let ok = s.validate(&Ranges::default()).is_ok()
            && self.tracker.check(s.header(), now_ns, MAX_AGE_NS).is_ok();
        self.rejected += u64::from(!ok);
        ok
    }

    /// [`Self::pass`], then `take(s)` if it passed; returns whether it
    /// passed (the sample is taken: what `Input::drain_each` counts).
    fn take<T: Validate + HasHeader>(&mut self, s: T, now_ns: u64, take: impl FnOnce(T)) -> bool {
        let ok = self.pass(&s, now_ns);
        if ok {
            take(s);
        }
        ok
    }
}

#[derive(Debug, Serialize)]
struct Inputs {
    #[serde(skip_serializing_if = "Option::is_none")]
    truth: Option<InputCounters>,
    est: InputCounters,
    torque: InputCounters,
    cmd: InputCounters,
}

/// One answer as `operator.jsonl` records it (degrees at this edge).
fn answer_json(s: &OpStatus) -> serde_json::Value {
    let deg = |v: [f64; 3]| v.map(f64::to_degrees);
    serde_json::json!({
        "t_s": s.header.cycle as f64 / 1000.0,
        "stamp_ns": s.header.stamp_ns,
        "issuer_pid": s.issuer_pid,
        "seq": s.command_seq,
        "command": OpMode::from_code(s.command_mode).map_or("unknown", |m| m.name()),
        "command_code": s.command_mode,
        "target_deg": deg(s.command_target),
        "slew_deg_s": s.command_slew_rad_s.to_degrees(),
        "accepted": s.accepted == 1,
        "reason": Refusal::from_code(s.reason).map(|r| r.name()),
        "state": PointingState::from_code(s.state).map_or("unknown", |m| m.name()),
        "state_target_deg": deg(s.target),
    })
}

fn main() -> ExitCode {
    process_main(RECORDER, run)
}

fn run(proc: &Process) -> anyhow::Result<()> {
    // 1. Node, ports, trace file; 2. RT settings (SCHED_OTHER by default:
    // the recorder is off the control path), then ready.
    let node = proc.node()?;
    let mut recorder = Recorder::open(proc, &node)?;
    proc.apply_rt()?;
    proc.write_ready()?;
    tracing::info!(prefix = %proc.prefix(), "ready");

    // 3. The loop: every POLL_NS, every queued sample of each input.
    let failure = recorder.poll_until_shutdown();

    // 4. Shutdown: take what is still queued, close the join, write everything.
    let failure = failure.and_then(|()| recorder.drain_rest()).err();
    recorder.finish(proc, failure)?;
    drop(node);
    Ok(())
}

/// What the recorder works with: its four inputs, the gate of each, the
/// join, the trace writer and its timers.
struct Recorder {
    truth: Input<Truth>,
    est: Input<EstState>,
    torque: Input<TorqueCmd>,
    cmd: Input<WinchCmd>,
    /// Per input, in the order of the inputs above.
    gates: [Gate; 4],
    /// The standby chain's, when it runs: its rows come from there while
    /// it serves.
    standby: Option<StandbyInputs>,
    joiner: Joiner,
    writer: RotatingTrace,
    /// `op/status`: the answers to the operator's commands.
    status: Input<OpStatus>,
    operator: std::io::BufWriter<std::fs::File>,
    operator_answers: u64,
    /// input_age: how far behind the recorder runs (winch-cmd origin to its
    /// receipt); compute: one wake's drain, join and write.
    timers: StageTimers,
    /// Receive errors, all inputs.
    receive_errors: u64,
    /// `run.mcap`.
    mcap: McapRecorder,
    /// When it opened (CLOCK_MONOTONIC ns).
    started_ns: u64,
}

/// The standby chain's three inputs of the join and their gates.
struct StandbyInputs {
    est: Input<EstState>,
    torque: Input<TorqueCmd>,
    cmd: Input<WinchCmd>,
    gates: [Gate; 3],
}

impl StandbyInputs {
    fn open(node: &IpcNode) -> anyhow::Result<Self> {
        Ok(StandbyInputs {
            est: node.input_polled(B_EST_STATE, RECORDER_SUBSCRIBER_BUFFER)?,
            torque: node.input_polled(B_CTRL_TORQUE, RECORDER_SUBSCRIBER_BUFFER)?,
            cmd: node.input_polled(B_HW_WINCH_CMD, RECORDER_SUBSCRIBER_BUFFER)?,
            gates: Default::default(),
        })
    }
}

impl Recorder {
    /// The inputs on `node`, the trace file in the run directory and the
    /// rest, all empty.
    fn open(proc: &Process, node: &IpcNode) -> anyhow::Result<Self> {
        let dir = proc.run_dir();
        // Polled inputs: no publisher on the control path spends a notification
        // on the recorder.
        let truth: Input<Truth> = node.input_polled(HW_TRUTH, RECORDER_SUBSCRIBER_BUFFER)?;
        let est: Input<EstState> = node.input_polled(EST_STATE, RECORDER_SUBSCRIBER_BUFFER)?;
        let torque: Input<TorqueCmd> =
            node.input_polled(CTRL_TORQUE, RECORDER_SUBSCRIBER_BUFFER)?;
        let cmd: Input<WinchCmd> = node.input_polled(HW_WINCH_CMD, RECORDER_SUBSCRIBER_BUFFER)?;
        let status: Input<OpStatus> = node.input_polled(OP_STATUS, RECORDER_SUBSCRIBER_BUFFER)?;
        // A restart (the supervisor removed trace.csv before the first start)
        // goes on with the trace of the earlier instance.
        let cfg: Cfg = proc.config()?;
        let standby = cfg
            .redundancy
            .standby
            .then(|| StandbyInputs::open(node))
            .transpose()?;
        let joiner = if standby.is_some() {
            Joiner::with_standby()
        } else {
            Joiner::new()
        };
        let writer = RotatingTrace::open(dir, cfg.run.rotation())?;
        let mcap = McapRecorder::open(dir, node, &cfg.record, proc.launch_text(), proc.prefix())?;
        let operator = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(dir.join("operator.jsonl"))?;
        Ok(Recorder {
            truth,
            est,
            torque,
            cmd,
            gates: Default::default(),
            standby,
            joiner,
            writer,
            status,
            operator: std::io::BufWriter::new(operator),
            operator_answers: 0,
            timers: StageTimers::new()?,
            receive_errors: 0,
            mcap,
            started_ns: monotonic_ns(),
        })
    }

    /// Every POLL_NS until shutdown, [`Self::drain_all`]; stops at the first
    /// failure and returns it.
    fn poll_until_shutdown(&mut self) -> anyhow::Result<()> {
        let mut next = monotonic_ns() + POLL_NS;
        while !shutdown_requested() {
            if sleep_until_ns(next) == Wake::Interrupted {
                continue; // a signal: check for shutdown, then sleep on
            }
            next = (next + POLL_NS).max(monotonic_ns());
            self.drain_all()?;
        }
        Ok(())
    }

    /// At shutdown: [`Self::drain_all`] until nothing is left (at most 64
    /// rounds) or it fails.
    fn drain_rest(&mut self) -> anyhow::Result<()> {
        for _ in 0..64 {
            if self.drain_all()? == 0 {
                break;
            }
        }
        Ok(())
    }

    /// [`Self::drain`] of the four inputs in turn, stopping at the first
    /// failure; the samples received.
    fn drain_all(&mut self) -> anyhow::Result<usize> {
        let mut n = 0;
        for i in 0..4 {
            n += self.drain(i)?;
        }
        if self.standby.is_some() {
            for i in 4..7 {
                n += self.drain(i)?;
            }
        }
        n += self.drain_operator()?;
        n += self.mcap.drain_extra();
        self.mcap.write_batch();
        Ok(n)
    }

    /// Every answer to an operator command on `op/status` (the unprompted
    /// status, `command_seq == 0`, is left out) as one line of
    /// `operator.jsonl`, flushed at once: they are rare and each matters.
    fn drain_operator(&mut self) -> anyhow::Result<usize> {
        let mut lines: Vec<serde_json::Value> = Vec::new();
        let mcap = &mut self.mcap;
        let n = self.status.drain_each(|s| {
            mcap.note(s);
            if s.command_seq != 0 && s.validate(&Ranges::default()).is_ok() {
                lines.push(answer_json(&s));
            }
            true
        });
        for l in &lines {
            writeln!(self.operator, "{l}")?;
        }
        if !lines.is_empty() {
            self.operator.flush()?;
            self.operator_answers += lines.len() as u64;
        }
        Ok(n.unwrap_or(0))
    }

    /// Every queued sample of input `i` (0 truth, 1 est, 2 torque, 3
    /// winch-cmd; 4–6 the standby's est, torque, winch-cmd) that passes its
    /// gate goes into the join, every row the join completes into the
    /// trace. Returns the samples received (0 after a receive error, which
    /// is counted and logged), or the trace's error.
    fn drain(&mut self, i: usize) -> anyhow::Result<usize> {
        let t0 = monotonic_ns();
        let mut rows_err: Option<anyhow::Error> = None;
        let writer = &mut self.writer;
        let mut emit = |row: Option<TraceRow>| {
            if let Some(r) = row {
                if let Err(e) = writer.push(&r) {
                    rows_err.get_or_insert(e.into());
                }
            }
        };
        let (gates, joiner, timers) = (&mut self.gates, &mut self.joiner, &mut self.timers);
        let standby = &mut self.standby;
        let mcap = &mut self.mcap;
        let now = t0;
        // every sample received goes into the recording, as it was
        // published; the trace has those that pass the gate
        let n = match i {
            0 => self.truth.drain_each(|s| {
                mcap.note(s);
                gates[0].take(s, now, |s| emit(joiner.push(Part::Truth(s))))
            }),
            1 => self.est.drain_each(|s| {
                mcap.note(s);
                gates[1].take(s, now, |s| emit(joiner.push(Part::Est(s))))
            }),
            2 => self.torque.drain_each(|s| {
                mcap.note(s);
                gates[2].take(s, now, |s| emit(joiner.push(Part::Torque(s))))
            }),
            3 => self.cmd.drain_each(|s| {
                mcap.note(s);
                gates[3].take(s, now, |s| {
                    timers.record(
                        StageTimers::INPUT_AGE,
                        age_ns(monotonic_ns(), s.header().origin_ns),
                    );
                    emit(joiner.push(Part::Cmd(s)));
                })
            }),
            _ => match standby {
                None => Ok(0),
                Some(b) => match i {
                    4 => b.est.drain_each(|s| {
                        mcap.note(Any::EstB(s));
                        b.gates[0].take(s, now, |s| emit(joiner.push(Part::EstB(s))))
                    }),
                    5 => b.torque.drain_each(|s| {
                        mcap.note(Any::TorqueB(s));
                        b.gates[1].take(s, now, |s| emit(joiner.push(Part::TorqueB(s))))
                    }),
                    _ => b.cmd.drain_each(|s| {
                        mcap.note(Any::CmdB(s));
                        b.gates[2].take(s, now, |s| emit(joiner.push(Part::CmdB(s))))
                    }),
                },
            },
        };
        if let Some(e) = rows_err {
            return Err(e);
        }
        let n = match n {
            Ok(n) => n,
            Err(e) => {
                self.receive_errors += 1;
                tracing::warn!("{e}");
                0
            }
        };
        if n > 0 {
            timers.record(StageTimers::COMPUTE, monotonic_ns().saturating_sub(t0));
        }
        Ok(n)
    }

    /// Closes the join and writes the trace, the histograms and
    /// `recorder.counters.json`; then `failure`, the loop's, if any.
    fn finish(self, proc: &Process, failure: Option<anyhow::Error>) -> anyhow::Result<()> {
        let Recorder {
            truth,
            est,
            torque,
            cmd,
            gates,
            standby,
            mut joiner,
            writer,
            timers,
            receive_errors,
            status,
            mut operator,
            operator_answers,
            mcap,
            started_ns,
        } = self;
        let recording = mcap.finish();
        operator.flush()?;
        drop(status);
        let join = joiner.finish();
        let inputs = Inputs {
            truth: Some(truth.counters()),
            est: est.counters(),
            torque: torque.counters(),
            cmd: cmd.counters(),
        };
        let standby_inputs = standby.as_ref().map(|b| Inputs {
            truth: None,
            est: b.est.counters(),
            torque: b.torque.counters(),
            cmd: b.cmd.counters(),
        });
        let lost = [Some(&inputs), standby_inputs.as_ref()]
            .into_iter()
            .flatten()
            .flat_map(|i| i.truth.iter().chain([&i.est, &i.torque, &i.cmd]))
            .map(|c| c.lost())
            .sum();
        let counters = RecorderCounters {
            process: RECORDER,
            cycles: join.rows,
            join,
            lost,
            receive_errors,
            inputs,
            rejected: Rejected {
                truth: gates[0].rejected,
                est: gates[1].rejected,
                torque: gates[2].rejected,
                cmd: gates[3].rejected,
            },
            standby_rejected: standby.as_ref().map(|b| Rejected {
                truth: 0,
                est: b.gates[0].rejected,
                torque: b.gates[1].rejected,
                cmd: b.gates[2].rejected,
            }),
            standby_inputs,
            operator_answers,
            recording,
            cpu_s: own_cpu_s(),
            wall_s: monotonic_ns().saturating_sub(started_ns) as f64 * 1e-9,
        };
        let rows = writer.finish();
        proc.write_histograms(&timers)?;
        proc.write_json("counters.json", &counters)?;
        let rows = rows?;
        if let Some(e) = failure {
            return Err(e);
        }
        tracing::info!(
            rows,
            incomplete = join.incomplete_cycles,
            lost,
            "trace written"
        );
        drop((truth, est, torque, cmd, standby));
        Ok(())
    }
}
