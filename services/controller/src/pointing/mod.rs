//! The operator's pointing: modes, targets, and the smooth moves between
//! them (`docs/operating.md`).
//!
//! What the controller follows is a *generator* ([`Gen`]): the launch
//! file's scenario, a hold in {S} (world-hold), a hold in {O}
//! (carrier-hold, park) or Eq. 53 (track-sine). A change of target or mode
//! never jumps: the new generator is blended in over a profile `s(t)`
//! rising monotonically from 0 to 1 ([`Profile`]), the output being
//! `(1 − s) · old + s · new` in Euler angles relative to {O}, with its
//! exact first and second derivatives. Both generators are smooth and `s`
//! has continuous first and second derivatives (a trapezoid of rate with
//! minimum-jerk edges), so the reference stays continuous in attitude,
//! rate and acceleration whatever happens, and a change during a change
//! blends from the blend (up to [`MAX_BLENDS`] at once).
//!
//! The profile's length makes the blend's own rate `ṡ · |new − old|` at
//! most the slew-rate limit: `T = D / slew + ramp` for a distance `D`
//! (the largest axis), at least `2 · ramp`. Nothing overshoots (`s` is
//! monotone), and the reference arrives at `T`.
//!
//! Every command is checked before anything changes ([`Pointing::command`]):
//! mode, numbers, time stamp, sequence number, range, the state (parked),
//! and reachability (the tension distribution at every attitude of the
//! move and of the hold, [`platform::workspace`]).

mod blend;
mod config;
mod reach;

pub use blend::{blend, Gen, Profile};
pub use config::{expected_disturbance, OperatorConfig, PointingResume};

use nalgebra::Vector3;
use platform::v3;
use platform::workspace::{Disturbance, Workspace};
use shared_types::{
    OpCommand, OpMode, PointingState, Refusal, FLAG_PARK_BRAKE, FLAG_REFERENCE_LIMITED,
};

use crate::reference::{CarrierAttitude, Ref, Reference, ReferenceConfig, Scenario};
use reach::in_euler_domain;

/// Target changes that may blend at once; one more is refused as `busy`.
pub const MAX_BLENDS: usize = 4;
/// Issuers whose last sequence number is remembered (the oldest is
/// forgotten first).
pub const ISSUERS: usize = 16;
/// A command stamped this far (ns) after the controller's clock is refused
/// as stale (one clock on the platform computer: only rounding, more is a
/// forged or corrupt stamp).
pub const FUTURE_TOLERANCE_NS: u64 = 50_000_000;

/// The park sequence.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Park {
    /// Not parking.
    None,
    /// Slewing to stow; `arrived`: when the move ended (s).
    Parking { arrived: Option<f64> },
    /// Braked at stow.
    Parked,
    /// Released at `since`; holding stow until `since + unpark_hold_s`.
    Unparking { since: f64 },
}

/// The mode a park returns to.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Resume {
    gen: Gen,
    state: PointingState,
    target: Vector3<f64>,
}

/// What one control cycle takes from the pointing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cycle {
    /// The reference, relative to {O}.
    pub reference: Ref,
    /// Flags for the torque command ([`FLAG_PARK_BRAKE`] while parked).
    pub flags: u32,
    /// The drives were just released from the park brake: the law starts
    /// again from s = 0 (its integrals ran against held cables).
    pub restart_law: bool,
}

/// The operator's pointing.
#[derive(Debug, Clone)]
pub struct Pointing {
    cfg: OperatorConfig,
    amplitude: f64,
    workspace: Workspace,
    /// The largest |angle| per axis the reference may take (rad): 90 % of
    /// the reach along that axis alone against the expected disturbance.
    limit: Vector3<f64>,
    /// Cycles whose reference was held at [`Self::limit`].
    limited_cycles: u64,
    limited_now: bool,
    tilt: [f64; 2],
    base: Gen,
    blends: [Option<(Gen, Profile)>; MAX_BLENDS],
    state: PointingState,
    target: Vector3<f64>,
    slew: f64,
    park: Park,
    resume: Resume,
    issuers: [(u32, u64); ISSUERS],
    issuer_next: usize,
    /// The last cycle's time, carrier and reference (what a command plans from).
    last_t: f64,
    last_ca: CarrierAttitude,
    last_ref: Option<Ref>,
    restart_pending: bool,
    /// A restart's pointing, taken up at the first estimate.
    resumed: Option<(PointingState, Vector3<f64>, f64, f64)>,
    /// Track-sine's time origin (scenario s): the sine in force, or the
    /// last one, is of t − `sine_t0`.
    sine_t0: f64,
    accepted: u64,
    refused: u64,
}

impl Pointing {
    /// The pointing of a run whose launch file says `reference` (the
    /// initial mode: world-hold, hold and sine are the operator's modes of
    /// the same name; step stays the scenario until a command comes).
    /// The reachability check is that of the platform `p` against `dist`.
    pub fn new(
        cfg: &OperatorConfig,
        reference: &ReferenceConfig,
        p: &platform::params::PlatformParams,
        dist: Disturbance,
    ) -> Self {
        let d = |v: [f64; 3]| v3(v).map(f64::to_radians);
        let (state, target) = match reference.scenario {
            Scenario::WorldHold => (PointingState::WorldHold, d(reference.hold_deg)),
            Scenario::Hold => (PointingState::CarrierHold, d(reference.hold_deg)),
            Scenario::Sine => (PointingState::TrackSine, Vector3::zeros()),
            Scenario::Step => (PointingState::Scenario, d(reference.step_to_deg)),
        };
        let slew = cfg.slew_max_deg_s.to_radians();
        let workspace = Workspace::new(p, dist);
        let step = 0.25f64.to_radians();
        let limit = Vector3::from_fn(|i, _| {
            let reach = |sign| workspace.reach_along(i, sign, step, 1.5);
            0.9 * reach(1.0).min(reach(-1.0))
        });
        Pointing {
            cfg: cfg.clone(),
            amplitude: reference.amplitude_deg.to_radians(),
            workspace,
            limit,
            limited_cycles: 0,
            limited_now: false,
            tilt: dist.carrier_tilt_rad,
            base: Gen::Scenario,
            blends: [None; MAX_BLENDS],
            state,
            target,
            slew,
            park: Park::None,
            resume: Resume {
                gen: Gen::Scenario,
                state,
                target,
            },
            issuers: [(0, 0); ISSUERS],
            issuer_next: 0,
            last_t: 0.0,
            last_ca: CarrierAttitude {
                theta_o: Vector3::zeros(),
                omega_o: Vector3::zeros(),
                alpha_o: Vector3::zeros(),
            },
            last_ref: None,
            restart_pending: false,
            resumed: None,
            sine_t0: 0.0,
            accepted: 0,
            refused: 0,
        }
    }

    /// Takes up the pointing `r` of the controller this one replaces (a
    /// restart). Refused, with the reason, when it names no state or its
    /// numbers are not usable: the launch file's pointing stays.
    pub fn resume(&mut self, r: &PointingResume) -> Result<(), String> {
        let state = PointingState::ALL
            .into_iter()
            .find(|s| s.name() == r.state)
            .ok_or_else(|| format!("unknown state {:?}", r.state))?;
        let target = v3(r.target_rad);
        let max = self.cfg.slew_max_deg_s.to_radians();
        if !target.iter().all(|x| x.is_finite()) || in_euler_domain(&target).is_err() {
            return Err(format!("target {:?} rad is not usable", r.target_rad));
        }
        let slew = if r.slew_rad_s.is_finite() && r.slew_rad_s > 0.0 {
            r.slew_rad_s.min(max)
        } else {
            max
        };
        if !r.sine_t0_s.is_finite() {
            return Err(format!("sine t0 {} s is not usable", r.sine_t0_s));
        }
        if state != PointingState::Scenario {
            self.resumed = Some((state, target, slew, r.sine_t0_s));
        }
        Ok(())
    }

    /// The first cycle of a resumed controller, at the estimated attitude
    /// `theta` (relative to {O}): the reference starts there (no jump
    /// whatever the platform did while no controller ran) and is blended
    /// into the resumed mode at its slew; a parked platform stays parked.
    pub fn begin_at(
        &mut self,
        theta: &Vector3<f64>,
        t: f64,
        ca: &CarrierAttitude,
        scenario: &Reference,
    ) {
        self.begin(Some(theta), t, ca, scenario);
    }

    /// The first cycle of a resumed controller whose chain does not serve:
    /// the other chain's controller holds the platform on the reference of
    /// the same mode, so the resumed mode is in force at once, no blend
    /// (a blend from where the platform is would lag the other chain's
    /// reference, and the handover back would jump).
    pub fn begin_on_reference(&mut self, t: f64, ca: &CarrierAttitude, scenario: &Reference) {
        self.begin(None, t, ca, scenario);
    }

    /// [`Self::begin_at`] `theta`, or without a blend.
    fn begin(
        &mut self,
        theta: Option<&Vector3<f64>>,
        t: f64,
        ca: &CarrierAttitude,
        scenario: &Reference,
    ) {
        let Some((state, target, slew, sine_t0)) = self.resumed.take() else {
            return;
        };
        let stow = v3(self.cfg.stow_deg).map(f64::to_radians);
        if let Some(theta) = theta {
            self.base = Gen::Carrier(*theta);
        }
        self.blends = [None; MAX_BLENDS];
        self.slew = slew;
        self.sine_t0 = sine_t0;
        let (gen, park, state, target) = match state {
            PointingState::WorldHold => (Gen::World(target), Park::None, state, target),
            PointingState::CarrierHold => (Gen::Carrier(target), Park::None, state, target),
            PointingState::TrackSine => (
                Gen::Sine {
                    a: self.amplitude,
                    t0: sine_t0,
                },
                Park::None,
                state,
                Vector3::zeros(),
            ),
            PointingState::Parked => {
                // the drives hold the cables: stay braked where it is held
                self.base = Gen::Carrier(stow);
                self.park = Park::Parked;
                self.state = PointingState::Parked;
                self.target = stow;
                return;
            }
            // parking goes on; unparking ends at stow, in carrier-hold
            PointingState::Parking => (
                Gen::Carrier(stow),
                Park::Parking { arrived: None },
                PointingState::Parking,
                stow,
            ),
            PointingState::Unparking | PointingState::Scenario => (
                Gen::Carrier(stow),
                Park::None,
                PointingState::CarrierHold,
                stow,
            ),
        };
        match theta {
            Some(theta) => {
                let from = Gen::Carrier(*theta).at(t, ca, scenario);
                let to = gen.at(t, ca, scenario);
                let _ = self.push(gen, &from, &to, t, slew);
            }
            None => self.base = gen,
        }
        self.park = park;
        self.state = state;
        self.target = target;
    }

    /// Track-sine's time origin (scenario s): its Eq. 53 is of t − t₀.
    pub fn sine_t0(&self) -> f64 {
        self.sine_t0
    }

    /// The state in force.
    pub fn state(&self) -> PointingState {
        self.state
    }

    /// The target in force (rad, in the frame of the state).
    pub fn target(&self) -> Vector3<f64> {
        self.target
    }

    /// The slew-rate limit in force (rad/s).
    pub fn slew(&self) -> f64 {
        self.slew
    }

    /// True while a change is still blending in.
    pub fn moving(&self) -> bool {
        self.blends[0].is_some()
    }

    /// The reference of the last cycle (relative to {O}), if any.
    pub fn last_reference(&self) -> Option<Ref> {
        self.last_ref
    }

    /// The reference's limit per axis (rad).
    pub fn limit(&self) -> Vector3<f64> {
        self.limit
    }

    /// Whether the last cycle's reference was held at the limit, and the
    /// cycles it was so far.
    pub fn limited(&self) -> (bool, u64) {
        (self.limited_now, self.limited_cycles)
    }

    /// Commands accepted and refused so far.
    pub fn totals(&self) -> (u64, u64) {
        (self.accepted, self.refused)
    }

    /// The blended output at `t` without changing anything.
    fn eval(&self, t: f64, ca: &CarrierAttitude, scenario: &Reference) -> Ref {
        let mut out = self.base.at(t, ca, scenario);
        for (g, p) in self.blends.iter().flatten() {
            out = blend(&out, &g.at(t, ca, scenario), p.at(t));
        }
        out
    }

    /// Drops every blend that has ended (the newest ended one becomes the base).
    fn prune(&mut self, t: f64) {
        let Some(k) = (0..MAX_BLENDS)
            .rev()
            .find(|&k| self.blends[k].is_some_and(|(_, p)| t >= p.end()))
        else {
            return;
        };
        if let Some((g, _)) = self.blends[k] {
            self.base = g;
        }
        let mut next = [None; MAX_BLENDS];
        for (i, b) in self.blends[k + 1..].iter().enumerate() {
            next[i] = *b;
        }
        self.blends = next;
    }

    /// One control cycle at scenario time `t` with the carrier estimate `ca`.
    pub fn cycle(&mut self, t: f64, ca: &CarrierAttitude, scenario: &Reference) -> Cycle {
        self.prune(t);
        self.advance_park(t, ca, scenario);
        let mut reference = self.eval(t, ca, scenario);
        self.limited_now = false;
        for i in 0..3 {
            let l = self.limit[i];
            // (a NaN passes: the controller refuses what follows from it)
            if reference.theta_d[i].abs() > l {
                reference.theta_d[i] = reference.theta_d[i].clamp(-l, l);
                reference.theta_d_dot[i] = 0.0;
                reference.theta_d_ddot[i] = 0.0;
                self.limited_now = true;
            }
        }
        self.limited_cycles += u64::from(self.limited_now);
        self.last_t = t;
        self.last_ca = *ca;
        self.last_ref = Some(reference);
        let mut flags = if self.park == Park::Parked {
            FLAG_PARK_BRAKE
        } else {
            0
        };
        if self.limited_now {
            flags |= FLAG_REFERENCE_LIMITED;
        }
        let restart_law = std::mem::take(&mut self.restart_pending);
        Cycle {
            reference,
            flags,
            restart_law,
        }
    }

    /// The park sequence's progress at `t`.
    fn advance_park(&mut self, t: f64, ca: &CarrierAttitude, scenario: &Reference) {
        match self.park {
            Park::Parking { arrived: None } if !self.moving() => {
                self.park = Park::Parking { arrived: Some(t) };
            }
            Park::Parking { arrived: Some(a) } if t - a >= self.cfg.park_settle_s => {
                self.park = Park::Parked;
                self.state = PointingState::Parked;
            }
            Park::Unparking { since } if t - since >= self.cfg.unpark_hold_s => {
                let r = self.resume;
                self.park = Park::None;
                self.state = r.state;
                self.target = r.target;
                let from = self.eval(t, ca, scenario);
                let to = r.gen.at(t, ca, scenario);
                let _ = self.push(r.gen, &from, &to, t, self.cfg.slew_max_deg_s.to_radians());
            }
            _ => {}
        }
    }

    /// Blends `gen` in from `from` (the output now) towards `to` (its value
    /// now) at `slew`; `Busy` if [`MAX_BLENDS`] are in flight.
    fn push(&mut self, gen: Gen, from: &Ref, to: &Ref, t0: f64, slew: f64) -> Result<(), Refusal> {
        let Some(slot) = self.blends.iter().position(Option::is_none) else {
            return Err(Refusal::Busy);
        };
        let d = (to.theta_d - from.theta_d).amax();
        self.blends[slot] = Some((gen, Profile::new(t0, d, slew, self.cfg.ramp_s)));
        Ok(())
    }

    /// Whether `cmd`'s sequence number is newer than its issuer's last one
    /// (and remembers it).
    fn fresh_sequence(&mut self, cmd: &OpCommand) -> bool {
        let pid = cmd.issuer_pid;
        let seq = cmd.header.seq;
        if let Some(e) = self.issuers.iter_mut().find(|e| e.0 == pid && e.1 != 0) {
            if seq <= e.1 {
                return false;
            }
            e.1 = seq;
            return true;
        }
        self.issuers[self.issuer_next] = (pid, seq.max(1));
        self.issuer_next = (self.issuer_next + 1) % ISSUERS;
        true
    }

    /// Judges and, if accepted, carries out `cmd`, at `now_ns` on the clock
    /// of its stamps. The change starts at the next cycle; a refused
    /// command changes nothing (but its sequence number is used up).
    pub fn command(
        &mut self,
        cmd: &OpCommand,
        now_ns: u64,
        scenario: &Reference,
    ) -> Result<(), Refusal> {
        let result = self.judge(cmd, now_ns, scenario);
        match result {
            Ok(()) => self.accepted += 1,
            Err(_) => self.refused += 1,
        }
        result
    }

    fn judge(&mut self, cmd: &OpCommand, now_ns: u64, scenario: &Reference) -> Result<(), Refusal> {
        let mode = OpMode::from_code(cmd.mode).ok_or(Refusal::UnknownMode)?;
        let target = v3(cmd.target);
        if !(target.iter().all(|x| x.is_finite()) && cmd.slew_rad_s.is_finite()) {
            return Err(Refusal::NonFinite);
        }
        let stamp = cmd.header.stamp_ns;
        let stale_ns = (self.cfg.stale_after_ms * 1e6) as u64;
        if stamp > now_ns.saturating_add(FUTURE_TOLERANCE_NS)
            || now_ns.saturating_sub(stamp) > stale_ns
        {
            return Err(Refusal::Stale);
        }
        if !self.fresh_sequence(cmd) {
            return Err(Refusal::Replayed);
        }
        match mode {
            // the heading policy is the controller's frame, not a move:
            // the caller applies it (`ControllerStage::command`)
            OpMode::HeadingLock => return Ok(()),
            OpMode::HeadingFollow => {
                let tau = target.x;
                return if tau == 0.0 || (0.1..=600.0).contains(&tau) {
                    Ok(())
                } else {
                    Err(Refusal::OutOfRange)
                };
            }
            _ => {}
        }
        let slew = self.slew_of(cmd.slew_rad_s)?;
        let t0 = self.last_t + shared_types::PERIOD_NS as f64 * 1e-9;
        let ca = self.last_ca;
        let from = self.eval(t0, &ca, scenario);
        let (gen, state) = match mode {
            OpMode::Status | OpMode::HeadingLock | OpMode::HeadingFollow => return Ok(()),
            OpMode::Unpark => {
                if self.park != Park::Parked {
                    return Err(Refusal::NotParked);
                }
                self.park = Park::Unparking { since: t0 };
                self.state = PointingState::Unparking;
                self.restart_pending = true;
                return Ok(());
            }
            _ if matches!(self.park, Park::Parked | Park::Unparking { .. }) => {
                return Err(Refusal::Parked);
            }
            OpMode::WorldHold => {
                in_euler_domain(&target)?;
                self.reachable_world(&target, &from, &ca)?;
                (Gen::World(target), PointingState::WorldHold)
            }
            OpMode::CarrierHold => {
                in_euler_domain(&target)?;
                self.reachable_path(&from.theta_d, &target)?;
                (Gen::Carrier(target), PointingState::CarrierHold)
            }
            OpMode::TrackSine => {
                let a = self.amplitude;
                self.reachable_sine(&from.theta_d, a)?;
                self.sine_t0 = t0;
                (Gen::Sine { a, t0 }, PointingState::TrackSine)
            }
            OpMode::Park => {
                let stow = v3(self.cfg.stow_deg).map(f64::to_radians);
                self.reachable_path(&from.theta_d, &stow)?;
                (Gen::Carrier(stow), PointingState::Parking)
            }
        };
        let to = gen.at(t0, &ca, scenario);
        let resume = Resume {
            gen: self.final_gen(),
            state: self.state,
            target: self.target,
        };
        self.push(gen, &from, &to, t0, slew)?;
        if mode == OpMode::Park {
            if self.park == Park::None {
                self.resume = resume;
            }
            self.park = Park::Parking { arrived: None };
        } else {
            self.park = Park::None;
        }
        self.state = state;
        self.target = match gen {
            Gen::World(x) | Gen::Carrier(x) => x,
            _ => Vector3::zeros(),
        };
        self.slew = slew;
        Ok(())
    }

    /// The generator everything converges to (the newest blend's, or the base).
    fn final_gen(&self) -> Gen {
        self.blends
            .iter()
            .flatten()
            .last()
            .map_or(self.base, |(g, _)| *g)
    }
}
