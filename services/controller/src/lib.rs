//! The controller stage: the estimated state and the reference in, the
//! desired cable torque in {P} out.
//!
//! Three laws behind one trait ([`laws::ControlLaw`]): the paper's DIGFTSMC
//! (default), GFTSMC and SMC, with the gains of the launch file (Table 2 as
//! defaults) and the reference of [`mod@reference`].

pub mod config;
pub mod heading;
pub mod laws;
pub mod pointing;
pub mod reference;

pub use config::{ControllerConfig, Kind, SurfaceInit, Switching};
pub use pointing::{expected_disturbance, OperatorConfig, Pointing, PointingResume};
pub use reference::{CarrierAttitude, Ref, Reference, ReferenceConfig, Scenario, Shaping};

use laws::{ControlLaw, Digftsmc, Gftsmc, Law, Plant, Smc};
use nalgebra::Vector3;
use platform::dynamics::{Body, CarrierState};
use platform::params::{ParamError, PlatformParams};
use platform::rotation::EulerTrig;
use platform::workspace::Disturbance;
use platform::{a3, v3};
use shared_types::*;

/// A controller whose first estimate is of a cycle before this one started
/// with the run (`docs/model.md` R13): the start-up of a process stack can
/// cost the first sample or two (a stage that wakes late takes the newest
/// of its queued samples), and the run's start must not depend on it. Any
/// later first estimate is a restart or a resumed run, and starts
/// bumplessly (a restart comes later than this: the supervisor waits
/// `supervisor.backoff_initial_ms`, 20 ms by default, before it starts the
/// new process, which then still has to come up).
pub const START_WINDOW_CYCLES: u64 = 20;

/// The controller stage.
#[derive(Debug, Clone)]
pub struct ControllerStage {
    cfg: ControllerConfig,
    reference: Reference,
    pointing: Pointing,
    law: Law,
    body: Body,
    inertia: Vector3<f64>,
    ranges: Ranges,
    epoch: u32,
    seq: u64,
    last_cycle: Option<u64>,
    last_good: [f64; 3],
    rejected: u64,
    status_seq: u64,
    /// The frame world-hold holds the camera in (`[operator] heading`).
    heading: heading::HeadingFrame,
    /// Whether the last estimate said the drives were braked.
    braked: bool,
    /// Brake onsets seen in the estimates.
    brakes_seen: u64,
    /// This controller is the standby chain's (`controller-b`).
    standby: bool,
    /// Cycles in which the other chain's command acted and this law
    /// tracked.
    tracking_cycles: u64,
    /// Of those, the cycles it tracked the other chain's own surfaces (the
    /// rest: at zero, the other's being unknown or old).
    tracked_peer_cycles: u64,
    /// The other chain's controller's last valid surfaces, with their cycle.
    peer: Option<(u64, [Vector3<f64>; 2])>,
}

/// The other chain's surfaces are tracked while their cycle is at most this
/// many cycles from the estimate being stepped on (the other chain may be
/// a cycle ahead: the primary runs first).
pub const PEER_MAX_AGE_CYCLES: u64 = 2;

impl ControllerStage {
    /// A controller for `cfg` following `reference` on the platform `p`,
    /// with the default `[operator]` and no disturbance expected.
    pub fn new(
        cfg: &ControllerConfig,
        reference: &ReferenceConfig,
        p: &PlatformParams,
        epoch: u32,
    ) -> Result<Self, ParamError> {
        let calm = Disturbance {
            wave_torque_nm: 0.0,
            carrier_tilt_rad: [0.0; 2],
            heave_accel_mps2: 0.0,
        };
        Self::with_operator(cfg, reference, &OperatorConfig::default(), calm, p, epoch)
    }

    /// The same with the operator's settings `op`, a target being
    /// reachable when it can be held against `dist`.
    pub fn with_operator(
        cfg: &ControllerConfig,
        reference: &ReferenceConfig,
        op: &OperatorConfig,
        dist: Disturbance,
        p: &PlatformParams,
        epoch: u32,
    ) -> Result<Self, ParamError> {
        cfg.validate()?;
        reference.validate()?;
        op.validate()?;
        p.validate()?;
        let dt = PERIOD_NS as f64 * 1e-9;
        let inertia = v3(p.inertia_p_kgm2);
        let scale = cfg.boundary_layer_scale;
        let law = match cfg.kind {
            Kind::Digftsmc => Law::Digftsmc(Digftsmc::new(
                &cfg.digftsmc,
                cfg.switching,
                scale,
                dt,
                &inertia,
            )),
            Kind::Gftsmc => Law::Gftsmc(Gftsmc::new(&cfg.gftsmc, cfg.switching, scale, dt)),
            Kind::Smc => Law::Smc(Smc::new(&cfg.smc, cfg.switching, scale, dt)),
        };
        Ok(ControllerStage {
            cfg: cfg.clone(),
            reference: Reference::new(reference),
            pointing: Pointing::new(op, reference, p, dist),
            law,
            body: Body::new(p),
            inertia,
            ranges: Ranges::default(),
            epoch,
            seq: 0,
            last_cycle: None,
            last_good: [0.0; 3],
            rejected: 0,
            status_seq: 0,
            heading: heading::HeadingFrame::new(op.heading, op.follow_tau_s),
            braked: false,
            brakes_seen: 0,
            standby: false,
            tracking_cycles: 0,
            tracked_peer_cycles: 0,
            peer: None,
        })
    }

    /// Inputs refused so far.
    pub fn rejected(&self) -> u64 {
        self.rejected
    }

    /// Cycles this law tracked the other chain (the other chain's command
    /// acted), and of those the cycles it took the other's surfaces.
    pub fn tracking_cycles(&self) -> (u64, u64) {
        (self.tracking_cycles, self.tracked_peer_cycles)
    }

    /// The other chain's controller published `cmd` (`b/ctrl/torque` for
    /// the primary, `ctrl/torque` for the standby): its surfaces are what
    /// this law starts from while it tracks. A command that is degraded,
    /// invalid or of another law is ignored.
    pub fn observe_peer(&mut self, cmd: &TorqueCmd) {
        let ok = cmd.validate(&self.ranges).is_ok()
            && cmd.header.flags & (FLAG_DEGRADED | FLAGS_FATAL) == 0
            && cmd.controller == controller_id(self.cfg.kind);
        if ok {
            self.peer = Some((cmd.header.cycle, [v3(cmd.s1), v3(cmd.s2)]));
        }
    }

    /// Makes this the standby chain's controller (`standby`) or the
    /// primary's: which of the two acts the estimates say
    /// (`FLAG_STANDBY_SERVES`); the one that does not tracks.
    pub fn set_standby(&mut self, standby: bool) {
        self.standby = standby;
    }

    /// Brake onsets seen so far (the drives' `FLAG_BRAKED` rising in the
    /// estimates).
    pub fn brakes_seen(&self) -> u64 {
        self.brakes_seen
    }

    /// The law's sliding variables of the last step.
    pub fn surfaces(&self) -> [Vector3<f64>; 2] {
        self.law.surfaces()
    }

    /// The reference at scenario time `t` for the carrier estimate `ca`.
    pub fn reference(&self, t: f64, ca: &CarrierAttitude) -> Ref {
        self.reference.at(t, ca)
    }

    fn degraded(&mut self, est: &EstState, now_ns: u64) -> TorqueCmd {
        self.rejected += 1;
        let header = Header::derived(&est.header, self.seq, self.epoch, now_ns, FLAG_DEGRADED);
        self.seq += 1;
        TorqueCmd {
            header,
            torque_p: self.last_good,
            theta: [0.0; 3],
            theta_d: [0.0; 3],
            omega_d: [0.0; 3],
            s1: [0.0; 3],
            s2: [0.0; 3],
            controller: controller_id(self.cfg.kind),
            _pad: 0,
        }
    }

    /// Whether the other chain's command acted in the cycle before `est`
    /// (its `FLAG_STANDBY_SERVES`): this law then tracks.
    fn tracks(&self, est: &EstState) -> bool {
        self.tracks_after(&est.header)
    }

    /// Whether a step on the estimate of `header` tracks the other chain
    /// (the process then reads the other's surfaces first,
    /// [`Self::observe_peer`]; the chain that acts does not need them).
    pub fn tracks_after(&self, header: &Header) -> bool {
        (header.flags & FLAG_STANDBY_SERVES != 0) != self.standby
    }

    /// One control step on the estimate `est`, at `now_ns`.
    pub fn step(&mut self, est: &EstState, now_ns: u64) -> TorqueCmd {
        if est.validate(&self.ranges).is_err() || est.header.flags & FLAGS_FATAL != 0 {
            return self.degraded(est, now_ns);
        }
        let cycle = est.header.cycle;
        let period = PERIOD_NS as f64 * 1e-9;
        let dt = match self.last_cycle {
            Some(c) if cycle > c => ((cycle - c) as f64 * period).min(10.0 * period),
            Some(_) => return self.degraded(est, now_ns), // not newer than the last
            None => {
                // The paper's ∫₀ᵗ at the start of the run; a start mid-run
                // (a restart, a resumed run) is bumpless.
                if cycle >= START_WINDOW_CYCLES || self.cfg.surface_init == SurfaceInit::ZeroSurface
                {
                    self.law.start_at_zero_surface();
                }
                let ca = self.heading.apply(
                    &CarrierAttitude {
                        theta_o: v3(est.theta_o),
                        omega_o: v3(est.omega_o),
                        alpha_o: v3(est.alpha_o),
                    },
                    0.0,
                );
                let t = cycle as f64 * period;
                if self.tracks(est) {
                    self.pointing.begin_on_reference(t, &ca, &self.reference);
                } else {
                    self.pointing
                        .begin_at(&v3(est.theta), t, &ca, &self.reference);
                }
                period
            }
        };
        self.last_cycle = Some(cycle);
        let t = cycle as f64 * period;
        let theta = v3(est.theta);
        let omega_p = v3(est.omega_p);
        let carrier = CarrierState {
            omega_o: v3(est.omega_o),
            alpha_o: v3(est.alpha_o),
            specific_force_o: v3(est.specific_force_o),
        };
        let ca = self.heading.apply(
            &CarrierAttitude {
                theta_o: v3(est.theta_o),
                omega_o: carrier.omega_o,
                alpha_o: carrier.alpha_o,
            },
            dt,
        );
        let cyc = self.pointing.cycle(t, &ca, &self.reference);
        // While the drives hold the cables (braked, or blending out of the
        // brake) the torque does not reach the platform: the law does not
        // integrate an error it cannot act on, and takes over at the
        // release with the integrals it had before the brake.
        let braked = est.header.flags & FLAG_BRAKED != 0;
        if cyc.restart_law {
            self.law.start_at_zero_surface();
        }
        if braked {
            self.law.hold_integrals();
        }
        // The other chain's command acted in the cycle before: this law's
        // integrals would wind up against an error its torque does not act
        // on (the two estimates differ by a sample one chain missed). It
        // tracks instead: its surfaces start where the other chain's law
        // last had them (at zero, as at a bumpless start, when those are
        // unknown or old), so that when its chain serves its torque goes on
        // from the other's without a step.
        if self.tracks(est) {
            match self.peer {
                Some((c, s)) if c.abs_diff(cycle) <= PEER_MAX_AGE_CYCLES => {
                    self.law.start_at_surfaces(s);
                    self.tracked_peer_cycles += 1;
                }
                _ => self.law.start_at_zero_surface(),
            }
            self.tracking_cycles += 1;
        }
        if braked && !self.braked {
            self.brakes_seen += 1;
        }
        self.braked = braked;
        let r = cyc.reference;
        let trig = EulerTrig::of(&theta);
        let rot = trig.rotation();
        let plant = Plant {
            theta,
            trig,
            omega_p,
            inertia: self.inertia,
            gyroscopic: self.body.gyroscopic(&omega_p),
            m_g: self.body.gravity_torque_p(&rot),
            m_ca: -self.body.carrier_torque_p(&rot, &omega_p, &carrier),
        };
        let out = self.law.step(&plant, &r, dt);
        if !out
            .torque_p
            .iter()
            .chain(out.omega_d.iter())
            .all(|x| x.is_finite())
        {
            return self.degraded(est, now_ns);
        }
        let lim = self.cfg.torque_limit_nm;
        let mut flags = cyc.flags;
        let torque = out.torque_p.map(|m| {
            if m.abs() > lim {
                flags |= FLAG_TORQUE_LIMITED;
            }
            m.clamp(-lim, lim)
        });
        self.last_good = a3(&torque);
        let surfaces = self.law.surfaces();
        let header = Header::derived(&est.header, self.seq, self.epoch, now_ns, flags);
        self.seq += 1;
        TorqueCmd {
            header,
            torque_p: self.last_good,
            theta: est.theta,
            theta_d: a3(&r.theta_d),
            omega_d: a3(&out.omega_d),
            s1: a3(&surfaces[0]),
            s2: a3(&surfaces[1]),
            controller: controller_id(self.cfg.kind),
            _pad: 0,
        }
    }
}

impl ControllerStage {
    /// The pointing (mode, target, moves).
    pub fn pointing(&self) -> &Pointing {
        &self.pointing
    }

    /// Takes up the operator's pointing of the controller this one
    /// replaces (see [`Pointing::resume`]), from the first estimate on.
    pub fn resume_pointing(&mut self, r: &pointing::PointingResume) -> Result<(), String> {
        self.pointing.resume(r)?;
        let policy = match r.heading.as_str() {
            "" => return Ok(()),
            "lock" => heading::HeadingPolicy::Lock,
            "follow" => heading::HeadingPolicy::Follow,
            h => return Err(format!("unknown heading policy {h:?}")),
        };
        self.heading.resume(policy, r.follow_tau_s, r.frame_yaw_rad)
    }

    /// Judges and carries out the operator's command `cmd` at `now_ns`
    /// (the clock of its stamp); the answer, with the mode and target now
    /// in force. The change starts at the next control cycle.
    pub fn command(&mut self, cmd: &OpCommand, now_ns: u64) -> OpStatus {
        let answer = self.pointing.command(cmd, now_ns, &self.reference);
        let mut s = self.status(now_ns);
        s.command_seq = cmd.header.seq;
        s.issuer_pid = cmd.issuer_pid;
        s.command_mode = cmd.mode;
        s.command_target = cmd.target;
        s.command_slew_rad_s = cmd.slew_rad_s;
        match answer {
            Ok(()) => {
                s.accepted = 1;
                match OpMode::from_code(cmd.mode) {
                    Some(OpMode::HeadingLock) => {
                        self.heading.set(heading::HeadingPolicy::Lock, 0.0)
                    }
                    Some(OpMode::HeadingFollow) => self
                        .heading
                        .set(heading::HeadingPolicy::Follow, cmd.target[0]),
                    _ => {}
                }
                s.heading = u32::from(self.heading.policy() == heading::HeadingPolicy::Follow);
                s.follow_tau_s = self.heading.tau_s();
            }
            Err(r) => s.reason = r as u32,
        }
        s
    }

    /// The unprompted status at `now_ns` (`command_seq == 0`).
    pub fn status(&mut self, now_ns: u64) -> OpStatus {
        let p = &self.pointing;
        let (accepted_total, refused_total) = p.totals();
        let header = Header {
            seq: self.status_seq,
            cycle: self.last_cycle.unwrap_or(0),
            origin_ns: now_ns,
            stamp_ns: now_ns,
            epoch: self.epoch,
            flags: if p.limited().0 {
                FLAG_REFERENCE_LIMITED
            } else {
                0
            },
        };
        self.status_seq += 1;
        OpStatus {
            header,
            state: p.state() as u32,
            moving: u32::from(p.moving()),
            target: a3(&p.target()),
            slew_rad_s: p.slew(),
            reference: p.last_reference().map_or([0.0; 3], |r| a3(&r.theta_d)),
            accepted_total,
            refused_total,
            heading: u32::from(self.heading.policy() == heading::HeadingPolicy::Follow),
            follow_tau_s: self.heading.tau_s(),
            frame_yaw_rad: self.heading.yaw(),
            sine_t0_s: p.sine_t0(),
            ..OpStatus::default()
        }
    }
}

/// The wire identifier of a law.
pub fn controller_id(k: Kind) -> u32 {
    match k {
        Kind::Digftsmc => ControllerId::Digftsmc as u32,
        Kind::Gftsmc => ControllerId::Gftsmc as u32,
        Kind::Smc => ControllerId::Smc as u32,
    }
}
