//! The estimator's corrections after its output
//! (`EstimatorStage::settle`): the carrier filter's accelerometer and
//! heading updates and the sensors' verdicts of a cycle wait until after
//! that cycle's estimate, so the chain does not wait for them. Where they
//! run (right after the step, as the lockstep does; at the process's
//! warm-up wake; or, left to it, at the start of the next step) changes
//! nothing that is published, and a cycle's accelerometer reading moves
//! the next estimate, not its own.

use estimator::EstimatorStage;
use launch_config::LaunchConfig;
use launch_lockstep::Chain;
use shared_types::{EstState, HeadingSample, SenseSample};

/// The estimator of the embedded default with its heading source on (so
/// that heading samples are among the inputs), after `warmup` cycles, and
/// the sensor and heading samples of the `n` cycles after.
fn stream(warmup: u64, n: usize) -> (EstimatorStage, Vec<(SenseSample, Option<HeadingSample>)>) {
    let cfg = LaunchConfig::load(None, &["sensors.heading.enabled=true".into()]).unwrap();
    let mut chain = Chain::new(&cfg).unwrap();
    for _ in 0..warmup {
        chain.cycle();
    }
    let est = chain.estimator.clone();
    let samples = (0..n)
        .map(|_| {
            let s = chain.cycle_samples();
            (s.sense, s.heading)
        })
        .collect();
    (est, samples)
}

/// How a replay calls the corrections between two steps.
#[derive(Clone, Copy, Debug)]
enum Settle {
    /// Right after each step, as the lockstep and the process do.
    AfterStep,
    /// Never: the next step, or the next heading sample, makes them.
    Left,
    /// Twice after each step, and again before each heading sample.
    Repeated,
}

fn replay(
    est: &EstimatorStage,
    samples: &[(SenseSample, Option<HeadingSample>)],
    how: Settle,
) -> Vec<EstState> {
    let mut e = est.clone();
    samples
        .iter()
        .map(|(s, h)| {
            let out = e.step(s, s.header.origin_ns);
            match how {
                Settle::AfterStep => e.settle(),
                Settle::Left => {}
                Settle::Repeated => {
                    e.settle();
                    e.settle();
                }
            }
            if let Some(h) = h {
                if let Settle::Repeated = how {
                    e.settle();
                }
                e.heading(h);
            }
            out
        })
        .collect()
}

#[test]
fn where_the_corrections_run_changes_nothing_published() {
    let (est, samples) = stream(3000, 1500);
    let headings = samples.iter().filter(|(_, h)| h.is_some()).count();
    assert!(headings > 5, "the stream has heading samples: {headings}");
    let after = replay(&est, &samples, Settle::AfterStep);
    // the carrier filter is running and heading-aided in this stretch
    assert!(after.iter().any(|e| e.heading_aided != 0));
    for how in [Settle::Left, Settle::Repeated] {
        let other = replay(&est, &samples, how);
        for (k, (a, b)) in after.iter().zip(&other).enumerate() {
            assert_eq!(a, b, "cycle {k} with the corrections {how:?}");
        }
    }
}

#[test]
fn a_cycles_accelerometer_reading_moves_the_next_estimate_not_its_own() {
    let (est, samples) = stream(3000, 3);
    let (s0, s1) = (samples[0].0, samples[1].0);
    // the carrier accelerometer's reading of the first cycle a little
    // different (0.02 m/s² sideways: within the filter's gate)
    let mut s0_moved = s0;
    s0_moved.accel_o[1] += 0.02;
    let (mut a, mut b) = (est.clone(), est.clone());
    let (a0, b0) = (
        a.step(&s0, s0.header.origin_ns),
        b.step(&s0_moved, s0.header.origin_ns),
    );
    // its own cycle's estimate did not wait for the reading's correction
    assert_eq!(a0.theta_o, b0.theta_o);
    assert_eq!(a0.theta, b0.theta);
    a.settle();
    b.settle();
    let (a1, b1) = (
        a.step(&s1, s1.header.origin_ns),
        b.step(&s1, s1.header.origin_ns),
    );
    // the next one has it
    assert_ne!(a1.theta_o, b1.theta_o);
    let d = (0..3)
        .map(|i| (a1.theta_o[i] - b1.theta_o[i]).abs())
        .fold(0.0, f64::max);
    assert!(
        d < 1e-3,
        "a small reading moves the carrier's attitude a little: {d} rad"
    );
}
