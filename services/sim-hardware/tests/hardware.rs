//! The simulated hardware on its own: ideal sensors read the truth, the
//! drives brake without commands and come back without a jump, and a
//! snapshot resumes the plant exactly.

use platform::rotation::rotation;
use platform::sensors::SensorSpecs;
use platform::{v3, Vector3};
use shared_types::*;
use sim_hardware::*;

fn setup(ideal: bool) -> HardwareSetup {
    HardwareSetup {
        platform: Default::default(),
        waves: Default::default(),
        catamaran: Default::default(),
        sensors: SensorSpecs {
            ideal,
            ..Default::default()
        },
        hardware: HardwareConfig {
            initial: InitialState {
                theta_deg: [2.0, -1.0, 0.5],
                omega_dps: [0.0; 3],
            },
            ..Default::default()
        },
        seed: 3,
    }
}

fn pretension_cmd(seq: u64, cycle: u64) -> WinchCmd {
    WinchCmd {
        header: Header {
            seq,
            cycle,
            origin_ns: cycle * PERIOD_NS,
            stamp_ns: cycle * PERIOD_NS,
            epoch: 1,
            flags: 0,
        },
        tension: [105.0; 4],
        ..Default::default()
    }
}

#[test]
fn ideal_sensors_read_the_truth() {
    let mut hw = SimHardware::new(&setup(true), 1).unwrap();
    for k in 0..200u64 {
        let t = k * PERIOD_NS;
        hw.advance_to(t);
        let (raw, truth) = hw.sample(t);
        assert_eq!(raw.header.cycle, k);
        let r = rotation(&v3(truth.theta));
        let big = v3(truth.omega_p) + r.transpose() * v3(truth.omega_o);
        assert!((v3(raw.gyro_p) - big).norm() < 1e-12);
        assert!((v3(raw.gyro_o) - v3(truth.omega_o)).norm() < 1e-15);
        let len = hw.plant().geometry().cables(&r).len;
        for (measured, truth) in raw.cable_len.iter().zip(&len) {
            assert!((measured - truth).abs() < 1e-15);
        }
        hw.apply(&pretension_cmd(k, k), t).expect("applied");
    }
}

#[test]
fn noisy_sensors_are_noisy_but_seeded() {
    let run = || {
        let mut hw = SimHardware::new(&setup(false), 1).unwrap();
        (0..50u64)
            .map(|k| {
                hw.advance_to(k * PERIOD_NS);
                hw.sample(k * PERIOD_NS).0.gyro_p
            })
            .collect::<Vec<_>>()
    };
    let (a, b) = (run(), run());
    assert_eq!(a, b);
    assert!(a.windows(2).any(|w| w[0] != w[1]));
}

/// No command at all: the drives brake after the timeout, hold the cable
/// lengths (the platform, an inverted pendulum on pre-tension alone, stays
/// within a fraction of a degree), and the tensions never leave [0, T_max].
/// Then a run of good commands, whose set-point is ~35 N above the tension
/// the brake holds, releases the brake after `winch.release_commands` of
/// them and blends over `winch.blend_ms`: no cycle's tension step exceeds
/// what the blend allows (the gap over the blend's cycles), and the blend
/// ends on the commanded set-point.
#[test]
fn drives_brake_without_commands_and_release_bumplessly() {
    let s = setup(true);
    let winch = &s.hardware.winch;
    let mut hw = SimHardware::new(&s, 1).unwrap();
    let theta0 = hw.plant().theta();
    let mut last = [105.0; 4];
    let mut max_step_braked: f64 = 0.0;
    let mut max_dev: f64 = 0.0;
    for k in 0..3000u64 {
        let t = k * PERIOD_NS;
        hw.advance_to(t);
        let (_, truth) = hw.sample(t);
        if k > 25 {
            assert_eq!(truth.braked, 1, "braked at cycle {k}");
        }
        for (t, l) in truth.tension.iter().zip(&last) {
            assert!((0.0..=200.0).contains(t), "{:?}", truth.tension);
            if k > 30 {
                max_step_braked = max_step_braked.max((t - l).abs());
            }
        }
        last = truth.tension;
        max_dev = max_dev.max((hw.plant().theta() - theta0).amax().to_degrees());
    }
    assert!(
        max_dev < 1.0,
        "the brake must hold the platform: {max_dev}°"
    );
    assert!(
        max_step_braked < 0.25,
        "a tension jump of {max_step_braked} N in one cycle while braked"
    );
    assert_eq!(hw.winches().engagements(), 1);
    // good commands: the held tension plus ~35 N along the null vector of
    // Jᵀ (every cable tightened, no torque: the platform stays where the
    // brake holds it, so the blend alone moves the tensions)
    let held = last;
    let j = hw
        .plant()
        .geometry()
        .cables(&hw.plant().rotation())
        .jacobian();
    let n = platform::geometry::null_vector(&j);
    let setpoint: [f64; 4] = core::array::from_fn(|i| held[i] + 70.0 * n[i]);
    let gap = (0..4)
        .map(|i| (setpoint[i] - held[i]).abs())
        .fold(0.0, f64::max);
    assert!(
        (30.0..40.0).contains(&gap) && setpoint.iter().all(|t| (0.0..=200.0).contains(t)),
        "set-point {setpoint:?} from {held:?}"
    );
    // the blend's weight rises by one period over blend_ms per cycle: the
    // tension moves by at most that share of the gap per cycle (1.5× for
    // the little motion of the braked cables)
    let allowed = 1.5 * gap * (PERIOD_NS as f64 * 1e-6) / winch.blend_ms;
    let mut max_step: f64 = 0.0;
    let mut braked_until = None;
    for k in 3000..4000u64 {
        let t = k * PERIOD_NS;
        hw.advance_to(t);
        let (_, truth) = hw.sample(t);
        if truth.braked == 0 && braked_until.is_none() {
            braked_until = Some(k);
        }
        for (t, l) in truth.tension.iter().zip(&last) {
            max_step = max_step.max((t - l).abs());
        }
        last = truth.tension;
        if truth.braked == 0 {
            for (t, c) in truth.tension.iter().zip(&setpoint) {
                assert!((t - c).abs() < 1e-9, "{:?} != {setpoint:?}", truth.tension);
            }
        }
        let mut cmd = pretension_cmd(k, k);
        cmd.tension = setpoint;
        hw.apply(&cmd, t).expect("applied");
    }
    assert!(
        max_step <= allowed,
        "a tension step of {max_step} N in one cycle; the blend allows {allowed} N"
    );
    let released = braked_until.expect("released");
    // the release_commands-th command (at cycle 3000 + release_commands - 1)
    // starts the blend, which lasts blend_ms (one cycle of rounding either way)
    let blend_end = 3000 + u64::from(winch.release_commands) - 1 + winch.blend_ms as u64;
    assert!(
        (blend_end - 1..=blend_end + 1).contains(&released),
        "released at {released}, expected {blend_end}"
    );
}

#[test]
fn bad_commands_are_refused_and_do_not_release_the_brake() {
    let mut hw = SimHardware::new(&setup(true), 1).unwrap();
    for k in 0..100u64 {
        let t = k * PERIOD_NS;
        hw.advance_to(t);
        hw.sample(t);
        let mut c = pretension_cmd(k, k);
        match k % 4 {
            0 => c.tension[1] = f64::NAN,
            1 => c.tension[2] = 1e9,
            2 => c.header.flags = FLAG_DEGRADED,
            _ => c.tension[0] = -3.0,
        }
        assert!(hw.apply(&c, t).is_err());
    }
    assert_eq!(hw.counters().commands_rejected, 100);
    assert!(hw.winches().braked());
    assert!(hw
        .winches()
        .applied()
        .iter()
        .all(|t| t.is_finite() && (0.0..=200.0).contains(t)));
}

#[test]
fn snapshot_resumes_the_plant_exactly() {
    let s = setup(true);
    let mut a = SimHardware::new(&s, 1).unwrap();
    for k in 0..500u64 {
        a.advance_to(k * PERIOD_NS);
        a.sample(k * PERIOD_NS);
        a.apply(&pretension_cmd(k, k), k * PERIOD_NS)
            .expect("applied");
    }
    let snap = a.snapshot();
    let mut b = SimHardware::new(&s, 2).unwrap();
    b.restore(&snap);
    assert_eq!(b.time_ns(), a.time_ns());
    for k in 500..700u64 {
        for hw in [&mut a, &mut b] {
            hw.advance_to(k * PERIOD_NS);
            hw.sample(k * PERIOD_NS);
            hw.apply(&pretension_cmd(k, k), k * PERIOD_NS)
                .expect("applied");
        }
    }
    let d: Vector3<f64> = a.plant().theta() - b.plant().theta();
    assert!(d.norm() < 1e-15, "{d:?}");
}

#[test]
fn the_truth_of_a_read_is_of_its_instant_however_late_it_is_asked_for() {
    use shared_types::hardware::{Arrival, Hardware, Tick};
    use shared_types::topology::Chain;
    // Two plants, the same seed: one asked for the truth right after each
    // read, the other only after the command and the hold, as the tick
    // loop asks.
    let mut early = SimHardware::new(&setup(false), 1).unwrap();
    let mut late = SimHardware::new(&setup(false), 1).unwrap();
    for k in 0..300u64 {
        let tick = Tick {
            cycle: k,
            now_ns: k * PERIOD_NS,
        };
        let (raw_e, raw_l) = (early.read(tick), late.read(tick));
        assert_eq!(raw_e, raw_l);
        let truth_e = Hardware::truth(&mut early, raw_e.header).unwrap();
        let at = Arrival {
            t_ns: k * PERIOD_NS + 150_000,
            now_ns: k * PERIOD_NS + 150_000,
            chain: Chain::Primary,
        };
        // Every fourth cycle without a command: the hold alone moves the plant.
        for hw in [&mut early, &mut late] {
            if k % 4 != 3 {
                hw.write(&pretension_cmd(k, k), at).expect("applied");
            }
            hw.hold_until((k + 1) * PERIOD_NS);
        }
        let truth_l = Hardware::truth(&mut late, raw_l.header).unwrap();
        assert_eq!(truth_e, truth_l, "cycle {k}");
        // The plant did move: the truth of now is another.
        assert_ne!(late.truth(raw_l.header).theta, truth_l.theta, "cycle {k}");
    }
}

/// The seam takes the next tick's readings in the slack (`hold_until`)
/// and the tick only stamps them: the readings are those a read at the
/// tick takes itself, the same seed giving the same noise, and a command
/// that comes between the hold and the read (here at the tick itself)
/// is in the read's tensions.
#[test]
fn readings_taken_ahead_are_those_of_the_tick() {
    use shared_types::hardware::{Arrival, Hardware, Tick};
    use shared_types::topology::Chain;
    let mut seam = SimHardware::new(&setup(false), 1).unwrap();
    let mut direct = SimHardware::new(&setup(false), 1).unwrap();
    let cmd = |seq: u64, k: u64, tension: f64| WinchCmd {
        tension: [tension; 4],
        ..pretension_cmd(seq, k)
    };
    let mut seq = 0;
    for k in 0..400u64 {
        let t = k * PERIOD_NS;
        let raw_s = seam.read(Tick {
            cycle: k,
            now_ns: t,
        });
        direct.advance_to(t);
        let raw_d = direct.sample_raw(t);
        assert_eq!(raw_s, raw_d, "cycle {k}");
        let at = t + 150_000;
        let arrival = Arrival {
            t_ns: at,
            now_ns: at,
            chain: Chain::Primary,
        };
        if k % 5 != 0 {
            // (cycles 5, 10, …: served by the command at their tick)
            seam.write(&cmd(seq, k, 105.0), arrival).expect("applied");
            direct.advance_to(at);
            direct.apply(&cmd(seq, k, 105.0), at).expect("applied");
            seq += 1;
        }
        seam.hold_until(t + PERIOD_NS);
        direct.advance_to(t + PERIOD_NS);
        if k % 5 == 4 {
            // a command at the next tick, before its read
            let next = Arrival {
                t_ns: t + PERIOD_NS,
                now_ns: t + PERIOD_NS,
                chain: Chain::Primary,
            };
            seam.write(&cmd(seq, k + 1, 120.0), next).expect("applied");
            direct
                .apply(&cmd(seq, k + 1, 120.0), t + PERIOD_NS)
                .expect("applied");
            seq += 1;
        }
    }
}
