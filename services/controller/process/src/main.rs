//! `stillwater-controller`: `est/state` → the control law (DIGFTSMC, GFTSMC
//! or SMC) tracking the reference → `ctrl/torque`. See
//! `docs/process-contract.md`; `--help` for the arguments.
//!
//! The optional operator set-point (`ctrl/setpoint`) is not subscribed yet:
//! the reference comes from the launch file's `[reference]`.

use std::process::ExitCode;

use controller::{ControllerConfig, ControllerStage, ReferenceConfig};
use platform::params::PlatformParams;
use runtime::process::{bad_config, process_main};
use runtime::stage::run_stage;
use serde::Deserialize;
use shared_types::topology;
use shared_types::{EstState, TorqueCmd};

/// The launch-file sections this process needs.
#[derive(Deserialize)]
struct Cfg {
    controller: ControllerConfig,
    reference: ReferenceConfig,
    platform: PlatformParams,
}

// Counts heap allocations after warm-up (`allocations_after_warmup`).
runtime::count_allocations!();

fn main() -> ExitCode {
    process_main(topology::CONTROLLER, |proc| {
        let cfg: Cfg = proc.config()?;
        let mut stage =
            ControllerStage::new(&cfg.controller, &cfg.reference, &cfg.platform, proc.epoch())
                .map_err(bad_config)?;
        run_stage(
            proc,
            &mut stage,
            |s, est: &EstState, now| -> TorqueCmd { s.step(est, now) },
            |s| serde_json::json!({ "rejected": s.rejected() }),
        )
    })
}
