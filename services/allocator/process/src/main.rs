//! `stillwater-allocator`: `ctrl/torque` → tension distribution within the
//! cable bounds → `hw/winch-cmd`. See `docs/process-contract.md`; `--help`
//! for the arguments.

use std::process::ExitCode;

use allocator::{AllocatorConfig, AllocatorStage};
use platform::params::PlatformParams;
use runtime::process::{bad_config, process_main};
use runtime::stage::run_stage;
use serde::Deserialize;
use shared_types::topology;
use shared_types::{TorqueCmd, WinchCmd};

/// The launch-file sections this process needs.
#[derive(Deserialize)]
struct Cfg {
    allocator: AllocatorConfig,
    platform: PlatformParams,
}

// Counts heap allocations after warm-up (`allocations_after_warmup`).
runtime::count_allocations!();

fn main() -> ExitCode {
    process_main(topology::ALLOCATOR, |proc| {
        let cfg: Cfg = proc.config()?;
        let mut stage =
            AllocatorStage::new(&cfg.allocator, &cfg.platform, proc.epoch()).map_err(bad_config)?;
        run_stage(
            proc,
            &mut stage,
            |s, torque: &TorqueCmd, now| -> WinchCmd { s.step(torque, now) },
            |s| {
                serde_json::json!({
                    "saturated_count": s.saturated_count(),
                    "rejected_count": s.rejected_count(),
                })
            },
        )
    })
}
