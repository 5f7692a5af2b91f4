//! `stillwater-recorder`: records the run of the process stack as
//! `RUN_DIR/trace.csv`, the same columns as `stillwater sim`.
//!
//! It only subscribes (`hw/truth`, `est/state`, `ctrl/torque`,
//! `hw/winch-cmd`, each with the recorder buffer depth; the services
//! overflow safely), so it can never block a publisher, and it polls them
//! every 5 ms without a listener, so no publisher spends a notification on
//! it either. When it falls behind, its own buffers overwrite their oldest
//! samples and it counts them as lost. Like every process it trusts no
//! input: a sample that is
//! not a number, or out of order, or from a foreign publisher (see
//! `shared_types::SeqTracker`) is counted and left out of the trace, which
//! records what the stack acted on. See `docs/process-contract.md`.

use std::process::ExitCode;

use recorder::join::{JoinCounters, Joiner, Part};
use recorder::trace::{TraceRow, TraceWriter};
use runtime::clock::{age_ns, monotonic_ns, sleep_until_ns, Wake};
use runtime::ipc::{Input, InputCounters};
use runtime::process::{process_main, Process};
use runtime::shutdown::shutdown_requested;
use runtime::timing::StageTimers;
use serde::Serialize;
use shared_types::services::{
    CTRL_TORQUE, EST_STATE, HW_TRUTH, HW_WINCH_CMD, RECORDER_SUBSCRIBER_BUFFER,
};
use shared_types::topology::RECORDER;
use shared_types::{EstState, HasHeader, Ranges, SeqTracker, TorqueCmd, Truth, Validate, WinchCmd};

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
}

#[derive(Debug, Serialize)]
struct Inputs {
    truth: InputCounters,
    est: InputCounters,
    torque: InputCounters,
    cmd: InputCounters,
}

fn main() -> ExitCode {
    process_main(RECORDER, run)
}

fn run(proc: &Process) -> anyhow::Result<()> {
    let dir = proc.run_dir();
    // 1. RT settings (SCHED_OTHER by default: the recorder is off the control path).
    proc.apply_rt()?;

    // 2. Node, ports, trace file, then ready.
    // Polled inputs: no publisher on the control path spends a notification
    // on the recorder.
    let node = proc.node()?;
    let truth: Input<Truth> = node.input_polled(HW_TRUTH, RECORDER_SUBSCRIBER_BUFFER)?;
    let est: Input<EstState> = node.input_polled(EST_STATE, RECORDER_SUBSCRIBER_BUFFER)?;
    let torque: Input<TorqueCmd> = node.input_polled(CTRL_TORQUE, RECORDER_SUBSCRIBER_BUFFER)?;
    let cmd: Input<WinchCmd> = node.input_polled(HW_WINCH_CMD, RECORDER_SUBSCRIBER_BUFFER)?;
    // A restart (the supervisor removed trace.csv before the first start)
    // goes on with the trace of the earlier instance.
    let mut writer = TraceWriter::append_or_create(&dir.join("trace.csv"))?;
    let mut joiner = Joiner::new();
    let mut gates: [Gate; 4] = Default::default();
    // input_age: how far behind the recorder runs (winch-cmd origin to its
    // receipt); compute: one wake's drain, join and write.
    let mut timers = StageTimers::new()?;
    proc.write_ready()?;
    tracing::info!(prefix = %proc.prefix(), "ready");

    // 3. The loop: every POLL_NS, every queued sample of each input.
    let mut failure: Option<anyhow::Error> = None;
    let mut receive_errors = 0u64;
    let mut drain = |i: usize,
                     joiner: &mut Joiner,
                     writer: &mut TraceWriter,
                     timers: &mut StageTimers|
     -> anyhow::Result<usize> {
        let t0 = monotonic_ns();
        let mut rows_err: Option<anyhow::Error> = None;
        let mut emit = |row: Option<TraceRow>| {
            if let Some(r) = row {
                if let Err(e) = writer.push(&r) {
                    rows_err.get_or_insert(e.into());
                }
            }
        };
        let now = t0;
        let n = match i {
            0 => truth.drain_each(|s| {
                let ok = gates[0].pass(&s, now);
                if ok {
                    emit(joiner.push(Part::Truth(s)));
                }
                ok
            }),
            1 => est.drain_each(|s| {
                let ok = gates[1].pass(&s, now);
                if ok {
                    emit(joiner.push(Part::Est(s)));
                }
                ok
            }),
            2 => torque.drain_each(|s| {
                let ok = gates[2].pass(&s, now);
                if ok {
                    emit(joiner.push(Part::Torque(s)));
                }
                ok
            }),
            _ => cmd.drain_each(|s| {
                let ok = gates[3].pass(&s, now);
                if ok {
                    timers.record(
                        StageTimers::INPUT_AGE,
                        age_ns(monotonic_ns(), s.header().origin_ns),
                    );
                    emit(joiner.push(Part::Cmd(s)));
                }
                ok
            }),
        };
        if let Some(e) = rows_err {
            return Err(e);
        }
        let n = match n {
            Ok(n) => n,
            Err(e) => {
                receive_errors += 1;
                tracing::warn!("{e}");
                0
            }
        };
        if n > 0 {
            timers.record(StageTimers::COMPUTE, monotonic_ns().saturating_sub(t0));
        }
        Ok(n)
    };
    let mut next = monotonic_ns() + POLL_NS;
    while failure.is_none() && !shutdown_requested() {
        if sleep_until_ns(next) == Wake::Interrupted {
            continue; // a signal: check for shutdown, then sleep on
        }
        next = (next + POLL_NS).max(monotonic_ns());
        for i in 0..4 {
            if let Err(e) = drain(i, &mut joiner, &mut writer, &mut timers) {
                failure = Some(e);
                break;
            }
        }
    }

    // 4. Shutdown: take what is still queued, close the join, write everything.
    if failure.is_none() {
        for _ in 0..64 {
            let mut n = 0;
            for i in 0..4 {
                match drain(i, &mut joiner, &mut writer, &mut timers) {
                    Ok(k) => n += k,
                    Err(e) => {
                        failure = Some(e);
                        break;
                    }
                }
            }
            if n == 0 || failure.is_some() {
                break;
            }
        }
    }
    let join = joiner.finish();
    let inputs = Inputs {
        truth: truth.counters(),
        est: est.counters(),
        torque: torque.counters(),
        cmd: cmd.counters(),
    };
    let lost = [inputs.truth, inputs.est, inputs.torque, inputs.cmd]
        .iter()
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
    };
    let rows = writer.finish();
    proc.write_histograms(&timers)?;
    proc.write_counters(&counters)?;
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
    drop((truth, est, torque, cmd));
    drop(node);
    Ok(())
}
