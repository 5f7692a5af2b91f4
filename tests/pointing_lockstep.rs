//! The operator's moves in the closed loop of the lockstep simulator, with
//! the paper's gains and the embedded default's waves and catamaran: what
//! `docs/operating.md` promises of every target change, measured on the
//! plant's true attitude.
//!
//! - no overshoot beyond 1 % of the move's distance (its largest axis);
//! - within 2 % of the distance from `distance / slew + 0.3 s` on.

use launch_config::LaunchConfig;
use launch_lockstep::Chain;
use recorder::trace::TraceRow;
use shared_types::{Header, OpCommand, OpMode, PERIOD_NS};

fn chain(sets: &[&str]) -> Chain {
    let mut sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    sets.push("run.until_stopped=true".into());
    let cfg = LaunchConfig::load(None, &sets).expect("config").effective();
    Chain::new(&cfg).expect("chain")
}

fn command(chain: &Chain, seq: u64, mode: OpMode, deg: [f64; 3], slew_deg_s: f64) -> OpCommand {
    let now = chain.hw.time_ns();
    OpCommand {
        header: Header {
            seq,
            origin_ns: now,
            stamp_ns: now,
            ..Header::default()
        },
        issuer_pid: 1,
        mode: mode as u32,
        target: deg.map(f64::to_radians),
        slew_rad_s: slew_deg_s.to_radians(),
    }
}

/// Runs `seconds`; the rows.
fn run(chain: &mut Chain, seconds: f64) -> Vec<TraceRow> {
    (0..(seconds * 1000.0) as usize)
        .map(|_| chain.cycle())
        .collect()
}

/// Overshoot and late error of the move from `start` to `target` (deg) in
/// `rows` (after the command), `pick` choosing the attitude measured; both
/// as fractions of the distance.
fn judge(
    rows: &[TraceRow],
    start: [f64; 3],
    target: [f64; 3],
    settle_s: f64,
    pick: impl Fn(&TraceRow) -> [f64; 3],
) -> (f64, f64) {
    let dist = (0..3)
        .map(|i| (target[i] - start[i]).abs())
        .fold(0.0, f64::max);
    let t0 = rows[0].t_s;
    let (mut over, mut late) = (0.0f64, 0.0f64);
    for r in rows {
        let a = pick(r);
        for i in 0..3 {
            let d = target[i] - start[i];
            if d.abs() > 0.05 * dist {
                // past the target, in the direction of the move
                over = over.max((a[i] - target[i]) * d.signum());
            }
            if r.t_s - t0 >= settle_s {
                late = late.max((a[i] - target[i]).abs());
            }
        }
    }
    (over / dist, late / dist)
}

#[test]
fn carrier_hold_moves_neither_overshoot_nor_settle_late() {
    let mut c = chain(&[]);
    run(&mut c, 2.0);
    let mut seq = 1;
    let mut start = c.cycle().actual();
    for (target, slew) in [
        ([0.0, 0.0, 10.0], 30.0),
        ([4.0, -3.0, 8.0], 30.0),
        ([-6.0, 5.0, -12.0], 15.0),
        ([0.5, 0.0, -11.5], 30.0),
    ] {
        seq += 1;
        let cmd = command(&c, seq, OpMode::CarrierHold, target, slew);
        let t = c.hw.time_ns();
        let a = c.controller.command(&cmd, t);
        assert_eq!(a.accepted, 1, "{target:?}: refused {}", a.reason);
        let dist = (0..3)
            .map(|i| (target[i] - start[i]).abs())
            .fold(0.0, f64::max);
        let settle = dist / slew + 0.3;
        let rows = run(&mut c, settle + 0.7);
        let (over, late) = judge(&rows, start, target, settle, |r| r.actual());
        println!(
            "carrier-hold {start:.2?} -> {target:?} at {slew}°/s: overshoot {:.3} %, \
             error after {settle:.3} s {:.3} % of {dist:.2}°",
            over * 100.0,
            late * 100.0
        );
        assert!(over <= 0.01, "overshoot {:.3} % of the move", over * 100.0);
        assert!(
            late <= 0.02,
            "{:.3} % off after {settle:.3} s",
            late * 100.0
        );
        start = rows.last().unwrap().actual();
    }
}

#[test]
fn a_world_hold_target_change_holds_the_camera_in_the_world() {
    // ideal sensors: the camera's attitude in {S} is what the estimate says
    let mut c = chain(&["sensors.ideal=true"]);
    run(&mut c, 2.0);
    let start = c.cycle().camera_world();
    let target = [3.0, -2.0, 6.0];
    let cmd = command(&c, 2, OpMode::WorldHold, target, 0.0);
    let t = c.hw.time_ns();
    assert_eq!(c.controller.command(&cmd, t).accepted, 1);
    let settle = 6.0 / 30.0 + 0.3;
    let rows = run(&mut c, settle + 2.0);
    let (over, late) = judge(&rows, start, target, settle, |r| r.camera_world());
    println!(
        "world-hold {start:.3?} -> {target:?}: overshoot {:.3} %, error after {settle:.3} s {:.3} %",
        over * 100.0,
        late * 100.0
    );
    assert!(over <= 0.01 && late <= 0.02);
}

#[test]
fn park_brakes_the_winches_at_stow_and_unpark_goes_back_smoothly() {
    let mut c = chain(&[]);
    run(&mut c, 1.0);
    let cmd = command(&c, 2, OpMode::CarrierHold, [0.0, 0.0, 8.0], 0.0);
    let t = c.hw.time_ns();
    assert_eq!(c.controller.command(&cmd, t).accepted, 1);
    run(&mut c, 1.0);
    let park = command(&c, 3, OpMode::Park, [0.0; 3], 0.0);
    let t = c.hw.time_ns();
    assert_eq!(c.controller.command(&park, t).accepted, 1);
    let rows = run(&mut c, 1.5);
    let braked = rows
        .iter()
        .position(|r| r.flags & shared_types::FLAG_BRAKED != 0)
        .expect("the drives brake once parked");
    // at stow (level relative to the catamaran) when the brake engages
    let at = rows[braked].actual();
    assert!(at.iter().all(|x| x.abs() < 0.05), "braked at {at:?}");
    assert!(rows[braked..]
        .iter()
        .all(|r| r.flags & shared_types::FLAG_BRAKED != 0));
    let held = rows.last().unwrap().actual();
    assert!(held.iter().all(|x| x.abs() < 0.1), "held at {held:?}");
    let unpark = command(&c, 4, OpMode::Unpark, [0.0; 3], 0.0);
    let t = c.hw.time_ns();
    assert_eq!(c.controller.command(&unpark, t).accepted, 1);
    let rows = run(&mut c, 2.0);
    // the release does not jolt the platform: within 0.2° of stow until it moves
    let hold_end = rows
        .iter()
        .position(|r| r.gamma_d_deg.abs() > 1e-9)
        .unwrap();
    let jolt = rows[..hold_end]
        .iter()
        .map(|r| r.actual().iter().fold(0.0f64, |m, x| m.max(x.abs())))
        .fold(0.0, f64::max);
    println!("unpark: {:.4}° from stow while the drives take over", jolt);
    assert!(jolt < 0.2, "{jolt}° while leaving the brake");
    assert!(rows.last().unwrap().flags & shared_types::FLAG_BRAKED == 0);
    let back = rows.last().unwrap().actual();
    assert!((back[2] - 8.0).abs() < 0.16, "back at {back:?}");
    let _ = PERIOD_NS;
}

/// A controller restarted in world-hold after the operator switched the
/// heading to `follow` goes on in the same frame {F}: the status it
/// answers names `follow` and the operator's τ, its frame's yaw is the one
/// the controller it replaces would have had, and the camera's pan in the
/// world does not jump back to the launch file's `lock` (a lock would hold
/// the pan still while the catamaran turns on).
#[test]
fn a_restarted_controller_keeps_the_heading_frame() {
    use controller::{ControllerStage, PointingResume};
    let sets = [
        "reference.scenario=world-hold",
        "sensors.ideal=true",
        "catamaran.turn_rate_deg_s=2",
    ];
    let mut c = chain(&sets);
    let mut twin = chain(&sets);
    for ch in [&mut c, &mut twin] {
        run(ch, 2.0);
        let t = ch.hw.time_ns();
        let cmd = command(
            ch,
            1,
            OpMode::HeadingFollow,
            [5f64.to_degrees(), 0.0, 0.0],
            0.0,
        );
        assert_eq!(ch.controller.command(&cmd, t).accepted, 1);
        run(ch, 6.0);
    }
    // The controller of `c` dies; its successor takes up its last status.
    let t = c.hw.time_ns();
    let last = c.controller.status(t);
    let resume = PointingResume::from_status(&last).expect("a state");
    assert_eq!(resume.heading, "follow");
    let cfg = LaunchConfig::load(None, &sets.map(String::from))
        .expect("config")
        .effective();
    let mut next = ControllerStage::with_operator(
        &cfg.controller,
        &cfg.reference,
        &cfg.operator,
        cfg.expected_disturbance(),
        &cfg.platform,
        7,
    )
    .expect("controller");
    next.resume_pointing(&resume).expect("resumed");
    c.controller = next;
    let after = run(&mut c, 3.0);
    let kept = run(&mut twin, 3.0);
    let s = c.controller.status(c.hw.time_ns());
    let s_twin = twin.controller.status(twin.hw.time_ns());
    assert_eq!(s.heading, 1, "the restarted controller holds a lock");
    assert_eq!(s.follow_tau_s, 5.0);
    assert!(
        (s.frame_yaw_rad - s_twin.frame_yaw_rad).abs() < 1e-3,
        "frame yaw {} rad against {} rad without the restart",
        s.frame_yaw_rad,
        s_twin.frame_yaw_rad
    );
    // The pan in the world goes on as without the restart.
    let worst = after
        .iter()
        .zip(&kept)
        .map(|(a, b)| (a.cam_gamma_s_deg - b.cam_gamma_s_deg).abs())
        .fold(0.0, f64::max);
    println!("camera pan after the restart: within {worst:.3}° of the run without it");
    assert!(
        worst < 0.5,
        "the pan left the run without the restart by {worst}°"
    );
}
