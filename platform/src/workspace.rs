//! Which attitudes the cables can hold: the tension distribution's
//! feasibility (`docs/model.md` R14) as a question asked before a target is
//! tried, not after.
//!
//! An attitude θ (of {P} relative to {O}) is reachable when the cable
//! geometry is sound there (Jᵀ has full rank and the null vector has all
//! components of one sign: the cables can all be tightened together) and,
//! for every disturbance in the expected range, some tensions inside
//! `[T_min, T_max]` produce the torque that holds the platform still: the
//! cables must cancel gravity (with the carrier tilted by up to its roll
//! and pitch amplitudes and the accelerometer's reading changed by the
//! heave) and the wave torque (up to its bound on each axis). The feasible
//! torques form a convex set (the image of the tension box), so checking
//! the corners of the disturbance box checks the whole box.

use nalgebra::{Matrix4x3, Vector3, Vector4};

use crate::dynamics::{Body, CarrierState};
use crate::geometry::{null_vector, Geometry};
use crate::params::PlatformParams;
use crate::rotation::rotation;

/// Components of the unit null vector below this are treated as zero: such
/// a cable is not moved by λ (`docs/model.md` R14).
pub const NULL_EPS: f64 = 1e-9;

/// Eq. 52: `T_s + J (JᵀJ)⁻¹ (τ_o − Jᵀ T_s)`, the exact solution nearest the
/// pre-tension `T_s` on every cable. `None` if `JᵀJ` is singular or
/// anything is not finite.
pub fn eq52(j: &Matrix4x3<f64>, tau_o: &Vector3<f64>, t_s: f64) -> Option<Vector4<f64>> {
    let ts = Vector4::repeat(t_s);
    let inv = (j.transpose() * j).try_inverse()?;
    let t = ts + j * (inv * (tau_o - j.transpose() * ts));
    t.iter().all(|x| x.is_finite()).then_some(t)
}

/// The λ each cable allows in `T₅₂ + λ n ∈ [T_min, T_max]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LambdaIntervals {
    /// Lower end per cable (−∞ for a cable λ cannot move).
    pub lo: [f64; 4],
    /// Upper end per cable (+∞ for a cable λ cannot move).
    pub hi: [f64; 4],
    /// 1/|n_i|, 0 for the cables λ cannot move.
    pub w: [f64; 4],
    /// The largest bound violation of the cables λ cannot move (N).
    pub fixed_violation: f64,
}

impl LambdaIntervals {
    /// The intervals of `t52 + λ n` against `[t_min, t_max]`.
    pub fn new(t52: &Vector4<f64>, n: &Vector4<f64>, t_min: f64, t_max: f64) -> Self {
        let mut s = LambdaIntervals {
            lo: [f64::NEG_INFINITY; 4],
            hi: [f64::INFINITY; 4],
            w: [0.0; 4],
            fixed_violation: 0.0,
        };
        for i in 0..4 {
            let ni = n[i];
            if ni.abs() > NULL_EPS {
                let a = (t_min - t52[i]) / ni;
                let b = (t_max - t52[i]) / ni;
                s.lo[i] = a.min(b);
                s.hi[i] = a.max(b);
                s.w[i] = 1.0 / ni.abs();
            } else {
                let v = (t_min - t52[i]).max(t52[i] - t_max).max(0.0);
                s.fixed_violation = s.fixed_violation.max(v);
            }
        }
        s
    }

    /// The feasible λ, `[lo, hi]`, if there is one.
    pub fn feasible(&self) -> Option<(f64, f64)> {
        let lo = self.lo.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let hi = self.hi.iter().copied().fold(f64::INFINITY, f64::min);
        (self.fixed_violation == 0.0 && lo <= hi).then_some((lo, hi))
    }
}

/// A cable must leave the platform at least this far (rad) out of the
/// platform's plane (its X-Y plane in {P}), on the side it leaves at home:
/// beyond that the cable rubs along the platform or passes through it,
/// which the model of straight cables does not describe.
pub const MIN_CABLE_ELEVATION_RAD: f64 = 10.0 * core::f64::consts::PI / 180.0;

/// Why an attitude cannot be held.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Unreachable {
    /// The cable geometry is degenerate there (Jᵀ loses rank, the cables
    /// cannot all be tightened together, or a cable leaves the platform
    /// within [`MIN_CABLE_ELEVATION_RAD`] of its plane or through it).
    Geometry,
    /// No tensions in the bounds hold the platform against this
    /// disturbance corner: the tension range falls short by `short_n`
    /// (the least over λ of the largest bound violation, N).
    Tension { short_n: f64 },
}

/// The expected disturbance a held attitude must withstand.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Disturbance {
    /// Largest wave torque per axis (N·m), e.g. `Waves::bound`.
    pub wave_torque_nm: f64,
    /// Largest roll and pitch of the carrier (rad).
    pub carrier_tilt_rad: [f64; 2],
    /// Largest vertical acceleration of the carrier (m/s²), e.g. the heave's
    /// amplitude × frequency².
    pub heave_accel_mps2: f64,
}

/// The reachability check of one platform.
#[derive(Debug, Clone)]
pub struct Workspace {
    geometry: Geometry,
    body: Body,
    t_min: f64,
    t_max: f64,
    dist: Disturbance,
    /// The sign of each cable's Z component in {P} at home.
    home_side: [f64; 4],
}

impl Workspace {
    /// The check for platform `p` against `dist`.
    pub fn new(p: &PlatformParams, dist: Disturbance) -> Self {
        let geometry = Geometry::new(p);
        let home = geometry.cables(&nalgebra::Matrix3::identity());
        Workspace {
            home_side: home.u_o.map(|u| if u.z < 0.0 { -1.0 } else { 1.0 }),
            geometry,
            body: Body::new(p),
            t_min: p.tension_min_n,
            t_max: p.tension_max_n,
            dist,
        }
    }

    /// Whether the attitude `theta` (of {P} relative to {O}, rad) can be
    /// held against every corner of the expected disturbance. Pure, no
    /// allocation; a non-finite `theta` is [`Unreachable::Geometry`].
    pub fn check(&self, theta: &Vector3<f64>) -> Result<(), Unreachable> {
        if !theta.iter().all(|x| x.is_finite()) {
            return Err(Unreachable::Geometry);
        }
        let r = rotation(theta);
        let cables = self.geometry.cables(&r);
        let min_sin = MIN_CABLE_ELEVATION_RAD.sin();
        for i in 0..4 {
            // the cable's direction in {P}, against its side at home
            let side = self.home_side[i];
            let out_of_plane = side * (r.transpose() * cables.u_o[i]).z;
            if out_of_plane.is_nan() || out_of_plane < min_sin {
                return Err(Unreachable::Geometry);
            }
        }
        let j = cables.jacobian();
        let n = null_vector(&j);
        let sign_ok = n.iter().all(|&x| x > NULL_EPS) || n.iter().all(|&x| x < -NULL_EPS);
        if !j.iter().all(|x| x.is_finite()) || !sign_ok {
            return Err(Unreachable::Geometry);
        }
        let Some(inv) = (j.transpose() * j).try_inverse() else {
            return Err(Unreachable::Geometry);
        };
        let d = &self.dist;
        let t_s = Vector4::repeat(0.5 * (self.t_min + self.t_max));
        let jt_ts = j.transpose() * t_s;
        let mut worst: Option<f64> = None;
        // every corner of the box: carrier roll and pitch (bits 0, 1),
        // heave (bit 2), wave torque per axis (bits 3 to 5)
        for corner in 0..64u32 {
            let pm = |bit: u32| if corner & (1 << bit) != 0 { 1.0 } else { -1.0 };
            let tilt = Vector3::new(
                pm(0) * d.carrier_tilt_rad[0],
                pm(1) * d.carrier_tilt_rad[1],
                0.0,
            );
            // the carrier at rest, tilted, heaving: f_o = R_SOᵀ (a − g)
            let up = self.body.g + pm(2) * d.heave_accel_mps2;
            let car = CarrierState {
                omega_o: Vector3::zeros(),
                alpha_o: Vector3::zeros(),
                specific_force_o: rotation(&tilt).transpose() * Vector3::new(0.0, 0.0, up),
            };
            let gravity_p = self.body.effective_gravity_torque_p(&r, &car);
            let wave_p = Vector3::new(pm(3), pm(4), pm(5)) * d.wave_torque_nm;
            // still: 0 = M_cable + M_gravity + M_e, M_cable = Jᵀ T in {O}
            let tau_o = r * -(gravity_p + wave_p);
            let t52 = t_s + j * (inv * (tau_o - jt_ts));
            let iv = LambdaIntervals::new(&t52, &n, self.t_min, self.t_max);
            if iv.feasible().is_none() {
                let short = shortfall(&iv);
                worst = Some(worst.map_or(short, |w: f64| w.max(short)));
            }
        }
        match worst {
            None => Ok(()),
            Some(short_n) => Err(Unreachable::Tension { short_n }),
        }
    }

    /// The largest |angle| (rad) along one axis from home that
    /// [`Self::check`] accepts, searched in steps of `step` up to `max`
    /// (for documentation and tests).
    pub fn reach_along(&self, axis: usize, sign: f64, step: f64, max: f64) -> f64 {
        let mut a = 0.0;
        while a + step <= max + 1e-12 {
            let mut th = Vector3::zeros();
            th[axis.min(2)] = sign * (a + step);
            if self.check(&th).is_err() {
                break;
            }
            a += step;
        }
        a
    }
}

/// The least, over λ, of the largest bound violation of `T₅₂ + λ n` (N):
/// `max(0, c, max_{i,k} (lo_i − hi_k)/(w_i + w_k))`, with `c` the violation
/// of the cables λ cannot move.
pub fn shortfall(iv: &LambdaIntervals) -> f64 {
    let mut s = iv.fixed_violation;
    for i in 0..4 {
        for k in 0..4 {
            if iv.w[i] > 0.0 && iv.w[k] > 0.0 {
                s = s.max((iv.lo[i] - iv.hi[k]) / (iv.w[i] + iv.w[k]));
            }
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn calm() -> Disturbance {
        Disturbance {
            wave_torque_nm: 0.0,
            carrier_tilt_rad: [0.0; 2],
            heave_accel_mps2: 0.0,
        }
    }

    #[test]
    fn home_is_reachable_and_nonsense_is_not() {
        let w = Workspace::new(&PlatformParams::default(), calm());
        assert_eq!(w.check(&Vector3::zeros()), Ok(()));
        assert_eq!(
            w.check(&Vector3::new(f64::NAN, 0.0, 0.0)),
            Err(Unreachable::Geometry)
        );
        // upside down: the cables cannot hold it
        assert!(w.check(&Vector3::new(3.0, 0.0, 0.0)).is_err());
    }

    #[test]
    fn a_larger_disturbance_shrinks_the_workspace() {
        let p = PlatformParams::default();
        // yaw: limited by the tensions (roll and pitch by the cable angle)
        let calm_reach = Workspace::new(&p, calm()).reach_along(2, 1.0, 0.01, 1.5);
        let rough = Disturbance {
            wave_torque_nm: 3.0,
            carrier_tilt_rad: [0.1, 0.1],
            heave_accel_mps2: 1.0,
        };
        let rough_reach = Workspace::new(&p, rough).reach_along(2, 1.0, 0.01, 1.5);
        assert!(calm_reach > 0.2, "calm reach {calm_reach}");
        assert!(
            rough_reach < calm_reach,
            "rough {rough_reach} vs calm {calm_reach}"
        );
    }

    #[test]
    fn the_check_agrees_with_the_intervals_it_is_built_on() {
        // at an attitude that passes, Eq. 52 plus a feasible λ is inside the
        // bounds and produces the torque that holds the platform
        let p = PlatformParams::default();
        let th = Vector3::new(0.1, -0.05, 0.2);
        let w = Workspace::new(&p, calm());
        assert_eq!(w.check(&th), Ok(()));
        let r = rotation(&th);
        let j = Geometry::new(&p).cables(&r).jacobian();
        let body = Body::new(&p);
        let tau_o = r * -body.gravity_torque_p(&r);
        let t_s = 0.5 * (p.tension_min_n + p.tension_max_n);
        let t52 = eq52(&j, &tau_o, t_s).unwrap();
        let n = null_vector(&j);
        let (lo, hi) = LambdaIntervals::new(&t52, &n, p.tension_min_n, p.tension_max_n)
            .feasible()
            .unwrap();
        let t = t52 + n * (0.5 * (lo + hi));
        assert!(t
            .iter()
            .all(|&x| x >= p.tension_min_n - 1e-9 && x <= p.tension_max_n + 1e-9));
        assert!((j.transpose() * t - tau_o).norm() < 1e-9);
    }
}
