//! The operator's pointing on its own: the blend profile, every refusal
//! (and that it changes nothing), the park sequence and the reference's
//! continuity across changes.

use controller::pointing::{Gen, Pointing, Profile, MAX_BLENDS};
use controller::reference::{CarrierAttitude, Reference, ReferenceConfig, Scenario};
use controller::OperatorConfig;
use nalgebra::Vector3;
use platform::params::PlatformParams;
use platform::workspace::Disturbance;
use shared_types::{Header, OpCommand, OpMode, PointingState, Refusal, FLAG_PARK_BRAKE, PERIOD_NS};

const DT: f64 = PERIOD_NS as f64 * 1e-9;

fn still() -> CarrierAttitude {
    CarrierAttitude {
        theta_o: Vector3::zeros(),
        omega_o: Vector3::zeros(),
        alpha_o: Vector3::zeros(),
    }
}

fn sea() -> Disturbance {
    Disturbance {
        wave_torque_nm: 1.0,
        carrier_tilt_rad: [3f64.to_radians(), 2f64.to_radians()],
        heave_accel_mps2: 0.5,
    }
}

struct Rig {
    p: Pointing,
    scenario: Reference,
    cycle: u64,
    seq: u64,
}

impl Rig {
    fn new() -> Rig {
        let rc = ReferenceConfig {
            scenario: Scenario::WorldHold,
            ..Default::default()
        };
        Rig {
            p: Pointing::new(
                &OperatorConfig::default(),
                &rc,
                &PlatformParams::default(),
                sea(),
            ),
            scenario: Reference::new(&rc),
            cycle: 0,
            seq: 0,
        }
    }

    fn now_ns(&self) -> u64 {
        1_000_000_000 + self.cycle * PERIOD_NS
    }

    fn run(&mut self, seconds: f64) -> Vec<(f64, controller::Ref, u32)> {
        let n = (seconds / DT).round() as u64;
        (0..n)
            .map(|_| {
                let t = self.cycle as f64 * DT;
                let c = self.p.cycle(t, &still(), &self.scenario);
                self.cycle += 1;
                (t, c.reference, c.flags)
            })
            .collect()
    }

    fn cmd(&mut self, mode: u32, deg: [f64; 3]) -> OpCommand {
        self.seq += 1;
        let now = self.now_ns();
        OpCommand {
            header: Header {
                seq: self.seq,
                origin_ns: now,
                stamp_ns: now,
                ..Header::default()
            },
            issuer_pid: 42,
            mode,
            target: deg.map(f64::to_radians),
            slew_rad_s: 0.0,
        }
    }

    fn send(&mut self, c: &OpCommand) -> Result<(), Refusal> {
        let now = self.now_ns();
        self.p.command(c, now, &self.scenario)
    }
}

/// What a refused command must leave as it was.
fn in_force(p: &Pointing) -> (PointingState, Vector3<f64>, f64, bool, u64) {
    (p.state(), p.target(), p.slew(), p.moving(), p.totals().0)
}

#[test]
fn the_profile_rises_monotonically_within_the_slew_and_arrives_on_time() {
    let (d, slew, ramp) = (0.2, 0.5, 0.1);
    let p = Profile::new(1.0, d, slew, ramp);
    assert!((p.end() - (1.0 + d / slew + ramp)).abs() < 1e-12);
    let mut last = 0.0;
    let h = 1e-6;
    for k in 0..=2000 {
        let t = 0.9 + k as f64 * 0.0007;
        let (s, sd, sdd) = p.at(t);
        assert!(
            s >= last - 1e-15 && (0.0..=1.0).contains(&s),
            "s({t}) = {s}"
        );
        assert!(sd * d <= slew * (1.0 + 1e-9), "rate {} at {t}", sd * d);
        last = s;
        let fd = (p.at(t + h).0 - p.at(t - h).0) / (2.0 * h);
        assert!((fd - sd).abs() < 1e-5, "ṡ at {t}: {fd} vs {sd}");
        let fdd = (p.at(t + h).1 - p.at(t - h).1) / (2.0 * h);
        assert!(
            (fdd - sdd).abs() < 1e-3 * (1.0 + sdd.abs()),
            "s̈ at {t}: {fdd} vs {sdd}"
        );
    }
    assert_eq!(p.at(p.end()).0, 1.0);
    // a short move still takes two ramps
    let q = Profile::new(0.0, 1e-4, slew, ramp);
    assert!((q.end() - 2.0 * ramp).abs() < 1e-12);
}

#[test]
fn a_world_hold_move_is_smooth_and_settles_at_the_target() {
    let mut r = Rig::new();
    r.run(0.5);
    let c = r.cmd(OpMode::WorldHold as u32, [4.0, -2.0, 10.0]);
    assert_eq!(r.send(&c), Ok(()));
    assert_eq!(r.p.state(), PointingState::WorldHold);
    let rows = r.run(1.5);
    // continuous in attitude and rate from cycle to cycle
    for w in rows.windows(2) {
        let (a, b) = (&w[0].1, &w[1].1);
        assert!((b.theta_d - a.theta_d).amax() <= 31f64.to_radians() * DT);
        assert!((b.theta_d_dot - a.theta_d_dot).amax() < 0.02, "rate jump");
    }
    let last = rows.last().unwrap().1.theta_d.map(f64::to_degrees);
    assert!(
        (last - Vector3::new(4.0, -2.0, 10.0)).amax() < 1e-9,
        "{last:?}"
    );
    // never beyond the target
    let yaw_max = rows.iter().map(|r| r.1.theta_d.z).fold(f64::MIN, f64::max);
    assert!(yaw_max.to_degrees() <= 10.0 + 1e-9);
    // 10° at 30°/s plus one ramp: arrived by 0.434 s after the command
    let arrived = rows
        .iter()
        .find(|r| (r.1.theta_d.z.to_degrees() - 10.0).abs() < 1e-9)
        .unwrap()
        .0;
    assert!(
        arrived - 0.5 <= 10.0 / 30.0 + 0.1 + 2.0 * DT,
        "arrived at {arrived}"
    );
    assert!(!r.p.moving());
}

#[test]
fn every_refusal_has_its_reason_and_changes_nothing() {
    let mut r = Rig::new();
    r.run(0.2);
    let ok = r.cmd(OpMode::WorldHold as u32, [1.0, 1.0, 1.0]);
    assert_eq!(r.send(&ok), Ok(()));
    r.run(0.5);
    let before = in_force(&r.p);

    let mut unknown = r.cmd(99, [0.0; 3]);
    assert_eq!(r.send(&unknown), Err(Refusal::UnknownMode));
    unknown.mode = 0;
    unknown.header.seq += 100;
    assert_eq!(r.send(&unknown), Err(Refusal::UnknownMode));

    let nan = r.cmd(OpMode::WorldHold as u32, [f64::NAN, 0.0, 0.0]);
    assert_eq!(r.send(&nan), Err(Refusal::NonFinite));
    let mut inf_slew = r.cmd(OpMode::CarrierHold as u32, [0.0; 3]);
    inf_slew.slew_rad_s = f64::INFINITY;
    assert_eq!(r.send(&inf_slew), Err(Refusal::NonFinite));

    let far = r.cmd(OpMode::WorldHold as u32, [0.0, 95.0, 0.0]);
    assert_eq!(r.send(&far), Err(Refusal::OutOfRange));
    let mut fast = r.cmd(OpMode::CarrierHold as u32, [0.0; 3]);
    fast.slew_rad_s = 45f64.to_radians();
    assert_eq!(r.send(&fast), Err(Refusal::OutOfRange));
    let mut backwards = r.cmd(OpMode::CarrierHold as u32, [0.0; 3]);
    backwards.slew_rad_s = -0.1;
    assert_eq!(r.send(&backwards), Err(Refusal::OutOfRange));

    let mut old = r.cmd(OpMode::CarrierHold as u32, [0.0; 3]);
    old.header.stamp_ns -= 2_000_000_000;
    assert_eq!(r.send(&old), Err(Refusal::Stale));
    let mut future = r.cmd(OpMode::CarrierHold as u32, [0.0; 3]);
    future.header.stamp_ns += 1_000_000_000;
    assert_eq!(r.send(&future), Err(Refusal::Stale));

    let mut replay = ok;
    replay.header.stamp_ns = r.now_ns();
    assert_eq!(r.send(&replay), Err(Refusal::Replayed));

    // yaw 60°: the cables cannot hold it (the tensions leave [10, 200] N)
    let yaw = r.cmd(OpMode::WorldHold as u32, [0.0, 0.0, 60.0]);
    assert_eq!(r.send(&yaw), Err(Refusal::Unreachable));
    let pitch = r.cmd(OpMode::CarrierHold as u32, [0.0, 45.0, 0.0]);
    assert_eq!(r.send(&pitch), Err(Refusal::Unreachable));

    let unpark = r.cmd(OpMode::Unpark as u32, [0.0; 3]);
    assert_eq!(r.send(&unpark), Err(Refusal::NotParked));

    // none of it changed anything, and the reference is still the hold
    let mut after = in_force(&r.p);
    after.4 = before.4;
    assert_eq!(after, before);
    assert_eq!(r.p.totals().0, before.4);
    let rows = r.run(0.1);
    for row in rows {
        assert!((row.1.theta_d.map(f64::to_degrees) - Vector3::repeat(1.0)).amax() < 1e-9);
    }
}

#[test]
fn too_many_moves_at_once_are_busy_and_a_move_during_a_move_stays_smooth() {
    let mut r = Rig::new();
    r.run(0.1);
    for k in 0..MAX_BLENDS {
        let c = r.cmd(OpMode::CarrierHold as u32, [0.0, 0.0, 2.0 * (k + 1) as f64]);
        assert_eq!(r.send(&c), Ok(()), "move {k}");
        r.run(0.01);
    }
    let c = r.cmd(OpMode::CarrierHold as u32, [0.0, 0.0, -3.0]);
    assert_eq!(r.send(&c), Err(Refusal::Busy));
    let rows = r.run(2.0);
    for w in rows.windows(2) {
        assert!(
            (w[1].1.theta_d_dot - w[0].1.theta_d_dot).amax() < 0.05,
            "rate jump"
        );
    }
    let last = rows.last().unwrap().1.theta_d.map(f64::to_degrees);
    assert!((last - Vector3::new(0.0, 0.0, 2.0 * MAX_BLENDS as f64)).amax() < 1e-9);
    let c = r.cmd(OpMode::CarrierHold as u32, [0.0, 0.0, -3.0]);
    assert_eq!(r.send(&c), Ok(()));
}

#[test]
fn park_brakes_after_the_stow_and_unpark_returns_to_the_mode_before() {
    let mut r = Rig::new();
    r.run(0.1);
    let c = r.cmd(OpMode::WorldHold as u32, [3.0, 0.0, 5.0]);
    assert_eq!(r.send(&c), Ok(()));
    r.run(1.0);
    let park = r.cmd(OpMode::Park as u32, [0.0; 3]);
    assert_eq!(r.send(&park), Ok(()));
    assert_eq!(r.p.state(), PointingState::Parking);
    let rows = r.run(1.0);
    // braked only once at stow, and held there
    let first = rows
        .iter()
        .position(|r| r.2 & FLAG_PARK_BRAKE != 0)
        .unwrap();
    assert!(rows[first..].iter().all(|r| r.2 & FLAG_PARK_BRAKE != 0));
    assert!(
        rows[first].1.theta_d.amax() < 1e-12,
        "not at stow when braking"
    );
    assert_eq!(r.p.state(), PointingState::Parked);
    // parked: a new target waits for unpark
    let wh = r.cmd(OpMode::WorldHold as u32, [0.0; 3]);
    assert_eq!(r.send(&wh), Err(Refusal::Parked));
    let again = r.cmd(OpMode::Park as u32, [0.0; 3]);
    assert_eq!(r.send(&again), Err(Refusal::Parked));
    let unpark = r.cmd(OpMode::Unpark as u32, [0.0; 3]);
    assert_eq!(r.send(&unpark), Ok(()));
    assert_eq!(r.p.state(), PointingState::Unparking);
    let first = r.p.cycle(r.cycle as f64 * DT, &still(), &r.scenario);
    r.cycle += 1;
    assert!(
        first.restart_law,
        "the law restarts when the brake is released"
    );
    assert_eq!(first.flags & FLAG_PARK_BRAKE, 0);
    let rows = r.run(1.5);
    assert!(rows.iter().all(|r| r.2 & FLAG_PARK_BRAKE == 0));
    // still at stow while the drives take over, then back to the hold
    assert!(rows[250].1.theta_d.amax() < 1e-12);
    assert_eq!(r.p.state(), PointingState::WorldHold);
    let last = rows.last().unwrap().1.theta_d.map(f64::to_degrees);
    assert!(
        (last - Vector3::new(3.0, 0.0, 5.0)).amax() < 1e-9,
        "{last:?}"
    );
}

#[test]
fn a_launch_scenario_is_followed_exactly_until_a_command_comes() {
    let rc = ReferenceConfig::default(); // the sine of Eq. 53
    let scenario = Reference::new(&rc);
    let mut p = Pointing::new(
        &OperatorConfig::default(),
        &rc,
        &PlatformParams::default(),
        sea(),
    );
    assert_eq!(p.state(), PointingState::TrackSine);
    for k in 0..500 {
        let t = k as f64 * DT;
        assert_eq!(
            p.cycle(t, &still(), &scenario).reference,
            scenario.at(t, &still())
        );
    }
    assert_eq!(
        Gen::Scenario.at(0.3, &still(), &scenario),
        scenario.at(0.3, &still())
    );
}

#[test]
fn a_restarted_controller_resumes_the_pointing_from_where_the_platform_is() {
    use controller::PointingResume;
    let mut r = Rig::new();
    let resume = PointingResume {
        state: "carrier-hold".into(),
        target_rad: [0.0, 0.0, 8f64.to_radians()],
        slew_rad_s: 10f64.to_radians(),
        sine_t0_s: 0.0,
        ..Default::default()
    };
    assert_eq!(r.p.resume(&resume), Ok(()));
    // the platform drifted to 7.5° while no controller ran
    let here = Vector3::new(0.0, 0.0, 7.5f64.to_radians());
    r.cycle = 5000;
    let t = r.cycle as f64 * DT;
    r.p.begin_at(&here, t, &still(), &r.scenario);
    let rows = r.run(1.0);
    assert!(
        (rows[0].1.theta_d - here).amax() < 1e-6,
        "the reference jumped"
    );
    let last = rows.last().unwrap().1.theta_d.z.to_degrees();
    assert!((last - 8.0).abs() < 1e-9, "{last}");
    assert_eq!(r.p.state(), PointingState::CarrierHold);
    assert!((r.p.slew() - 10f64.to_radians()).abs() < 1e-12);

    // a parked platform stays parked (the drives hold the cables)
    let mut r = Rig::new();
    let parked = PointingResume {
        state: "parked".into(),
        target_rad: [0.0; 3],
        slew_rad_s: 0.0,
        sine_t0_s: 0.0,
        ..Default::default()
    };
    assert_eq!(r.p.resume(&parked), Ok(()));
    r.p.begin_at(&Vector3::zeros(), 0.0, &still(), &r.scenario);
    assert!(r.run(0.1).iter().all(|x| x.2 & FLAG_PARK_BRAKE != 0));
    assert_eq!(r.p.state(), PointingState::Parked);

    // nonsense is refused and the launch file's pointing stays
    let mut r = Rig::new();
    let bad = PointingResume {
        state: "flying".into(),
        target_rad: [0.0; 3],
        slew_rad_s: 0.0,
        sine_t0_s: 0.0,
        ..Default::default()
    };
    assert!(r.p.resume(&bad).is_err());
    let nan = PointingResume {
        state: "world-hold".into(),
        target_rad: [f64::NAN, 0.0, 0.0],
        slew_rad_s: 0.0,
        sine_t0_s: 0.0,
        ..Default::default()
    };
    assert!(r.p.resume(&nan).is_err());
    assert_eq!(r.p.state(), PointingState::WorldHold);
}

/// A controller restarted in track-sine goes on with the same sine (Eq. 53
/// of t − t₀ with the t₀ it was given), not with a new one from its own
/// start: once the blend from where the platform is has ended, its
/// reference is the one the controller that died would have had.
#[test]
fn a_restarted_controller_goes_on_with_the_same_sine() {
    use controller::reference::sine_ref;
    use controller::PointingResume;
    let a = ReferenceConfig::default().amplitude_deg.to_radians();
    for t0 in [0.0, 1.234] {
        let mut r = Rig::new();
        let resume = PointingResume {
            state: "track-sine".into(),
            target_rad: [0.0; 3],
            slew_rad_s: 0.0,
            sine_t0_s: t0,
            ..Default::default()
        };
        assert_eq!(r.p.resume(&resume), Ok(()));
        r.cycle = 5000;
        let t = r.cycle as f64 * DT;
        // the platform a little off the sine, where the outage left it
        let here = sine_ref(a, t - t0).theta_d + Vector3::repeat(0.3f64.to_radians());
        r.p.begin_at(&here, t, &still(), &r.scenario);
        let rows = r.run(2.0);
        assert!(
            (rows[0].1.theta_d - here).amax() < 1e-6,
            "the reference jumped"
        );
        let (t_end, last, _) = rows.last().unwrap();
        let want = sine_ref(a, t_end - t0).theta_d;
        assert!(
            (last.theta_d - want).amax() < 1e-9,
            "t0 {t0}: {:?} is not the sine {:?}",
            last.theta_d,
            want
        );
        assert_eq!(r.p.state(), PointingState::TrackSine);
        assert_eq!(r.p.sine_t0(), t0);
    }
}

#[test]
fn a_reference_beyond_the_workspace_is_held_at_its_edge_and_flagged() {
    use shared_types::FLAG_REFERENCE_LIMITED;
    let mut r = Rig::new();
    let lim = r.p.limit().map(f64::to_degrees);
    println!("reference limits (deg): {lim:.1?}");
    // the default sea: roll, pitch limited by the cable angle, yaw by the tensions
    assert!(lim.x > 30.0 && lim.y > 25.0 && lim.z > 20.0, "{lim:?}");
    // world-hold at yaw 0 while the carrier's heading estimate drifted to 50°
    let drifted = CarrierAttitude {
        theta_o: Vector3::new(0.0, 0.0, 50f64.to_radians()),
        ..still()
    };
    let c = r.p.cycle(0.0, &drifted, &r.scenario);
    assert!(c.flags & FLAG_REFERENCE_LIMITED != 0);
    assert!(
        (c.reference.theta_d.z.to_degrees() + lim.z).abs() < 1e-9,
        "{:?}",
        c.reference
    );
    assert_eq!(c.reference.theta_d_dot.z, 0.0);
    assert_eq!(r.p.limited(), (true, 1));
    // back within it: not flagged
    let c = r.p.cycle(0.001, &still(), &r.scenario);
    assert_eq!(c.flags & FLAG_REFERENCE_LIMITED, 0);
    assert_eq!(r.p.limited(), (false, 1));
}

#[test]
fn the_default_sea_state_leaves_a_workspace_of_tens_of_degrees() {
    let d = controller::expected_disturbance(
        &platform::waves::WaveParams::default(),
        1,
        &platform::catamaran::CatamaranParams::default(),
    );
    let rc = ReferenceConfig::default();
    let p = Pointing::new(
        &OperatorConfig::default(),
        &rc,
        &PlatformParams::default(),
        d,
    );
    let lim = p.limit().map(f64::to_degrees);
    println!("default sea {d:?}: reference limits (deg) {lim:.1?}");
    assert!(lim.iter().all(|&l| l > 20.0 && l < 60.0), "{lim:?}");
}
