//! What the controller follows ([`Gen`]) and how a change of it is blended
//! in ([`Profile`], [`blend`]).

use nalgebra::Vector3;

use crate::reference::{sine_ref, world_hold_ref, CarrierAttitude, Ref, Reference};

/// What the controller follows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Gen {
    /// The launch file's `[reference]` (exactly as without an operator).
    Scenario,
    /// Hold this attitude in {S} (rad).
    World(Vector3<f64>),
    /// Hold this attitude relative to {O} (rad).
    Carrier(Vector3<f64>),
    /// Eq. 53 with amplitude `a` (rad), phase 0 at `t0` (s).
    Sine { a: f64, t0: f64 },
}

impl Gen {
    /// The reference at scenario time `t`.
    pub fn at(&self, t: f64, ca: &CarrierAttitude, scenario: &Reference) -> Ref {
        match *self {
            Gen::Scenario => scenario.at(t, ca),
            Gen::World(x) => world_hold_ref(&x, ca),
            Gen::Carrier(x) => Ref {
                theta_d: x,
                theta_d_dot: Vector3::zeros(),
                theta_d_ddot: Vector3::zeros(),
            },
            Gen::Sine { a, t0 } => sine_ref(a, t - t0),
        }
    }
}

/// A blend weight rising from 0 at `t0` to 1 at `t0 + dur`: rate a
/// trapezoid whose edges are minimum-jerk (10x³ − 15x⁴ + 6x⁵) over `ramp`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Profile {
    pub t0: f64,
    pub dur: f64,
    pub ramp: f64,
}

impl Profile {
    /// The profile that covers `distance` (rad) at `slew` (rad/s) with
    /// ramps of `ramp` (s).
    pub fn new(t0: f64, distance: f64, slew: f64, ramp: f64) -> Self {
        let dur = (distance / slew + ramp).max(2.0 * ramp);
        Profile { t0, dur, ramp }
    }

    /// Its end (s).
    pub fn end(&self) -> f64 {
        self.t0 + self.dur
    }

    /// (s, ṡ, s̈) at `t`.
    pub fn at(&self, t: f64) -> (f64, f64, f64) {
        let x = t - self.t0;
        if x <= 0.0 {
            return (0.0, 0.0, 0.0);
        }
        if x >= self.dur {
            return (1.0, 0.0, 0.0);
        }
        let (tr, tt) = (self.ramp, self.dur);
        let r = 1.0 / (tt - tr); // the cruise rate of s
        let u = |y: f64| y * y * y * (10.0 - 15.0 * y + 6.0 * y * y);
        let du = |y: f64| 30.0 * y * y * (1.0 - y) * (1.0 - y);
        let iu = |y: f64| y.powi(4) * (2.5 - 3.0 * y + y * y);
        if x < tr {
            let y = x / tr;
            (r * tr * iu(y), r * u(y), r * du(y) / tr)
        } else if x <= tt - tr {
            (r * (0.5 * tr + (x - tr)), r, 0.0)
        } else {
            let y = (tt - x) / tr;
            (1.0 - r * tr * iu(y), r * u(y), -r * du(y) / tr)
        }
    }
}

/// `(1 − s) a + s b` with its derivatives, for `(s, ṡ, s̈)`.
pub fn blend(a: &Ref, b: &Ref, (s, sd, sdd): (f64, f64, f64)) -> Ref {
    let d0 = b.theta_d - a.theta_d;
    let d1 = b.theta_d_dot - a.theta_d_dot;
    Ref {
        theta_d: a.theta_d + d0 * s,
        theta_d_dot: a.theta_d_dot + d1 * s + d0 * sd,
        theta_d_ddot: a.theta_d_ddot
            + (b.theta_d_ddot - a.theta_d_ddot) * s
            + d1 * (2.0 * sd)
            + d0 * sdd,
    }
}
