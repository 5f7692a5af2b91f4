//! What the recording costs per sample: the CDR message of an `EstState`
//! (what the recorder writes: the sample's bytes behind a 4-byte header)
//! against the JSON of the same fields (what a `jsonschema` channel would
//! take, serde's derive at its fastest), and one sample pushed through
//! the whole writer (zstd chunks into a file).
//!
//! `cargo bench -p stillwater-benches --bench recording` (figures in
//! docs/recording.md).

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use recorder::recording::schema::encode;
use recorder::recording::{RunWriter, WriteSettings};
use serde::Serialize;
use shared_types::EstState;

/// `EstState` as a JSON channel would carry it.
#[derive(Serialize)]
struct EstJson {
    seq: u64,
    cycle: u64,
    origin_ns: u64,
    stamp_ns: u64,
    epoch: u32,
    flags: u32,
    theta_rad: [f64; 3],
    omega_p_rad_s: [f64; 3],
    gyro_bias_p_rad_s: [f64; 3],
    gyro_bias_o_rad_s: [f64; 3],
    accel_bias_diff_p_m_s2: [f64; 3],
    theta_o_var_rad2: [f64; 3],
    theta_var_rad2: [f64; 3],
    theta_o_rad: [f64; 3],
    omega_o_rad_s: [f64; 3],
    alpha_o_rad_s2: [f64; 3],
    specific_force_o_m_s2: [f64; 3],
    fk_residual_m: f64,
    fk_iterations: u32,
    sensor_faults: u32,
    sensor_fault_count: u32,
    heading_aided: u32,
}

fn json_of(e: &EstState) -> EstJson {
    let h = &e.header;
    EstJson {
        seq: h.seq,
        cycle: h.cycle,
        origin_ns: h.origin_ns,
        stamp_ns: h.stamp_ns,
        epoch: h.epoch,
        flags: h.flags,
        theta_rad: e.theta,
        omega_p_rad_s: e.omega_p,
        gyro_bias_p_rad_s: e.gyro_bias_p,
        gyro_bias_o_rad_s: e.gyro_bias_o,
        accel_bias_diff_p_m_s2: e.accel_bias_diff_p,
        theta_o_var_rad2: e.theta_o_var,
        theta_var_rad2: e.theta_var,
        theta_o_rad: e.theta_o,
        omega_o_rad_s: e.omega_o,
        alpha_o_rad_s2: e.alpha_o,
        specific_force_o_m_s2: e.specific_force_o,
        fk_residual_m: e.fk_residual_m,
        fk_iterations: e.fk_iterations,
        sensor_faults: e.sensor_faults,
        sensor_fault_count: e.sensor_fault_count,
        heading_aided: e.heading_aided,
    }
}

/// An estimate with the digits of a real one.
fn sample(k: u64) -> EstState {
    let x = k as f64 * 1e-3;
    let mut e = EstState::default();
    e.header.cycle = k;
    e.header.stamp_ns = 1_000_000 * k + 123_457;
    let v = |a: f64| [x.sin() * a, (1.3 * x).cos() * a, (0.7 * x).sin() * a];
    e.theta = v(0.087);
    e.omega_p = v(0.3);
    e.gyro_bias_p = v(8.6e-4);
    e.gyro_bias_o = v(8.6e-4);
    e.accel_bias_diff_p = v(2e-3);
    e.theta_o_var = v(1e-9);
    e.theta_var = v(1e-10);
    e.theta_o = v(0.05);
    e.omega_o = v(0.1);
    e.alpha_o = v(0.4);
    e.specific_force_o = v(0.3);
    e.fk_residual_m = 3.2e-7;
    e.fk_iterations = 2;
    e
}

fn recording(c: &mut Criterion) {
    let e = sample(4321);
    let mut buf = Vec::with_capacity(512);
    c.bench_function("recording: EstState as its CDR message", |b| {
        b.iter(|| {
            encode(black_box(&e), &mut buf);
            black_box(buf.len())
        })
    });
    c.bench_function("recording: EstState as JSON (serde derive)", |b| {
        b.iter(|| {
            buf.clear();
            serde_json::to_writer(&mut buf, &json_of(black_box(&e))).unwrap_or_default();
            black_box(buf.len())
        })
    });
    let dir = std::env::temp_dir().join(format!("sw-bench-rec-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap_or_default();
    let mut w = RunWriter::create(&dir, WriteSettings::default(), Vec::new())
        .unwrap_or_else(|e| panic!("{e}"));
    let mut k = 0u64;
    c.bench_function(
        "recording: one EstState through the writer (zstd chunks, file)",
        |b| {
            b.iter(|| {
                k += 1;
                let s = sample(k);
                let t = k * 1_000_000;
                w.push(&s, t, t).unwrap_or_else(|e| panic!("{e}"));
            })
        },
    );
    drop(w);
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group!(benches, recording);
criterion_main!(benches);
