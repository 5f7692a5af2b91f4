//! Criterion benches: each stage's `step`, the estimator's over a second of
//! the running scenario, the forward kinematics, one full lockstep cycle
//! and a whole 15 s scenario.
//!
//! `cargo bench -p stillwater-benches` (figures in docs/BENCHMARKS.md).

use std::hint::black_box;
use std::time::{Duration, Instant};

use allocator::{AllocatorConfig, AllocatorStage, Method};
use controller::{ControllerConfig, ControllerStage, Kind};
use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use estimator::EstimatorStage;
use platform::geometry::Geometry;
use platform::kinematics::{forward_kinematics, FkOptions};
use platform::v3;
use sensor::SensorStage;
use shared_types::PERIOD_NS;
use sim_hardware::SimHardware;
use stillwater_benches::{fixture, next_cycle, sense_stream};

fn stages(c: &mut Criterion) {
    let f = fixture(3000);
    let cfg = &f.cfg;

    c.bench_function(
        "sim-hardware: 1 ms of plant (10 RK4 sub-steps) + sample",
        |b| {
            let mut hw = SimHardware::new(&cfg.hardware(), 1).unwrap();
            b.iter(|| {
                let t = hw.time_ns() + PERIOD_NS;
                hw.advance_to(t);
                black_box(hw.sample(t));
            })
        },
    );

    c.bench_function("sensor: step", |b| {
        let mut s = SensorStage::new(&cfg.sensor, &cfg.sensors, 1).unwrap();
        let mut raw = f.raw;
        b.iter(|| {
            next_cycle(&mut raw);
            black_box(s.step(&raw, raw.header.origin_ns));
        })
    });

    c.bench_function("estimator: step (EKF + forward kinematics)", |b| {
        let mut e = EstimatorStage::new(&cfg.estimator, &cfg.platform, &cfg.sensors, 1).unwrap();
        let mut s = f.sense;
        b.iter(|| {
            next_cycle(&mut s);
            black_box(e.step(&s, s.header.origin_ns));
        })
    });

    let st = sense_stream(3000, 1000);
    c.bench_function("estimator: 1000 steps of the running scenario", |b| {
        b.iter_batched_ref(
            || st.estimator.clone(),
            |e| {
                for (s, h) in &st.samples {
                    black_box(e.step(s, s.header.origin_ns));
                    e.settle();
                    if let Some(h) = h {
                        e.heading(h);
                    }
                }
            },
            BatchSize::SmallInput,
        )
    });
    // What the chain waits for: the steps alone, each one's corrections
    // (`settle`, which the process runs in the slack) and the heading
    // samples untimed. Each step's clock reading adds about 20 ns.
    c.bench_function(
        "estimator: the same 1000 steps, the outputs alone (corrections untimed)",
        |b| {
            b.iter_custom(|iters| {
                let mut took = Duration::ZERO;
                for _ in 0..iters {
                    let mut e = st.estimator.clone();
                    for (s, h) in &st.samples {
                        let t0 = Instant::now();
                        black_box(e.step(s, s.header.origin_ns));
                        took += t0.elapsed();
                        e.settle();
                        if let Some(h) = h {
                            e.heading(h);
                        }
                    }
                }
                took
            })
        },
    );

    for kind in Kind::ALL {
        c.bench_function(&format!("controller: {} step", kind.name()), |b| {
            let cc = ControllerConfig {
                kind,
                ..cfg.controller.clone()
            };
            let mut ctl = ControllerStage::new(&cc, &cfg.reference, &cfg.platform, 1).unwrap();
            let mut est = f.est;
            b.iter(|| {
                next_cycle(&mut est);
                black_box(ctl.step(&est, est.header.origin_ns));
            })
        });
    }

    for method in [Method::NullSpace, Method::Eq52] {
        c.bench_function(&format!("allocator: {method:?} step"), |b| {
            let mut a = AllocatorStage::new(&AllocatorConfig { method }, &cfg.platform, 1).unwrap();
            let mut t = f.torque;
            b.iter(|| {
                next_cycle(&mut t);
                black_box(a.step(&t, t.header.origin_ns));
            })
        });
    }

    c.bench_function("forward kinematics from the last estimate", |b| {
        let g = Geometry::new(&cfg.platform);
        let theta = v3(f.est.theta);
        let lengths = f.sense.cable_len;
        let start = theta + nalgebra::Vector3::repeat(1e-4);
        b.iter(|| {
            black_box(forward_kinematics(
                &g,
                black_box(&lengths),
                &start,
                &FkOptions::default(),
            ))
        })
    });
}

fn lockstep(c: &mut Criterion) {
    c.bench_function("lockstep: one 1 ms cycle of all five stages", |b| {
        let mut f = fixture(1000);
        b.iter(|| black_box(f.chain.cycle()))
    });
    let mut g = c.benchmark_group("scenario");
    g.sample_size(10);
    g.bench_function("lockstep: 15 s scenario end to end", |b| {
        let cfg = launch_config::LaunchConfig::load(None, &[]).unwrap();
        b.iter(|| black_box(launch_lockstep::run(&cfg, |_| {}).unwrap()))
    });
    g.finish();
}

criterion_group!(benches, stages, lockstep);
criterion_main!(benches);
