use super::*;
use approx::assert_relative_eq;
use proptest::prelude::*;
use shared_types::Validate;

fn specs() -> SensorSpecs {
    SensorSpecs::default()
}

fn ideal() -> SensorSpecs {
    SensorSpecs {
        ideal: true,
        ..Default::default()
    }
}

fn stage_with(cfg: &SensorConfig, specs: &SensorSpecs) -> SensorStage {
    SensorStage::new(cfg, specs, 4).unwrap()
}

fn stage() -> SensorStage {
    stage_with(&SensorConfig::default(), &specs())
}

/// A plausible reading; `k` varies it slightly so that noisy channels are
/// not stuck.
fn raw(k: u64) -> RawHw {
    let e = k as f64 * 1e-5;
    RawHw {
        header: Header {
            seq: k,
            cycle: k,
            origin_ns: k * 1000,
            stamp_ns: k * 1000 + 5,
            epoch: 1,
            flags: 0,
        },
        gyro_p: [0.01 + e, -0.02 + 2.0 * e, 0.03 - e],
        accel_p: [0.1 + e, -0.2 - e, 9.8 - e],
        gyro_o: [0.001 - e, 0.002 + e, -0.003 + 3.0 * e],
        accel_o: [0.05 - e, 0.1 + e, 9.81 + e],
        cable_len: [0.41 + e, 0.412 - e, 0.409 + e, 0.411 - e],
        tension_meas: [100.0; 4],
        stale: 0,
        _pad: 0,
    }
}

fn all_finite(s: &SenseSample) -> bool {
    s.gyro_p
        .iter()
        .chain(&s.accel_p)
        .chain(&s.gyro_o)
        .chain(&s.accel_o)
        .chain(&s.cable_len)
        .all(|x| x.is_finite())
}

/// Set value `v` on axis `axis` of channel `ch` (bit index).
fn set(r: &mut RawHw, ch: usize, axis: usize, v: f64) {
    match ch {
        0 => r.gyro_p[axis] = v,
        1 => r.accel_p[axis] = v,
        2 => r.gyro_o[axis] = v,
        3 => r.accel_o[axis] = v,
        _ => r.cable_len[ch - 4] = v,
    }
}

fn get(s: &SenseSample, ch: usize) -> Vec<f64> {
    match ch {
        0 => s.gyro_p.to_vec(),
        1 => s.accel_p.to_vec(),
        2 => s.gyro_o.to_vec(),
        3 => s.accel_o.to_vec(),
        _ => vec![s.cable_len[ch - 4]],
    }
}

#[test]
fn config_defaults_serde_and_validation() {
    let d = SensorConfig::default();
    assert_eq!(d.stuck_cycles, 50);
    assert_eq!(d.gyro_p_scale, [1.0; 3]);
    assert_eq!(d.encoder_offset_m, [0.0; 4]);
    let c: SensorConfig =
        toml::from_str("stuck_cycles = 20\ngyro_o_offset = [0.1, 0.0, 0.0]").unwrap();
    assert_eq!(c.stuck_cycles, 20);
    assert_eq!(c.gyro_o_offset, [0.1, 0.0, 0.0]);
    assert_eq!(c.accel_p_scale, [1.0; 3]);
    assert!(toml::from_str::<SensorConfig>("stuck = 3").is_err());
    let back: SensorConfig = toml::from_str(&toml::to_string(&c).unwrap()).unwrap();
    assert_eq!(back, c);

    let bad = |c: SensorConfig| {
        let ConfigError::Param(e) = SensorStage::new(&c, &specs(), 0).unwrap_err();
        e.key
    };
    assert_eq!(
        bad(SensorConfig {
            accel_o_scale: [1.0, 0.0, 1.0],
            ..d.clone()
        }),
        "sensor.accel_o_scale"
    );
    assert_eq!(
        bad(SensorConfig {
            gyro_p_offset: [f64::NAN, 0.0, 0.0],
            ..d.clone()
        }),
        "sensor.gyro_p_offset"
    );
    assert_eq!(
        bad(SensorConfig {
            encoder_offset_m: [0.0, 0.0, f64::INFINITY, 0.0],
            ..d.clone()
        }),
        "sensor.encoder_offset_m"
    );
    assert_eq!(
        bad(SensorConfig {
            stuck_cycles: 1,
            ..d.clone()
        }),
        "sensor.stuck_cycles"
    );
    let mut sp = specs();
    sp.carrier_gyro.full_scale = -1.0;
    let ConfigError::Param(e) = SensorStage::new(&d, &sp, 0).unwrap_err();
    assert_eq!(e.key, "sensors.carrier_gyro.full_scale");
}

#[test]
fn good_readings_pass_and_header_is_derived() {
    let mut s = stage();
    for k in 0..5 {
        let out = s.step(&raw(k), 777 + k);
        assert_eq!(out.valid, CH_ALL);
        assert_eq!(out.header.flags, 0);
        assert_eq!(out.header.seq, k);
        assert_eq!(out.header.epoch, 4);
        assert_eq!(out.header.stamp_ns, 777 + k);
        assert_eq!(out.header.origin_ns, k * 1000);
        assert_eq!(out.header.cycle, k);
        assert_eq!(out.gyro_p, raw(k).gyro_p);
        assert_eq!(out.cable_len, raw(k).cable_len);
        assert!(out.validate(&Ranges::default()).is_ok());
    }
    assert_eq!(s.rejected_channels().total(), 0);
    // upstream flags travel
    let mut r = raw(9);
    r.header.flags = shared_types::FLAG_BRAKED;
    assert_eq!(s.step(&r, 0).header.flags, shared_types::FLAG_BRAKED);
}

#[test]
fn calibration_is_applied_per_axis() {
    let cfg = SensorConfig {
        gyro_p_scale: [1.01, 0.99, -1.0],
        gyro_p_offset: [0.001, -0.002, 0.003],
        accel_o_scale: [2.0, 1.0, 0.5],
        accel_o_offset: [0.1, 0.2, 0.3],
        encoder_offset_m: [0.01, -0.01, 0.0, 0.02],
        ..Default::default()
    };
    let mut s = stage_with(&cfg, &specs());
    let r = raw(1);
    let out = s.step(&r, 0);
    assert_eq!(out.valid, CH_ALL);
    for i in 0..3 {
        assert_relative_eq!(
            out.gyro_p[i],
            (r.gyro_p[i] - cfg.gyro_p_offset[i]) * cfg.gyro_p_scale[i]
        );
        assert_relative_eq!(
            out.accel_o[i],
            (r.accel_o[i] - cfg.accel_o_offset[i]) * cfg.accel_o_scale[i]
        );
        assert_eq!(out.accel_p[i], r.accel_p[i]);
    }
    for i in 0..4 {
        assert_relative_eq!(out.cable_len[i], r.cable_len[i] - cfg.encoder_offset_m[i]);
    }
}

#[test]
fn each_bad_channel_is_flagged_held_and_counted() {
    for ch in 0..N_CHANNELS {
        let axes = if ch < 4 { 3 } else { 1 };
        for axis in 0..axes {
            for (v, flag) in [
                (f64::NAN, FLAG_NON_FINITE),
                (f64::INFINITY, FLAG_NON_FINITE),
                (f64::NEG_INFINITY, FLAG_NON_FINITE),
                (1e300, FLAG_OUT_OF_RANGE),
                (-1e300, FLAG_OUT_OF_RANGE),
                (f64::MAX, FLAG_OUT_OF_RANGE),
            ] {
                let mut s = stage();
                let good = s.step(&raw(0), 0);
                let mut r = raw(1);
                set(&mut r, ch, axis, v);
                let out = s.step(&r, 1);
                let bit = 1u32 << ch;
                assert_eq!(out.valid, CH_ALL & !bit, "ch {ch} axis {axis} v {v}");
                assert_eq!(out.header.flags, flag, "ch {ch} axis {axis} v {v}");
                assert!(all_finite(&out));
                assert!(out.validate(&Ranges::default()).is_ok());
                // the bad channel holds its last valid value, the others are fresh
                assert_eq!(get(&out, ch), get(&good, ch));
                let other = (ch + 1) % N_CHANNELS;
                let mut fresh = raw(1);
                set(&mut fresh, ch, axis, 0.0);
                let fresh_out = stage().step(&fresh, 0);
                assert_eq!(get(&out, other), get(&fresh_out, other));
                let rc = s.rejected_channels();
                assert_eq!(rc.invalid[ch], 1);
                assert_eq!(rc.total(), 1);
                if flag == FLAG_NON_FINITE {
                    assert_eq!(rc.non_finite[ch], 1);
                } else {
                    assert_eq!(rc.out_of_range[ch], 1);
                }
                // recovery: the next good reading is valid again
                let out = s.step(&raw(2), 2);
                assert_eq!(out.valid, CH_ALL);
                assert_eq!(out.header.flags, 0);
            }
        }
    }
}

#[test]
fn bad_channel_without_history_reads_zero() {
    let mut s = stage();
    let mut r = raw(0);
    r.gyro_o[1] = f64::NAN;
    r.cable_len[2] = -0.1;
    let out = s.step(&r, 0);
    assert_eq!(out.gyro_o, [0.0; 3]);
    assert_eq!(out.cable_len[2], 0.0);
    assert_eq!(out.valid, CH_ALL & !CH_GYRO_O & !(CH_ENCODER_0 << 2));
    assert_eq!(out.header.flags, FLAG_NON_FINITE | FLAG_OUT_OF_RANGE);
}

#[test]
fn full_scale_saturation_is_out_of_range() {
    let sp = specs();
    let fs_g = sp.platform_gyro.full_scale;
    let fs_a = sp.carrier_accel.full_scale;
    let mut s = stage();
    let mut r = raw(0);
    r.gyro_p[2] = -fs_g; // exactly at full scale: the reading saturated
    r.accel_o[0] = fs_a;
    let out = s.step(&r, 0);
    assert_eq!(out.valid, CH_ALL & !CH_GYRO_P & !CH_ACCEL_O);
    assert_eq!(out.header.flags, FLAG_OUT_OF_RANGE);
    assert_eq!(s.rejected_channels().out_of_range[0], 1);
    assert_eq!(s.rejected_channels().out_of_range[3], 1);
    // just below full scale is a measurement
    let mut r = raw(1);
    r.gyro_p[2] = -fs_g * (1.0 - 1e-9);
    r.accel_o[0] = fs_a * (1.0 - 1e-9);
    let out = s.step(&r, 1);
    assert_eq!(out.valid, CH_ALL);
    assert!(out.validate(&Ranges::default()).is_ok());
}

#[test]
fn calibrated_values_beyond_the_downstream_ranges_are_out_of_range() {
    // a scale that takes a legal raw reading beyond the validator's 35 rad/s
    let cfg = SensorConfig {
        gyro_o_scale: [1.2, 1.0, 1.0],
        ..Default::default()
    };
    let mut s = stage_with(&cfg, &specs());
    let mut r = raw(0);
    r.gyro_o[0] = 30.0;
    let out = s.step(&r, 0);
    assert_eq!(out.valid, CH_ALL & !CH_GYRO_O);
    assert!(out.validate(&Ranges::default()).is_ok());
}

#[test]
fn cable_length_range() {
    for (l, ok) in [
        (0.0, false),
        (-1e-9, false),
        (1e-9, true),
        (2.0, true),
        (2.0 + 1e-9, false),
    ] {
        let mut s = stage();
        let mut r = raw(0);
        r.cable_len[3] = l;
        let out = s.step(&r, 0);
        assert_eq!(out.valid & (CH_ENCODER_0 << 3) != 0, ok, "length {l}");
        assert_eq!(out.header.flags == FLAG_OUT_OF_RANGE, !ok, "length {l}");
    }
}

#[test]
fn stuck_noisy_channel_is_flagged() {
    let mut s = stage(); // default specs: noisy IMUs, noise-free encoders
    let sp = specs();
    let per_sample = |a: &platform::sensors::ImuAxisSpec| a.noise_density / 1e-3f64.sqrt();
    let n = stuck_after(
        per_sample(&sp.platform_accel),
        sp.platform_accel.resolution,
        50,
    ) as u64;
    let n_gyro = stuck_after(
        per_sample(&sp.platform_gyro),
        sp.platform_gyro.resolution,
        50,
    );
    // the data sheet makes 6 repeats a fault: found in 6 ms, not 50
    assert_eq!((n, n_gyro), (6, 6));
    let frozen = raw(0).accel_p;
    for k in 0..n + 3 {
        let mut r = raw(k);
        r.accel_p = frozen;
        let out = s.step(&r, k);
        if k + 1 < n {
            assert_eq!(out.valid, CH_ALL, "cycle {k}");
            assert_eq!(out.header.flags, 0, "cycle {k}");
        } else {
            // the reading has been identical for n cycles
            assert_eq!(out.valid, CH_ALL & !CH_ACCEL_P, "cycle {k}");
            assert_eq!(out.header.flags, FLAG_STUCK, "cycle {k}");
            assert!(all_finite(&out));
        }
    }
    assert_eq!(s.rejected_channels().stuck[1], 4);
    assert_eq!(s.rejected_channels().total_stuck(), 4);
    // one changed reading clears it
    let out = s.step(&raw(1000), 1000);
    assert_eq!(out.valid, CH_ALL);

    // a single frozen axis is enough
    let mut s = stage();
    for k in 0..n {
        let mut r = raw(k);
        r.gyro_p[1] = 0.5;
        let out = s.step(&r, k);
        assert_eq!(out.valid & CH_GYRO_P == 0, k + 1 == n, "cycle {k}");
    }
}

#[test]
fn ideal_or_noise_free_sensors_are_never_stuck() {
    // ideal sensors: a platform at rest reads exactly the same forever
    let mut s = stage_with(&SensorConfig::default(), &ideal());
    let r = raw(0);
    for k in 0..500 {
        let out = s.step(&r, k);
        assert_eq!(out.valid, CH_ALL, "cycle {k}");
        assert_eq!(out.header.flags, 0);
    }
    assert_eq!(s.rejected_channels().total(), 0);

    // default specs: the encoders have no noise, so they may repeat...
    let mut s = stage();
    let len = raw(0).cable_len;
    for k in 0..200 {
        let mut r = raw(k);
        r.cable_len = len;
        assert_eq!(s.step(&r, k).valid, CH_ALL, "cycle {k}");
    }
    // ...but noisy encoders may not
    let mut sp = specs();
    sp.encoder.noise_m = 1e-5;
    let mut s = stage_with(&SensorConfig::default(), &sp);
    let mut last = CH_ALL;
    for k in 0..stuck_after(1e-5, sp.encoder.resolution_m, 50) as u64 {
        let mut r = raw(k);
        r.cable_len[1] = len[1];
        last = s.step(&r, k).valid;
    }
    assert_eq!(last, CH_ALL & !(CH_ENCODER_0 << 1));

    // stuck_cycles = 0 switches the detector off
    let cfg = SensorConfig {
        stuck_cycles: 0,
        ..Default::default()
    };
    let mut s = stage_with(&cfg, &specs());
    for k in 0..200 {
        assert_eq!(s.step(&raw(0), k).valid, CH_ALL);
    }
}

#[test]
fn the_stuck_count_follows_the_data_sheet() {
    // a fine resolution under much noise: the floor of 3
    assert_eq!(stuck_after(1.0, 1e-9, 50), 3);
    assert_eq!(stuck_after(1.0, 0.0, 50), 3);
    // coarser: more repeats needed, never beyond the cap
    let (a, b) = (stuck_after(1.0, 0.01, 50), stuck_after(1.0, 0.3, 50));
    assert!(3 < a && a < b && b <= 50, "{a} {b}");
    // a live axis then repeats that often less than once in 1e13 cycles
    let p = 0.3 / (2.0 * std::f64::consts::PI.sqrt());
    assert!(p.powi(b as i32 - 1) <= 1e-13 && p.powi(b as i32 - 2) > 1e-13);
    // quieter than its resolution: the cap; no noise or cap 0: never
    assert_eq!(stuck_after(1.0, 10.0, 50), 50);
    assert_eq!(stuck_after(0.0, 1e-5, 50), 0);
    assert_eq!(stuck_after(1.0, 1e-5, 0), 0);
    assert_eq!(stuck_after(1.0, 1e-9, 2), 2);
}

#[test]
fn a_sensor_that_delivers_nothing_new_goes_silent() {
    let n = SensorConfig::default().silent_cycles as u64;
    assert_eq!(n, 3);
    let mut s = stage();
    let held = raw(10);
    for k in 0..20u64 {
        let mut r = raw(k);
        if k >= 10 {
            // the carrier gyro stopped at cycle 10: the hardware holds its
            // last reading and says so
            r.gyro_o = held.gyro_o;
            r.stale = CH_GYRO_O;
        }
        let out = s.step(&r, k);
        let silent = k >= 10 + n - 1;
        assert_eq!(out.valid & CH_GYRO_O == 0, silent, "cycle {k}");
        assert_eq!(out.header.flags & FLAG_SILENT != 0, silent, "cycle {k}");
        // a held reading is not a stuck one
        assert_eq!(out.header.flags & FLAG_STUCK, 0, "cycle {k}");
        assert!(all_finite(&out));
    }
    assert_eq!(s.rejected_channels().silent[2], 20 - (10 + n - 1));
    assert_eq!(s.rejected_channels().total_silent(), 20 - (10 + n - 1));
    // a new reading: live again
    let out = s.step(&raw(20), 20);
    assert_eq!(out.valid, CH_ALL);
    // a sample skipped now and then is no fault
    let mut s = stage();
    for k in 0..100u64 {
        let mut r = raw(k);
        if k % 7 < n - 1 {
            r.stale = CH_ALL;
        }
        assert_eq!(s.step(&r, k).valid, CH_ALL, "cycle {k}");
    }
    // silent_cycles = 0 switches the detector off
    let cfg = SensorConfig {
        silent_cycles: 0,
        ..Default::default()
    };
    let mut s = stage_with(&cfg, &specs());
    for k in 0..50 {
        let mut r = raw(k);
        r.stale = CH_ALL;
        assert_eq!(s.step(&r, k).valid, CH_ALL);
    }
    let bad = SensorConfig {
        silent_cycles: 5000,
        ..Default::default()
    };
    assert!(SensorStage::new(&bad, &specs(), 1).is_err());
}

fn any_reading() -> impl Strategy<Value = f64> {
    prop_oneof![
        proptest::num::f64::ANY,
        -40.0f64..40.0,
        -200.0f64..200.0,
        Just(f64::NAN),
        Just(0.0),
    ]
}

fn any_raw() -> impl Strategy<Value = RawHw> {
    (
        proptest::collection::vec(any_reading(), 20),
        any::<u64>(),
        any::<u32>(),
    )
        .prop_map(|(v, seq, flags)| RawHw {
            header: Header {
                seq,
                cycle: seq,
                origin_ns: seq,
                stamp_ns: seq,
                epoch: flags,
                // upstream flags other than the ones this stage sets
                flags: flags & !(FLAG_NON_FINITE | FLAG_OUT_OF_RANGE | FLAG_STUCK),
            },
            gyro_p: [v[0], v[1], v[2]],
            accel_p: [v[3], v[4], v[5]],
            gyro_o: [v[6], v[7], v[8]],
            accel_o: [v[9], v[10], v[11]],
            cable_len: [v[12], v[13], v[14], v[15]],
            tension_meas: [v[16], v[17], v[18], v[19]],
            stale: flags.rotate_left(7) & CH_ALL,
            _pad: 0,
        })
}

proptest! {
    /// raw = value / scale + offset → the stage gives the value back.
    #[test]
    fn calibration_round_trips(
        value in proptest::array::uniform3(-10.0f64..10.0),
        scale in proptest::array::uniform3(0.5f64..1.5),
        offset in proptest::array::uniform3(-1.0f64..1.0),
        len in 0.05f64..1.9,
        enc_off in -0.05f64..0.05,
    ) {
        let cfg = SensorConfig {
            gyro_o_scale: scale,
            gyro_o_offset: offset,
            accel_p_scale: scale,
            accel_p_offset: offset,
            encoder_offset_m: [enc_off; 4],
            ..Default::default()
        };
        let mut s = stage_with(&cfg, &specs());
        let mut r = raw(0);
        for i in 0..3 {
            r.gyro_o[i] = value[i] / scale[i] + offset[i];
            r.accel_p[i] = value[i] / scale[i] + offset[i];
        }
        r.cable_len = [len + enc_off; 4];
        let out = s.step(&r, 0);
        prop_assert_eq!(out.valid, CH_ALL);
        for (i, v) in value.iter().enumerate() {
            prop_assert!((out.gyro_o[i] - v).abs() <= 1e-12 * (1.0 + v.abs()));
            prop_assert!((out.accel_p[i] - v).abs() <= 1e-12 * (1.0 + v.abs()));
        }
        for l in out.cable_len {
            prop_assert!((l - len).abs() <= 1e-12);
        }
    }

    /// Any raw readings, any calibration: never a panic, never a non-finite
    /// output, and the flags agree with the valid bits.
    #[test]
    fn garbage_never_panics_and_output_is_finite(
        seq in proptest::collection::vec(any_raw(), 1..6),
        scale in proptest::array::uniform3(-3.0f64..3.0),
        ideal_specs in any::<bool>(),
        now in any::<u64>(),
    ) {
        let scale = scale.map(|x| if x == 0.0 { 1.0 } else { x });
        let cfg = SensorConfig { gyro_p_scale: scale, accel_o_scale: scale, ..Default::default() };
        let sp = if ideal_specs { ideal() } else { specs() };
        let mut s = stage_with(&cfg, &sp);
        for (k, r) in seq.iter().enumerate() {
            let out = s.step(r, now.wrapping_add(k as u64));
            prop_assert!(all_finite(&out), "{:?}", out);
            prop_assert_eq!(out.header.seq, k as u64);
            let own = out.header.flags & !r.header.flags;
            prop_assert_eq!(
                out.valid == CH_ALL,
                own & (FLAG_NON_FINITE | FLAG_OUT_OF_RANGE | FLAG_STUCK) == 0
            );
            // every value published, valid or held, passes the downstream
            // ranges — except a never-valid encoder, which reads 0
            let mut o = out;
            for l in o.cable_len.iter_mut() {
                if *l == 0.0 { *l = 0.4; }
            }
            prop_assert!(o.validate(&Ranges::default()).is_ok(), "{:?}", out);
        }
    }
}
