//! `stillwater-sim-hardware`: the clock and the physics of the stack, the
//! simulated winch drives and IMUs behind the hardware seam. See
//! `docs/process-contract.md` and `docs/hardware.md`; `--help` for the
//! arguments.
//!
//! It builds [`SimHardware`] from the launch file and hands it to the tick
//! loop every hardware process shares ([`runtime::tick::run_hardware`]):
//! the wait for the chain, 1 kHz ticks on absolute deadlines for
//! `run.duration_s`, the command drain, deadline and end-to-end accounting,
//! `--resume` from the supervisor's snapshot, the safe state at exit. It
//! exits 0 by itself at the end of the scenario.

use std::process::ExitCode;

use platform::catamaran::CatamaranParams;
use platform::params::PlatformParams;
use platform::sensors::SensorSpecs;
use platform::waves::WaveParams;
use runtime::process::{bad_config, process_main, Process};
use runtime::tick::{run_hardware, scenario_cycles};
use serde::Deserialize;
use shared_types::topology;
use sim_hardware::{
    HardwareConfig, HardwareSetup, InitialState, SimConfig, SimHardware, WinchConfig,
};

/// `[run]`: the keys this process needs.
#[derive(Deserialize)]
struct Run {
    duration_s: f64,
    seed: u64,
    /// Until stopped: the clock ticks until SIGTERM/SIGINT.
    #[serde(default)]
    until_stopped: bool,
}

/// The launch-file sections this process needs (as
/// `LaunchConfig::hardware()` of the launch crate assembles them).
#[derive(Deserialize)]
struct Cfg {
    run: Run,
    platform: PlatformParams,
    waves: WaveParams,
    catamaran: CatamaranParams,
    sensors: SensorSpecs,
    sim: SimConfig,
    winch: WinchConfig,
    initial: InitialState,
}

// Counts heap allocations after warm-up (`allocations_after_warmup`).
runtime::count_allocations!();

fn main() -> ExitCode {
    process_main(topology::SIM_HARDWARE, run)
}

fn run(proc: &Process) -> anyhow::Result<()> {
    let cfg: Cfg = proc.config()?;
    let cycles = if cfg.run.until_stopped {
        u64::MAX
    } else {
        scenario_cycles(cfg.run.duration_s)?
    };
    let setup = HardwareSetup {
        platform: cfg.platform,
        waves: cfg.waves,
        catamaran: cfg.catamaran,
        sensors: cfg.sensors,
        hardware: HardwareConfig {
            sim: cfg.sim,
            winch: cfg.winch,
            initial: cfg.initial,
        },
        seed: cfg.run.seed,
    };
    let mut hw = SimHardware::new(&setup, proc.epoch()).map_err(bad_config)?;
    run_hardware(proc, &mut hw, cycles)
}
