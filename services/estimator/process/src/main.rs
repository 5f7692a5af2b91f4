//! `stillwater-estimator`: `sense/sample` → attitude EKF and carrier
//! filters → `est/state`. See `docs/process-contract.md`; `--help` for the
//! arguments.

use std::process::ExitCode;

use estimator::{EstimatorConfig, EstimatorStage};
use platform::params::PlatformParams;
use platform::sensors::SensorSpecs;
use runtime::ipc::{Input, IpcNode};
use runtime::process::{bad_config, process_main, RateLimited};
use runtime::stage::{run_stage_with, Sidecar};
use serde::Deserialize;
use shared_types::services::{CONTROL_SUBSCRIBER_BUFFER, HW_HEADING};
use shared_types::topology;
use shared_types::{EstState, HeadingSample, Ranges, SenseSample, Validate};

/// The launch-file sections this process needs.
#[derive(Deserialize)]
struct Cfg {
    estimator: EstimatorConfig,
    platform: PlatformParams,
    sensors: SensorSpecs,
    #[serde(default)]
    sensor: Calibration,
}

impl Calibration {
    /// The offsets, none for perfect sensors (`sensors.ideal`, as the
    /// sensor stage does).
    fn offsets(&self, specs: &SensorSpecs) -> [[f64; 3]; 4] {
        if specs.ideal {
            return [[0.0; 3]; 4];
        }
        [
            self.gyro_p_offset,
            self.accel_p_offset,
            self.gyro_o_offset,
            self.accel_o_offset,
        ]
    }
}

/// The IMU offsets of `[sensor]` (the sensor stage removes them; the
/// estimator adds them back to the biases it publishes).
#[derive(Deserialize, Default)]
#[serde(default)]
struct Calibration {
    gyro_p_offset: [f64; 3],
    accel_p_offset: [f64; 3],
    gyro_o_offset: [f64; 3],
    accel_o_offset: [f64; 3],
}

/// What the estimator does between two steps (at the warm-up's wake: off
/// the chain's path): the last step's corrections
/// ([`EstimatorStage::settle`]), then the heading source's samples, polled
/// (they come at the source's rate, a few per second, and wake nobody),
/// fused in the next step's corrections.
struct Heading {
    input: Input<HeadingSample>,
    ranges: Ranges,
    warn: RateLimited,
    rejected: u64,
}

impl Sidecar<EstimatorStage> for Heading {
    fn between_steps(&mut self, stage: &mut EstimatorStage, now_ns: u64) {
        stage.settle();
        let ranges = &self.ranges;
        let mut rejected = 0;
        match self.input.drain_valid(|h| {
            let ok = h.validate(ranges).is_ok();
            rejected += u64::from(!ok);
            ok
        }) {
            Ok(Some(h)) => stage.heading(&h),
            Ok(None) => {}
            Err(e) => {
                if let Some(n) = self.warn.hit(now_ns) {
                    tracing::warn!(count = n, "hw/heading receive failed: {e}");
                }
            }
        }
        if rejected > 0 {
            self.rejected += rejected;
            if let Some(n) = self.warn.hit(now_ns) {
                tracing::warn!(
                    count = n,
                    total = self.rejected,
                    "invalid heading sample refused"
                );
            }
        }
    }
}

fn heading_port(node: &IpcNode) -> anyhow::Result<Heading> {
    Ok(Heading {
        input: node.input_polled::<HeadingSample>(HW_HEADING, CONTROL_SUBSCRIBER_BUFFER)?,
        ranges: Ranges::default(),
        warn: RateLimited::default(),
        rejected: 0,
    })
}

// Counts heap allocations after warm-up (`allocations_after_warmup`).
runtime::count_allocations!();

fn main() -> ExitCode {
    process_main(topology::ESTIMATOR, |proc| {
        let cfg: Cfg = proc.config()?;
        let mut stage =
            EstimatorStage::new(&cfg.estimator, &cfg.platform, &cfg.sensors, proc.epoch())
                .map_err(bad_config)?
                .with_calibration(cfg.sensor.offsets(&cfg.sensors));
        run_stage_with(
            proc,
            &mut stage,
            |s, sample: &SenseSample, now| -> EstState { s.step(sample, now) },
            heading_port,
            |s| {
                serde_json::json!({
                    "initialised": s.is_initialised(),
                    "reinits": s.reinits(),
                })
            },
        )
    })
}
