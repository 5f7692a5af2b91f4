//! What a command may ask for: its slew, its attitude's domain, and
//! whether every attitude of the move and of the hold can be held (the
//! tension distribution, [`platform::workspace`]). Checked before anything
//! changes ([`Pointing::command`]).

use nalgebra::Vector3;
use shared_types::Refusal;

use super::Pointing;
use crate::reference::{world_hold_ref, CarrierAttitude, Ref};

impl Pointing {
    /// The platform can hold attitude `th` (relative to {O}) against every
    /// corner of the expected disturbance ([`platform::workspace`]).
    fn holdable(&self, th: &Vector3<f64>) -> Result<(), Refusal> {
        self.workspace.check(th).map_err(|_| Refusal::Unreachable)
    }

    /// The slew of a command: 0 means the limit; above the limit or below
    /// the minimum is out of range.
    pub(super) fn slew_of(&self, asked: f64) -> Result<f64, Refusal> {
        let max = self.cfg.slew_max_deg_s.to_radians();
        let min = self.cfg.slew_min_deg_s.to_radians();
        match asked {
            0.0 => Ok(max),
            x if (min..=max * (1.0 + 1e-12)).contains(&x) => Ok(x.min(max)),
            _ => Err(Refusal::OutOfRange),
        }
    }

    /// Every attitude of the straight move from `from` to `to` (relative to
    /// {O}), in eight steps, can be held.
    pub(super) fn reachable_path(
        &self,
        from: &Vector3<f64>,
        to: &Vector3<f64>,
    ) -> Result<(), Refusal> {
        for k in 1..=8 {
            let th = from + (to - from) * (k as f64 / 8.0);
            self.holdable(&th)?;
        }
        Ok(())
    }

    /// A hold at `target` in {S}: the move there at the present carrier
    /// attitude, and the hold at every corner of the carrier's roll and pitch.
    pub(super) fn reachable_world(
        &self,
        target: &Vector3<f64>,
        from: &Ref,
        ca: &CarrierAttitude,
    ) -> Result<(), Refusal> {
        let now = world_hold_ref(target, ca).theta_d;
        self.reachable_path(&from.theta_d, &now)?;
        for corner in 0..4 {
            let pm = |bit: u32| if corner & (1 << bit) != 0 { 1.0 } else { -1.0 };
            let tilted = CarrierAttitude {
                theta_o: Vector3::new(pm(0) * self.tilt[0], pm(1) * self.tilt[1], 0.0),
                omega_o: Vector3::zeros(),
                alpha_o: Vector3::zeros(),
            };
            let th = world_hold_ref(target, &tilted).theta_d;
            self.holdable(&th)?;
        }
        Ok(())
    }

    /// Eq. 53 with amplitude `a`: the move to its start and its corners.
    pub(super) fn reachable_sine(&self, from: &Vector3<f64>, a: f64) -> Result<(), Refusal> {
        self.reachable_path(from, &Vector3::repeat(a))?;
        for corner in 0..8 {
            let pm = |bit: u32| if corner & (1 << bit) != 0 { a } else { -a };
            let th = Vector3::new(pm(0), pm(1), pm(2));
            self.holdable(&th)?;
        }
        Ok(())
    }
}

/// Z-Y-X Euler angles with |α|, |γ| ≤ 180° and |β| < 90°.
pub(super) fn in_euler_domain(t: &Vector3<f64>) -> Result<(), Refusal> {
    let pi = core::f64::consts::PI;
    if t.x.abs() <= pi && t.y.abs() < 0.5 * pi && t.z.abs() <= pi {
        Ok(())
    } else {
        Err(Refusal::OutOfRange)
    }
}
