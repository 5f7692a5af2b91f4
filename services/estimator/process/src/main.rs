//! `stillwater-estimator`: `sense/sample` → attitude EKF and carrier
//! filters → `est/state`. See `docs/process-contract.md`; `--help` for the
//! arguments.

use std::process::ExitCode;

use estimator::{EstimatorConfig, EstimatorStage};
use platform::params::PlatformParams;
use platform::sensors::SensorSpecs;
use runtime::process::{bad_config, process_main};
use runtime::stage::run_stage;
use serde::Deserialize;
use shared_types::topology;
use shared_types::{EstState, SenseSample};

/// The launch-file sections this process needs.
#[derive(Deserialize)]
struct Cfg {
    estimator: EstimatorConfig,
    platform: PlatformParams,
    sensors: SensorSpecs,
}

// Counts heap allocations after warm-up (`allocations_after_warmup`).
runtime::count_allocations!();

fn main() -> ExitCode {
    process_main(topology::ESTIMATOR, |proc| {
        let cfg: Cfg = proc.config()?;
        let mut stage =
            EstimatorStage::new(&cfg.estimator, &cfg.platform, &cfg.sensors, proc.epoch())
                .map_err(bad_config)?;
        run_stage(
            proc,
            &mut stage,
            |s, sample: &SenseSample, now| -> EstState { s.step(sample, now) },
            |s| {
                serde_json::json!({
                    "initialised": s.is_initialised(),
                    "reinits": s.reinits(),
                })
            },
        )
    })
}
