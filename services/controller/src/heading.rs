//! The heading policy of world-hold (`[operator] heading`): no IMU holds an
//! absolute heading, so the yaw of "the world" the camera is held in is a
//! choice.
//!
//! - `lock`: the world frame {S} of the estimator (or, after a `follow`, a
//!   frame frozen at the yaw it had then). Its yaw is the gyros' (or the
//!   heading source's, when the platform has one): without a heading
//!   source it drifts as the gyros' bias about the vertical does
//!   (`docs/model.md`, "Heading").
//! - `follow`: a frame {F} level in {S} whose yaw follows the catamaran's
//!   heading through a first-order low-pass of time constant
//!   `follow_tau_s`, as a handheld gimbal's pan-follow does. Roll and pitch
//!   stay held in the world; the pan lags the catamaran's turns by τ and
//!   settles on it, so a drifting heading estimate moves {F} and {O}
//!   together and the camera's pan relative to the catamaran does not drift.
//!
//! [`HeadingFrame::apply`] turns the carrier's attitude, rate and angular
//! acceleration relative to {S} into those relative to {F}; every
//! world-hold reference is then computed in {F}. Relative to {O} nothing
//! changes (carrier-hold, park).

use nalgebra::Vector3;
use platform::rotation::{wrap_pi, EulerTrig};
use serde::{Deserialize, Serialize};

use crate::reference::CarrierAttitude;

/// `[operator] heading`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum HeadingPolicy {
    /// Hold the camera's heading in {S}.
    #[default]
    Lock,
    /// The camera's pan follows the catamaran's heading, low-passed.
    Follow,
}

impl HeadingPolicy {
    pub fn name(self) -> &'static str {
        match self {
            HeadingPolicy::Lock => "lock",
            HeadingPolicy::Follow => "follow",
        }
    }
}

/// The frame world-hold holds the camera in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeadingFrame {
    policy: HeadingPolicy,
    tau_s: f64,
    /// Yaw of {F} in {S} and its rate (rad, rad/s).
    psi: f64,
    psi_dot: f64,
    started: bool,
}

impl HeadingFrame {
    /// A frame for `policy` with the follow time constant `tau_s` (> 0).
    pub fn new(policy: HeadingPolicy, tau_s: f64) -> Self {
        HeadingFrame {
            policy,
            tau_s: if tau_s.is_finite() && tau_s > 0.0 {
                tau_s
            } else {
                1.0
            },
            psi: 0.0,
            psi_dot: 0.0,
            started: false,
        }
    }

    pub fn policy(&self) -> HeadingPolicy {
        self.policy
    }

    /// The follow time constant (s).
    pub fn tau_s(&self) -> f64 {
        self.tau_s
    }

    /// Switch to `policy` (an operator's command), with the time constant
    /// `tau_s` when it is > 0. Continuous: `lock` freezes the frame where
    /// it is (the camera keeps the heading it has), `follow` low-passes it
    /// on from there toward the catamaran's heading.
    pub fn set(&mut self, policy: HeadingPolicy, tau_s: f64) {
        if tau_s.is_finite() && tau_s > 0.0 {
            self.tau_s = tau_s;
        }
        if policy == HeadingPolicy::Follow && self.policy == HeadingPolicy::Lock {
            // from a lock the frame starts where the lock held it
            self.started = true;
        }
        self.policy = policy;
        self.psi_dot = 0.0;
    }

    /// The yaw of {F} in {S} (rad).
    pub fn yaw(&self) -> f64 {
        self.psi
    }

    /// Takes up the frame of the controller this one replaces: its
    /// `policy`, time constant and yaw of {F} in {S}. Refused when the
    /// numbers are not usable (the frame stays as it is).
    pub fn resume(&mut self, policy: HeadingPolicy, tau_s: f64, yaw: f64) -> Result<(), String> {
        if !(yaw.is_finite() && tau_s.is_finite() && tau_s > 0.0) {
            return Err(format!(
                "heading frame yaw {yaw} rad, τ {tau_s} s is not usable"
            ));
        }
        self.policy = policy;
        self.tau_s = tau_s;
        self.psi = wrap_pi(yaw);
        self.psi_dot = 0.0;
        // a follow goes on from the frame it had; a lock holds it (0: {S})
        self.started = policy == HeadingPolicy::Follow;
        Ok(())
    }

    /// The carrier relative to the frame, one step of `dt` later. In
    /// `follow` the frame starts at the catamaran's heading.
    pub fn apply(&mut self, ca: &CarrierAttitude, dt: f64) -> CarrierAttitude {
        if self.policy == HeadingPolicy::Lock {
            if self.psi == 0.0 {
                return *ca;
            }
            // a lock after a follow: the frame frozen at its yaw
            let mut out = *ca;
            out.theta_o.z = wrap_pi(ca.theta_o.z - self.psi);
            return out;
        }
        let trig = EulerTrig::of(&ca.theta_o);
        let yaw_rate = (trig.jp() * ca.omega_o).z;
        let tau = self.tau_s;
        if !(self.started && self.psi.is_finite() && self.psi_dot.is_finite()) {
            self.psi = wrap_pi(ca.theta_o.z);
            self.psi_dot = 0.0;
            self.started = true;
        } else if dt.is_finite() && dt > 0.0 {
            self.psi = wrap_pi(self.psi + self.psi_dot * dt);
        }
        let e = wrap_pi(ca.theta_o.z - self.psi);
        let psi_dot = e / tau;
        let psi_ddot = if yaw_rate.is_finite() {
            (yaw_rate - psi_dot) / tau
        } else {
            0.0
        };
        self.psi_dot = psi_dot;
        // u: the vertical of {S} in {O}
        let u = trig.rotation().transpose() * Vector3::z();
        CarrierAttitude {
            theta_o: Vector3::new(ca.theta_o.x, ca.theta_o.y, e),
            omega_o: ca.omega_o - u * psi_dot,
            alpha_o: ca.alpha_o - u * psi_ddot + ca.omega_o.cross(&u) * psi_dot,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn turning(t: f64, rate: f64) -> CarrierAttitude {
        CarrierAttitude {
            theta_o: Vector3::new(0.0, 0.0, wrap_pi(rate * t)),
            omega_o: Vector3::new(0.0, 0.0, rate),
            alpha_o: Vector3::zeros(),
        }
    }

    /// Switching is continuous: follow → lock freezes the frame, lock →
    /// follow starts from the frozen frame.
    #[test]
    fn switching_keeps_the_frame() {
        let (tau, rate, dt) = (1.0, 0.2, 1e-3);
        let mut f = HeadingFrame::new(HeadingPolicy::Follow, tau);
        let mut k = 0;
        let mut step = |f: &mut HeadingFrame, n: usize| {
            let mut out = turning(0.0, rate);
            for _ in 0..n {
                out = f.apply(&turning(k as f64 * dt, rate), dt);
                k += 1;
            }
            out
        };
        let before = step(&mut f, 5000);
        f.set(HeadingPolicy::Lock, 0.0);
        let yaw = f.yaw();
        let after = step(&mut f, 1);
        assert!((after.theta_o.z - before.theta_o.z).abs() < 1e-3);
        step(&mut f, 1000);
        assert_eq!(f.yaw(), yaw);
        f.set(HeadingPolicy::Follow, 0.0);
        step(&mut f, 1);
        assert!((f.yaw() - yaw).abs() < 1e-2, "{} {yaw}", f.yaw());
    }

    /// A frame taken up by a restarted controller goes on as the one it
    /// replaces: in follow the same lag, in a lock after a follow the same
    /// frozen yaw.
    #[test]
    fn a_resumed_frame_goes_on_where_the_other_was() {
        let (tau, rate, dt) = (2.0, 0.2, 1e-3);
        let mut a = HeadingFrame::new(HeadingPolicy::Follow, tau);
        for k in 0..20_000 {
            a.apply(&turning(k as f64 * dt, rate), dt);
        }
        let mut b = HeadingFrame::new(HeadingPolicy::Lock, 1.0);
        b.resume(a.policy(), a.tau_s(), a.yaw()).expect("usable");
        for k in 20_000..20_500 {
            let ca = turning(k as f64 * dt, rate);
            let (ra, rb) = (a.apply(&ca, dt), b.apply(&ca, dt));
            assert!(
                (ra.theta_o.z - rb.theta_o.z).abs() < 1e-3,
                "cycle {k}: {} against {}",
                rb.theta_o.z,
                ra.theta_o.z
            );
        }
        a.set(HeadingPolicy::Lock, 0.0);
        let mut c = HeadingFrame::new(HeadingPolicy::Follow, 5.0);
        c.resume(a.policy(), a.tau_s(), a.yaw()).expect("usable");
        let ca = turning(30.0, rate);
        assert_eq!(c.apply(&ca, dt), a.apply(&ca, dt));
        assert!(c.resume(HeadingPolicy::Lock, 1.0, f64::NAN).is_err());
        assert!(c.resume(HeadingPolicy::Follow, 0.0, 0.1).is_err());
    }

    #[test]
    fn lock_changes_nothing() {
        let mut f = HeadingFrame::new(HeadingPolicy::Lock, 2.0);
        let ca = turning(3.0, 0.1);
        assert_eq!(f.apply(&ca, 1e-3), ca);
    }

    /// In a steady turn the frame lags the catamaran by τ·rate and turns
    /// with it: the catamaran's yaw relative to {F} settles at τ·rate and
    /// its rate relative to {F} at 0, also across ±π.
    #[test]
    fn follow_lags_a_steady_turn_by_tau() {
        let (tau, rate, dt) = (2.0, 0.2, 1e-3);
        let mut f = HeadingFrame::new(HeadingPolicy::Follow, tau);
        let mut rel = turning(0.0, rate);
        for k in 0..40_000 {
            rel = f.apply(&turning(k as f64 * dt, rate), dt);
        }
        assert_relative_eq!(rel.theta_o.z, tau * rate, epsilon = 1e-3);
        assert!(rel.omega_o.z.abs() < 1e-4, "{}", rel.omega_o);
        assert!(f.yaw().is_finite());
    }
}
