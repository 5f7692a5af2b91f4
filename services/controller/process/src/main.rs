//! `stillwater-controller`: `est/state` → the control law (DIGFTSMC, GFTSMC
//! or SMC) tracking the reference → `ctrl/torque`. See
//! `docs/process-contract.md`; `--help` for the arguments.
//!
//! Beside the control path, the operator's channel (`docs/operating.md`):
//! once between two steps (at the warm-up's wake, off the control path)
//! the controller takes the queued `op/command` samples (a polled port: no
//! listener, so no issuer can wake or slow the control path), judges each
//! and answers on `op/status`, in force from the next step; it publishes
//! its status there at 10 Hz too.

use std::process::ExitCode;

use controller::{
    ControllerConfig, ControllerStage, OperatorConfig, PointingResume, ReferenceConfig,
};
use platform::catamaran::CatamaranParams;
use platform::params::PlatformParams;
use platform::waves::WaveParams;
use runtime::ipc::{Input, IpcError, IpcNode, Output};
use runtime::process::{bad_config, process_main, RateLimited};
use runtime::stage::{run_stage_with, Sidecar};
use serde::Deserialize;
use shared_types::services::{OP_COMMAND, OP_COMMAND_BUFFER, OP_STATUS};
use shared_types::topology::{self, RedundancyConfig};
use shared_types::{EstState, Header, OpCommand, OpStatus, TorqueCmd};

/// The launch-file sections this process needs.
#[derive(Deserialize)]
struct Cfg {
    run: Run,
    controller: ControllerConfig,
    reference: ReferenceConfig,
    operator: OperatorConfig,
    #[serde(default)]
    redundancy: RedundancyConfig,
    platform: PlatformParams,
    waves: WaveParams,
    catamaran: CatamaranParams,
}

/// `[run]`: the seed of the waves (their torque bound).
#[derive(Deserialize)]
struct Run {
    seed: u64,
}

/// The ports beside the control path: the operator's, and the other
/// chain's torque (with the standby chain on).
struct Operator {
    commands: Input<OpCommand>,
    status: Output<OpStatus>,
    /// The twin controller's `ctrl/torque` (polled), whose surfaces this
    /// law starts from while it tracks.
    peer: Option<Input<TorqueCmd>>,
    warn: RateLimited,
    limit_warn: RateLimited,
}

impl Operator {
    fn publish(&mut self, s: OpStatus, now: u64) {
        match self.status.publish_stamped(s, now) {
            Ok(()) | Err(IpcError::Notify { .. }) => {}
            Err(e) => {
                if let Some(n) = self.warn.hit(now) {
                    tracing::warn!(count = n, "op/status publish failed: {e}");
                }
            }
        }
    }
}

impl Sidecar<ControllerStage> for Operator {
    /// The other chain's newest torque, read only when this step tracks it
    /// (the acting chain's path has no read of the other CPU's lines).
    fn before_step(&mut self, stage: &mut ControllerStage, input: &Header, now_ns: u64) {
        let Some(peer) = &self.peer else { return };
        if !stage.tracks_after(input) {
            return;
        }
        match peer.drain_latest() {
            Ok(Some(cmd)) => stage.observe_peer(&cmd),
            Ok(None) => {}
            Err(e) => {
                if let Some(n) = self.warn.hit(now_ns) {
                    tracing::warn!(count = n, "the other chain's torque: receive failed: {e}");
                }
            }
        }
    }

    fn between_steps(&mut self, stage: &mut ControllerStage, now_ns: u64) {
        let mut answers: [Option<OpStatus>; OP_COMMAND_BUFFER] = [None; OP_COMMAND_BUFFER];
        let mut n = 0;
        let taken = self.commands.drain_each(|cmd| {
            if n == answers.len() {
                return false;
            }
            answers[n] = Some(stage.command(&cmd, now_ns));
            n += 1;
            true
        });
        for a in answers.into_iter().flatten() {
            if a.accepted == 0 {
                tracing::warn!(
                    issuer = a.issuer_pid,
                    mode = a.command_mode,
                    reason = shared_types::Refusal::from_code(a.reason).map_or("?", |r| r.name()),
                    "operator command refused"
                );
            } else {
                tracing::info!(
                    issuer = a.issuer_pid,
                    mode = a.command_mode,
                    target_deg = ?a.command_target.map(f64::to_degrees),
                    "operator command accepted"
                );
            }
            self.publish(a, now_ns);
        }
        if let Err(e) = taken {
            if let Some(n) = self.warn.hit(now_ns) {
                tracing::warn!(count = n, "op/command receive failed: {e}");
            }
        }
    }

    fn on_tick(&mut self, stage: &mut ControllerStage, now_ns: u64) {
        // The other chain's torque is drained only while this chain tracks
        // it (after a failover): connected here, at 10 Hz, its first drain
        // then finds the twin's port mapped instead of mapping it on the
        // control path.
        if let Some(peer) = &self.peer {
            peer.connect();
        }
        self.commands.connect();
        let (limited, cycles) = stage.pointing().limited();
        if limited {
            if let Some(n) = self.limit_warn.hit(now_ns) {
                tracing::warn!(
                    count = n,
                    cycles,
                    limit_deg = ?stage.pointing().limit().map(f64::to_degrees).as_slice(),
                    "the reference is held at the edge of the workspace (a world-hold \
                     heading drifted far from the catamaran's?)"
                );
            }
        }
        let s = stage.status(now_ns);
        self.publish(s, now_ns);
    }
}

/// The operator's channel: `op/command` (polled) and this controller's
/// answers, on the service the topology table names after its torque
/// (`op/status`; the standby's `b/op/status`); and the other chain's
/// torque, `peer`, when there is one.
fn operator_ports(
    node: &IpcNode,
    epoch: u32,
    status_service: &'static str,
    peer: Option<&'static str>,
) -> anyhow::Result<Operator> {
    let commands = node.input_polled::<OpCommand>(OP_COMMAND, OP_COMMAND_BUFFER)?;
    let mut status = node.output::<OpStatus>(status_service)?;
    status.set_epoch(epoch);
    let peer = peer
        .map(|service| node.input_polled::<TorqueCmd>(service, 1))
        .transpose()?;
    Ok(Operator {
        commands,
        status,
        peer,
        warn: RateLimited::default(),
        limit_warn: RateLimited::default(),
    })
}

// Counts heap allocations after warm-up (`allocations_after_warmup`).
runtime::count_allocations!();

fn main() -> ExitCode {
    process_main(topology::CONTROLLER, |proc| {
        let cfg: Cfg = proc.config()?;
        let dist = controller::expected_disturbance(&cfg.waves, cfg.run.seed, &cfg.catamaran);
        let mut stage = ControllerStage::with_operator(
            &cfg.controller,
            &cfg.reference,
            &cfg.operator,
            dist,
            &cfg.platform,
            proc.epoch(),
        )
        .map_err(bad_config)?;
        stage.set_standby(proc.spec().is_standby());
        if let Some(path) = &proc.args().resume {
            let resumed = std::fs::read_to_string(path)
                .map_err(|e| e.to_string())
                .and_then(|t| serde_json::from_str::<PointingResume>(&t).map_err(|e| e.to_string()))
                .and_then(|r| stage.resume_pointing(&r).map(|()| r));
            match resumed {
                Ok(r) => tracing::info!(
                    state = r.state,
                    target_deg = ?r.target_rad.map(f64::to_degrees),
                    "resuming the operator's pointing"
                ),
                Err(e) => tracing::warn!(
                    "--resume {}: {e}: the launch file's pointing instead",
                    path.display()
                ),
            }
        }
        let epoch = proc.epoch();
        let status_service = proc.spec().outputs.get(1).copied().unwrap_or(OP_STATUS);
        // The other chain's torque (the twin controller's output), polled
        // only when the standby chain runs.
        let peer = if cfg.redundancy.standby {
            topology::twin(proc.spec()).and_then(|t| t.outputs.first().copied())
        } else {
            None
        };
        run_stage_with(
            proc,
            &mut stage,
            |s, est: &EstState, now| -> TorqueCmd { s.step(est, now) },
            |node| operator_ports(node, epoch, status_service, peer),
            |s| {
                let (accepted, refused) = s.pointing().totals();
                serde_json::json!({
                    "rejected": s.rejected(),
                    "operator_accepted": accepted,
                    "operator_refused": refused,
                    "reference_limited_cycles": s.pointing().limited().1,
                    "brakes_seen": s.brakes_seen(),
                    "tracking_cycles": s.tracking_cycles().0,
                    "tracked_peer_cycles": s.tracking_cycles().1,
                })
            },
        )
    })
}
