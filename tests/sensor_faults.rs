//! A sensor that stops, sticks or jumps (the simulated hardware's
//! `[[sim.sensor_faults]]`), in lockstep, world-hold on the embedded
//! default's realistic sensors and sea state: the estimator finds it and
//! says so (the sensor's bit of `EstState::sensor_faults`, traced as
//! `sensor_faults`, `FLAG_SENSOR_FAULT`, a count), leaves it out, and the
//! camera stays in the world frame on what remains, without a brake.

use launch_config::LaunchConfig;
use launch_lockstep as sim;
use recorder::trace::TraceRow;
use shared_types::{FLAG_BRAKED, FLAG_DEGRADED, FLAG_SENSOR_FAULT};

/// The onset of every fault here (s).
const T0: f64 = 4.0;

fn run(faults: &[&str], sets: &[&str]) -> Vec<TraceRow> {
    let mut all = vec![
        "reference.scenario=world-hold".to_string(),
        "run.duration_s=9".to_string(),
    ];
    all.extend(sets.iter().map(|s| s.to_string()));
    let mut cfg = LaunchConfig::load(None, &all).expect("config");
    let texts: Vec<String> = faults.iter().map(|s| s.to_string()).collect();
    let n = launch_config::faults::add_cli(&mut cfg, &texts, false).expect("faults");
    assert_eq!(n, 0);
    let (rows, _) = sim::run(&cfg, |_| {}).expect("sim");
    rows
}

/// When the bit `bit` of `sensor_faults` is first set at or after T0 (s
/// after T0).
fn found_after(rows: &[TraceRow], bit: u32) -> Option<f64> {
    rows.iter()
        .filter(|r| r.t_s >= T0)
        .find(|r| (r.sensor_faults as u32) & (1 << bit) != 0)
        .map(|r| r.t_s - T0)
}

/// Camera RMS in {S} (roll, pitch, yaw) and the largest roll/pitch, from T0.
fn camera(rows: &[TraceRow]) -> ([f64; 3], f64) {
    let after: Vec<&TraceRow> = rows.iter().filter(|r| r.t_s >= T0).collect();
    let rms = |f: &dyn Fn(&TraceRow) -> f64| {
        (after.iter().map(|r| f(r).powi(2)).sum::<f64>() / after.len() as f64).sqrt()
    };
    let worst = after
        .iter()
        .map(|r| r.cam_alpha_s_deg.abs().max(r.cam_beta_s_deg.abs()))
        .fold(0.0, f64::max);
    (
        [
            rms(&|r| r.cam_alpha_s_deg),
            rms(&|r| r.cam_beta_s_deg),
            rms(&|r| r.cam_gamma_s_deg),
        ],
        worst,
    )
}

/// Bit index of each sensor in `sensor_faults`.
fn bit(sensor: &str) -> u32 {
    shared_types::SENSOR_FAULT_NAMES
        .iter()
        .position(|n| *n == sensor)
        .unwrap() as u32
}

/// Found within `within` s of T0, said in the flags, counted, never a
/// brake or a degraded estimate; the camera within `rms_max` RMS (roll and
/// pitch) and `worst_max` at worst, its yaw within `yaw_max` RMS.
fn check(fault: &str, sets: &[&str], within: f64, rms_max: f64, worst_max: f64, yaw_max: f64) {
    let sensor = fault.split_whitespace().nth(1).unwrap();
    let rows = run(&[fault], sets);
    let t = found_after(&rows, bit(sensor));
    let (rms, worst) = camera(&rows);
    let last = rows.last().unwrap();
    println!(
        "{fault:28} found after {:>7} s, count {}, camera rms {:.4}/{:.4}/{:.4}°, worst {worst:.3}°",
        t.map_or("-".into(), |t| format!("{t:.3}")),
        last.sensor_fault_count,
        rms[0],
        rms[1],
        rms[2]
    );
    let t = t.unwrap_or_else(|| panic!("{fault}: {sensor} never found faulty"));
    assert!(t <= within, "{fault}: found after {t} s (at most {within})");
    assert!(last.sensor_fault_count >= 1.0);
    let hit = rows
        .iter()
        .find(|r| r.t_s >= T0 + t)
        .expect("a row at the finding");
    assert_ne!(
        hit.flags & FLAG_SENSOR_FAULT,
        0,
        "{fault}: not in the flags"
    );
    assert!(
        rows.iter()
            .all(|r| r.flags & (FLAG_BRAKED | FLAG_DEGRADED) == 0),
        "{fault}: the drives braked or the estimate degraded"
    );
    assert!(
        rms[0] <= rms_max && rms[1] <= rms_max,
        "{fault}: camera rms {rms:?}"
    );
    assert!(worst <= worst_max, "{fault}: camera worst {worst}°");
    assert!(rms[2] <= yaw_max, "{fault}: camera yaw rms {}°", rms[2]);
}

/// Without a fault nothing is found (no false alarm in 9 s of the sea
/// state; `docs/model.md` gives the hour's).
#[test]
fn a_sound_platform_has_no_sensor_fault() {
    let rows = run(&[], &[]);
    assert!(rows.iter().all(|r| r.sensor_faults == 0.0));
    assert_eq!(rows.last().unwrap().sensor_fault_count, 0.0);
}

/// A stopped or stuck sensor is found by the sensor stage (silent after
/// 3 cycles; stuck after 6 repeats for these IMUs; an encoder without
/// noise repeats legitimately, so the estimator finds it by its length
/// once the platform moves); the platform's rate then comes from the
/// encoders, the carrier's from the platform gyro and the encoders, the
/// tilt from the other accelerometer, the attitude from three cables.
#[test]
fn stopped_and_stuck_sensors_are_left_out() {
    for sensor in ["gyro_p", "gyro_o", "accel_p", "accel_o", "encoder_1"] {
        check(&format!("stop {sensor} @4s"), &[], 0.005, 0.02, 0.05, 0.1);
        // a stuck encoder is right until the cable's length has moved
        // 20 µm past it (tens of ms in this sea state)
        let within = if sensor.starts_with("encoder") {
            0.2
        } else {
            0.02
        };
        check(&format!("stick {sensor} @4s"), &[], within, 0.02, 0.05, 0.1);
    }
}

/// A jump: an encoder against the length the predicted attitude gives
/// (found at once); an accelerometer against the other (found as their
/// difference steps, attributed within 0.5 s by running the carrier filter
/// under each hypothesis); a gyro against the encoders (the same).
#[test]
fn a_sensor_that_jumps_is_found_and_left_out() {
    check("jump encoder_1 @4s by 0.0001", &[], 0.005, 0.02, 0.05, 0.1);
    check("jump encoder_2 @4s by -0.002", &[], 0.005, 0.02, 0.05, 0.1);
    // the tilt moves a little before the verdict
    check("jump accel_p @4s by 0.1", &[], 0.5, 0.02, 0.1, 0.1);
    check("jump accel_o @4s by -0.2", &[], 0.5, 0.02, 0.1, 0.1);
    check("jump gyro_p @4s by 0.5", &[], 0.5, 0.02, 0.05, 0.1);
    check("jump gyro_p @4s by -3", &[], 0.5, 0.02, 0.05, 0.1);
    // the carrier gyro drives the carrier's attitude until it is found:
    // the camera takes what it integrated by then
    check("jump gyro_o @4s by 0.5", &[], 0.5, 0.05, 0.2, 0.4);
    check("jump gyro_o @4s by -2", &[], 0.5, 0.08, 0.3, 0.6);
}

/// The heading source: silent for the timeout (1 s), the same bits five
/// samples in a row, or a jump gated out five samples in a row; the yaw
/// then runs on the gyros alone.
#[test]
fn a_faulty_heading_source_is_left_out() {
    let h = ["sensors.heading.enabled=true"];
    check("stop heading @4s", &h, 1.2, 0.02, 0.05, 0.1);
    check("stick heading @4s", &h, 0.6, 0.02, 0.05, 0.1);
    check("jump heading @4s by 20", &h, 0.6, 0.02, 0.05, 0.1);
}

/// A fault that ends: the sensor comes back and is used again (the
/// sensor stage's verdicts are per cycle; a stopped gyro's stand-in hands
/// back to it).
#[test]
fn a_sensor_that_comes_back_is_used_again() {
    let rows = run(&["stop gyro_o @4s for 1s"], &[]);
    let b = 1 << bit("gyro_o");
    let during = rows.iter().filter(|r| (4.01..4.99).contains(&r.t_s));
    assert!(during.clone().count() > 900);
    assert!(during.clone().all(|r| (r.sensor_faults as u32) & b != 0));
    assert!(rows
        .iter()
        .filter(|r| r.t_s >= 5.01)
        .all(|r| (r.sensor_faults as u32) & b == 0));
    assert_eq!(rows.last().unwrap().sensor_fault_count, 1.0);
}

/// The command line: a sensor fault for `stillwater sim`, refusals naming
/// what is wrong, a process fault refused by the lockstep simulator.
#[test]
fn sensor_faults_on_the_command_line() {
    use launch_config::faults::{parse_cli_any, CliFault};
    let CliFault::Sensor(f) = parse_cli_any("jump gyro_o @4s by 0.5 for 2s").unwrap() else {
        panic!("not a sensor fault")
    };
    assert_eq!((f.kind.as_str(), f.sensor.as_str()), ("jump", "gyro_o"));
    assert_eq!((f.at_s, f.by, f.for_s), (4.0, Some(0.5), Some(2.0)));
    assert!(matches!(
        parse_cli_any("kill controller @3s").unwrap(),
        CliFault::Process(_)
    ));
    let mut cfg = LaunchConfig::load(None, &["run.duration_s=5".to_string()]).unwrap();
    for (text, says) in [
        ("jump gyro_p @1s", "by"),
        ("melt gyro_p @1s", "kind"),
        ("stop gyro_p @9s", "run.duration_s"),
        ("kill controller @1s", "process stack"),
        ("stop gyro_p 1s", "time"),
        ("stick compass @1s", "unknown sensor \"compass\""),
    ] {
        let e = launch_config::faults::add_cli(&mut cfg.clone(), &[text.into()], false)
            .expect_err(text)
            .to_string();
        assert!(e.contains(says), "{text}: {e}");
    }
    assert_eq!(
        launch_config::faults::add_cli(&mut cfg, &["stop gyro_p @1s".into()], false).unwrap(),
        0
    );
    assert_eq!(cfg.sim.sensor_faults.len(), 1);
}

/// The launch file's `[[sim.sensor_faults]]`: taken, and a bad entry
/// refused naming its key.
#[test]
fn sensor_faults_in_the_launch_file() {
    let dir = stillwater_tests::fresh_dir("sensor-faults-launch");
    let good = dir.join("good.toml");
    std::fs::write(
        &good,
        "[[sim.sensor_faults]]\nat_s = 2.0\nsensor = \"gyro_p\"\nkind = \"stop\"\nfor_s = 1.0\n",
    )
    .unwrap();
    let text = std::fs::read_to_string(&good).unwrap();
    let cfg =
        LaunchConfig::load(Some((&good, &text)), &[]).expect("a sensor fault is a launch key");
    assert_eq!(cfg.sim.sensor_faults.len(), 1);
    let bad = dir.join("bad.toml");
    std::fs::write(
        &bad,
        "[[sim.sensor_faults]]\nat_s = 2.0\nsensor = \"gyro_q\"\nkind = \"stop\"\n",
    )
    .unwrap();
    let text = std::fs::read_to_string(&bad).unwrap();
    let e = LaunchConfig::load(Some((&bad, &text)), &[])
        .unwrap_err()
        .to_string();
    assert!(e.contains("sim.sensor_faults[0].sensor"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}
