//! `stillwater-sensor`: `hw/raw` → calibration and channel checks →
//! `sense/sample`. See `docs/process-contract.md`; `--help` for the arguments.

use std::process::ExitCode;

use platform::sensors::SensorSpecs;
use runtime::process::{bad_config, process_main};
use runtime::stage::run_stage;
use sensor::{SensorConfig, SensorStage, CHANNEL_NAMES};
use serde::Deserialize;
use shared_types::topology;
use shared_types::{RawHw, SenseSample};

/// The launch-file sections this process needs.
#[derive(Deserialize)]
struct Cfg {
    sensor: SensorConfig,
    sensors: SensorSpecs,
}

// Counts heap allocations after warm-up (`allocations_after_warmup`).
runtime::count_allocations!();

fn main() -> ExitCode {
    process_main(topology::SENSOR, |proc| {
        let cfg: Cfg = proc.config()?;
        let mut stage =
            SensorStage::new(&cfg.sensor, &cfg.sensors, proc.epoch()).map_err(bad_config)?;
        run_stage(
            proc,
            &mut stage,
            |s, raw: &RawHw, now| -> SenseSample { s.step(raw, now) },
            |s| {
                let r = s.rejected_channels();
                serde_json::json!({
                    "channels": CHANNEL_NAMES,
                    "invalid_readings": r.total(),
                    "non_finite": r.non_finite,
                    "out_of_range": r.out_of_range,
                    "stuck": r.stuck,
                    "invalid": r.invalid,
                })
            },
        )
    })
}
