//! The lockstep simulator: the five stage structs chained in one thread, in
//! the same order and with the same sample types as the processes, on a
//! simulated clock. Deterministic: the same configuration gives a
//! bit-identical trace. The simulated hardware is driven through the
//! hardware seam ([`Hardware`]), as the hardware process's tick loop drives
//! it.

use allocator::AllocatorStage;
use controller::ControllerStage;
use estimator::EstimatorStage;
use sensor::SensorStage;
use shared_types::hardware::{Arrival, Hardware, Tick};
use shared_types::{
    EstState, HeadingSample, RawHw, SenseSample, TorqueCmd, Truth, WinchCmd, PERIOD_NS,
};
use sim_hardware::SimHardware;

use launch_config::LaunchConfig;
use recorder::record;
use recorder::trace::TraceRow;

pub mod calibrate;

/// Each stage of `cfg` as its process builds it, with `epoch`.
pub mod build {
    use super::*;

    pub fn sensor(cfg: &LaunchConfig, epoch: u32) -> anyhow::Result<SensorStage> {
        Ok(SensorStage::new(&cfg.sensor, &cfg.sensors, epoch)?)
    }

    pub fn estimator(cfg: &LaunchConfig, epoch: u32) -> anyhow::Result<EstimatorStage> {
        Ok(
            EstimatorStage::new(&cfg.estimator, &cfg.platform, &cfg.sensors, epoch)?
                .with_calibration(cfg.sensor.for_specs(&cfg.sensors).imu_offsets()),
        )
    }

    pub fn controller(cfg: &LaunchConfig, epoch: u32) -> anyhow::Result<ControllerStage> {
        Ok(ControllerStage::with_operator(
            &cfg.controller,
            &cfg.reference,
            &cfg.operator,
            cfg.expected_disturbance(),
            &cfg.platform,
            epoch,
        )?)
    }

    pub fn allocator(cfg: &LaunchConfig, epoch: u32) -> anyhow::Result<AllocatorStage> {
        Ok(AllocatorStage::new(&cfg.allocator, &cfg.platform, epoch)?)
    }
}

/// Every sample of `s` into the recording `w`, each logged and published
/// at its stamp on `clock` (in lockstep every stamp is the cycle's time).
pub fn record(
    w: &mut recorder::recording::RunWriter,
    clock: &recorder::recording::Clock,
    s: &Samples,
) -> Result<(), recorder::recording::write::WriteError> {
    fn one<T: recorder::recording::Recorded>(
        w: &mut recorder::recording::RunWriter,
        clock: &recorder::recording::Clock,
        x: &T,
    ) -> Result<(), recorder::recording::write::WriteError> {
        let t = clock.unix_ns(x.header().stamp_ns);
        w.push(x, t, t)
    }
    one(w, clock, &s.raw)?;
    one(w, clock, &s.truth)?;
    if let Some(h) = &s.heading {
        one(w, clock, h)?;
    }
    one(w, clock, &s.sense)?;
    one(w, clock, &s.est)?;
    one(w, clock, &s.torque)?;
    one(w, clock, &s.cmd)
}

/// The five stages of one run.
pub struct Chain {
    pub hw: SimHardware,
    pub sensor: SensorStage,
    pub estimator: EstimatorStage,
    pub controller: ControllerStage,
    pub allocator: AllocatorStage,
    delay_ns: u64,
}

/// Every sample of one cycle, as the processes publish them.
#[derive(Debug, Clone, Copy)]
pub struct Samples {
    pub raw: RawHw,
    /// A heading sample that came in this cycle (fused in the next
    /// cycle's corrections).
    pub heading: Option<HeadingSample>,
    pub truth: Truth,
    pub sense: SenseSample,
    pub est: EstState,
    pub torque: TorqueCmd,
    pub cmd: WinchCmd,
}

/// Counters of a lockstep run.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct SimCounters {
    pub cycles: u64,
    pub commands_rejected: u64,
    pub tension_saturated: u64,
    pub controller_rejected: u64,
}

impl Chain {
    /// Build every stage of `cfg` (epoch 1 for all: one lockstep run).
    pub fn new(cfg: &LaunchConfig) -> anyhow::Result<Self> {
        let epoch = 1;
        Ok(Chain {
            hw: SimHardware::new(&cfg.hardware(), epoch)?,
            sensor: build::sensor(cfg, epoch)?,
            estimator: build::estimator(cfg, epoch)?,
            controller: build::controller(cfg, epoch)?,
            allocator: build::allocator(cfg, epoch)?,
            delay_ns: u64::from(cfg.sim.command_delay_us) * 1000,
        })
    }

    /// One 1 ms cycle: sample, sense, estimate, control, allocate, apply
    /// (after the configured transport delay), integrate to the next tick.
    pub fn cycle(&mut self) -> TraceRow {
        self.cycle_with(|controller, est, t| controller.step(est, t))
    }

    /// [`Chain::cycle`] with the torque of `control`, handed the chain's own
    /// controller, the estimate and the time: another controller may take
    /// the loop (a restart), or both may be stepped on the same estimate.
    pub fn cycle_with(
        &mut self,
        control: impl FnOnce(&mut ControllerStage, &EstState, u64) -> TorqueCmd,
    ) -> TraceRow {
        let s = self.step(control);
        record::row(&s.truth, &s.est, &s.torque, &s.cmd)
    }

    /// [`Chain::cycle`], returning every sample of the cycle.
    pub fn cycle_samples(&mut self) -> Samples {
        self.step(|controller, est, t| controller.step(est, t))
    }

    /// [`Chain::cycle`], returning the raw readings and the estimate of
    /// the cycle (for a calibration).
    pub fn cycle_raw(&mut self) -> (RawHw, EstState) {
        let s = self.step(|controller, est, t| controller.step(est, t));
        (s.raw, s.est)
    }

    /// One 1 ms cycle in which the whole chain stalls (the host ran none
    /// of the four stages): the hardware samples and integrates, and no
    /// command comes. After the stall the stages run on the newest sample,
    /// as the processes do.
    pub fn stall_cycle(&mut self) {
        let t = self.hw.time_ns();
        let _ = self.hw.read(Tick {
            cycle: t / PERIOD_NS,
            now_ns: t,
        });
        let _ = self.hw.heading();
        self.hw.hold_until(t + PERIOD_NS);
    }

    fn step(
        &mut self,
        control: impl FnOnce(&mut ControllerStage, &EstState, u64) -> TorqueCmd,
    ) -> Samples {
        // The hardware seam, as the process's tick loop drives it, on the
        // simulated clock: scenario time and header time are one.
        let t = self.hw.time_ns();
        let raw = self.hw.read(Tick {
            cycle: t / PERIOD_NS,
            now_ns: t,
        });
        // The ground truth, which only a simulation has, for the trace.
        let truth = self.hw.truth(raw.header);
        // a heading sample goes to the estimator as its process polls it:
        // after the cycle it came in, fused in the next one's corrections
        let heading = self.hw.heading();
        let sense = self.sensor.step(&raw, t);
        let est = self.estimator.step(&sense, t);
        // between two steps, as its process does: the step's corrections,
        // then the heading sample
        self.estimator.settle();
        if let Some(h) = heading {
            self.estimator.heading(&h);
        }
        let torque = control(&mut self.controller, &est, t);
        let cmd = self.allocator.step(&torque, t);
        let t_apply = t + self.delay_ns;
        // A refused command leaves the drives as they were (and is counted).
        let _ = self.hw.write(
            &cmd,
            Arrival {
                t_ns: t_apply,
                now_ns: t_apply,
                chain: shared_types::topology::Chain::Primary,
            },
        );
        self.hw.hold_until(t + PERIOD_NS);
        Samples {
            raw,
            heading,
            truth,
            sense,
            est,
            torque,
            cmd,
        }
    }

    /// The counters so far.
    pub fn counters(&self, cycles: u64) -> SimCounters {
        SimCounters {
            cycles,
            commands_rejected: self.hw.counters().commands_rejected,
            tension_saturated: self.allocator.saturated_count(),
            controller_rejected: self.controller.rejected(),
        }
    }
}

/// Run the scenario of `cfg` to its end; `on_progress` is called every
/// 1000 cycles with the cycles done.
pub fn run(
    cfg: &LaunchConfig,
    on_progress: impl FnMut(u64),
) -> anyhow::Result<(Vec<TraceRow>, SimCounters)> {
    run_with(cfg, on_progress, |_| Ok(()))
}

/// [`run`], handing `on_cycle` every sample of each cycle (a recording);
/// stops at its first error.
pub fn run_with(
    cfg: &LaunchConfig,
    mut on_progress: impl FnMut(u64),
    mut on_cycle: impl FnMut(&Samples) -> anyhow::Result<()>,
) -> anyhow::Result<(Vec<TraceRow>, SimCounters)> {
    let mut chain = Chain::new(cfg)?;
    let n = cfg.cycles();
    let mut rows = Vec::with_capacity(n as usize);
    for k in 0..n {
        let s = chain.step(|controller, est, t| controller.step(est, t));
        on_cycle(&s)?;
        rows.push(record::row(&s.truth, &s.est, &s.torque, &s.cmd));
        if (k + 1) % 1000 == 0 {
            on_progress(1000);
        }
    }
    Ok((rows, chain.counters(n)))
}
