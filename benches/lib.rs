//! Fixtures of the benches: a warmed-up chain of the embedded default, one
//! cycle's samples to feed each stage on its own, and a second of sensor
//! samples to replay through the estimator.

use estimator::EstimatorStage;
use launch_config::LaunchConfig;
use launch_lockstep::Chain;
use shared_types::{EstState, HeadingSample, RawHw, SenseSample, TorqueCmd};

/// The samples of one cycle of a warmed-up chain.
pub struct Fixture {
    pub cfg: LaunchConfig,
    pub chain: Chain,
    pub raw: RawHw,
    pub sense: SenseSample,
    pub est: EstState,
    pub torque: TorqueCmd,
}

/// A chain of the embedded default (noisy sensors, waves, catamaran) run for
/// `warmup` cycles, and the samples of its next cycle.
pub fn fixture(warmup: u64) -> Fixture {
    let cfg = LaunchConfig::load(None, &[]).expect("the embedded default loads");
    let mut chain = Chain::new(&cfg).expect("chain");
    for _ in 0..warmup {
        chain.cycle();
    }
    let t = chain.hw.time_ns();
    let (raw, _) = chain.hw.sample(t);
    let sense = chain.sensor.step(&raw, t);
    let est = chain.estimator.step(&sense, t);
    let torque = chain.controller.step(&est, t);
    Fixture {
        cfg,
        chain,
        raw,
        sense,
        est,
        torque,
    }
}

/// The estimator of a chain of the embedded default run for `warmup`
/// cycles, and the sensor samples of the `n` cycles after (with the heading
/// sample each cycle brought, fused after its step and before the next, as
/// the process does): a
/// stretch of the running scenario to replay through copies of it, where a
/// sample repeated would take forward kinematics and the checks the same
/// short way every time.
pub struct SenseStream {
    pub estimator: EstimatorStage,
    pub samples: Vec<(SenseSample, Option<HeadingSample>)>,
}

/// [`SenseStream`] of the embedded default.
pub fn sense_stream(warmup: u64, n: usize) -> SenseStream {
    let mut f = fixture(warmup);
    let estimator = f.chain.estimator.clone();
    let samples = (0..n)
        .map(|_| {
            let s = f.chain.cycle_samples();
            (s.sense, s.heading)
        })
        .collect();
    SenseStream { estimator, samples }
}

/// Advance a sample's header to the next cycle (stages refuse repeats).
pub fn next_cycle<T: shared_types::HasHeader>(s: &mut T) {
    let h = s.header_mut();
    h.seq += 1;
    h.cycle += 1;
    h.origin_ns += shared_types::PERIOD_NS;
    h.stamp_ns += shared_types::PERIOD_NS;
}
