//! Rigid-body dynamics of the end-effector on its spherical joint, whose
//! centre is fixed in the moving catamaran (Eq. 30 with `docs/model.md` R7).
//!
//! The exact equation, about the joint centre P, in {P}, with the absolute
//! rate Ω = ω_p + Rᵀ ω_o:
//!
//! ```text
//! I Ω̇ + Ω × I Ω = M_cable + M_e + m ᵖr × Rᵀ (g_o − a_P,o)
//! Ω̇ = ω̇_p + Rᵀ α_o − ω_p × Rᵀ ω_o
//! ```
//!
//! where a_P,o is the inertial acceleration of P in {O}. What a carrier IMU
//! at O measures gives the gravity-and-acceleration term directly: with the
//! specific force f_o = a_O,o − g_o, `g_o − a_P,o = −f_o − α_o × ᵒp −
//! ω_o × (ω_o × ᵒp)`. Written in the form of Eq. 30,
//! `I ω̇_p + ω_p × I ω_p = M_p + M_g + M_e + M_s`, M_g is the gravity torque
//! of the level, fixed carrier (Eq. 19) and M_s ([`Body::carrier_torque_p`])
//! is everything the carrier's motion adds. The controller compensates with
//! M_ca = −M_s (Eq. 29) from its estimates.

use nalgebra::{Matrix3, Vector3};

use crate::params::PlatformParams;
use crate::v3;

/// The catamaran's motion as an IMU at O sees it, all in {O}.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CarrierState {
    /// Angular rate of {O} relative to {S}, in {O} (rad/s).
    pub omega_o: Vector3<f64>,
    /// Angular acceleration of {O} relative to {S}, in {O} (rad/s²).
    pub alpha_o: Vector3<f64>,
    /// Specific force at O (acceleration of O minus gravity), in {O} (m/s²).
    pub specific_force_o: Vector3<f64>,
}

impl CarrierState {
    /// A level carrier at rest: the accelerometer reads +g upwards.
    pub fn level(g: f64) -> Self {
        CarrierState {
            omega_o: Vector3::zeros(),
            alpha_o: Vector3::zeros(),
            specific_force_o: Vector3::new(0.0, 0.0, g),
        }
    }
}

/// The end-effector as a rigid body on a spherical joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Body {
    /// Inertia tensor about P, in {P}.
    pub inertia: Matrix3<f64>,
    /// Its inverse.
    pub inertia_inv: Matrix3<f64>,
    /// Mass (kg).
    pub mass: f64,
    /// Centre of mass relative to P, in {P} (m).
    pub com_p: Vector3<f64>,
    /// Joint centre relative to O, in {O} (m).
    pub joint_o: Vector3<f64>,
    /// Gravity magnitude (m/s²).
    pub g: f64,
}

impl Body {
    /// The body of a parameter set.
    pub fn new(p: &PlatformParams) -> Self {
        let inertia = Matrix3::from_diagonal(&v3(p.inertia_p_kgm2));
        let inertia_inv = Matrix3::from_diagonal(&v3(p.inertia_p_kgm2.map(|i| 1.0 / i)));
        Body {
            inertia,
            inertia_inv,
            mass: p.mass_kg,
            com_p: v3(p.com_p_m),
            joint_o: v3(p.joint_o_m),
            g: p.gravity_mps2,
        }
    }

    /// ω × I ω.
    pub fn gyroscopic(&self, omega: &Vector3<f64>) -> Vector3<f64> {
        omega.cross(&(self.inertia * omega))
    }

    /// M_g (Eq. 19): the gravity torque about P of a level, fixed carrier, in {P}.
    pub fn gravity_torque_p(&self, r: &Matrix3<f64>) -> Vector3<f64> {
        let g_o = Vector3::new(0.0, 0.0, -self.g);
        self.com_p.cross(&(r.transpose() * g_o)) * self.mass
    }

    /// The torque about P, in {P}, of gravity and of the joint centre's
    /// inertial acceleration, exactly, from the carrier IMU's view.
    pub fn effective_gravity_torque_p(&self, r: &Matrix3<f64>, car: &CarrierState) -> Vector3<f64> {
        let p = self.joint_o;
        let w = car.omega_o;
        let g_minus_a = -car.specific_force_o - car.alpha_o.cross(&p) - w.cross(&w.cross(&p));
        self.com_p.cross(&(r.transpose() * g_minus_a)) * self.mass
    }

    /// M_s: everything the carrier's motion adds to the level, fixed-carrier
    /// equation I ω̇_p + ω_p × I ω_p = M_p + M_g + M_e (`docs/model.md` R7).
    pub fn carrier_torque_p(
        &self,
        r: &Matrix3<f64>,
        omega_p: &Vector3<f64>,
        car: &CarrierState,
    ) -> Vector3<f64> {
        let rt_w = r.transpose() * car.omega_o;
        let rt_a = r.transpose() * car.alpha_o;
        let big_omega = omega_p + rt_w;
        -(self.inertia * (rt_a - omega_p.cross(&rt_w))) - self.gyroscopic(&big_omega)
            + self.gyroscopic(omega_p)
            + self.effective_gravity_torque_p(r, car)
            - self.gravity_torque_p(r)
    }

    /// ω̇_p of the exact equation, for the applied torque `torque_p` (cables
    /// plus waves, in {P}).
    pub fn omega_p_dot(
        &self,
        r: &Matrix3<f64>,
        omega_p: &Vector3<f64>,
        torque_p: &Vector3<f64>,
        car: &CarrierState,
    ) -> Vector3<f64> {
        let rt_w = r.transpose() * car.omega_o;
        let rt_a = r.transpose() * car.alpha_o;
        let big_omega = omega_p + rt_w;
        let total =
            torque_p + self.effective_gravity_torque_p(r, car) - self.gyroscopic(&big_omega);
        let big_omega_dot = self.inertia_inv * total;
        big_omega_dot - rt_a + omega_p.cross(&rt_w)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::catamaran::{Catamaran, CatamaranParams};
    use crate::rotation::{euler_from_rotation, jp, rotation};
    use approx::assert_relative_eq;

    type TorqueFn<'a> = &'a dyn Fn(&Matrix3<f64>, &Vector3<f64>) -> Vector3<f64>;

    /// One RK4 step of (θ, ω_p) under `torque(t, θ, ω)` and carrier motion.
    fn rk4(
        body: &Body,
        cat: &Catamaran,
        t: f64,
        h: f64,
        th: Vector3<f64>,
        w: Vector3<f64>,
        torque: TorqueFn,
    ) -> (Vector3<f64>, Vector3<f64>) {
        let f = |t: f64, th: &Vector3<f64>, w: &Vector3<f64>| {
            let r = rotation(th);
            let car = cat.state(t).carrier;
            (jp(th) * w, body.omega_p_dot(&r, w, &torque(&r, w), &car))
        };
        let (k1t, k1w) = f(t, &th, &w);
        let (k2t, k2w) = f(t + h / 2.0, &(th + k1t * h / 2.0), &(w + k1w * h / 2.0));
        let (k3t, k3w) = f(t + h / 2.0, &(th + k2t * h / 2.0), &(w + k2w * h / 2.0));
        let (k4t, k4w) = f(t + h, &(th + k3t * h), &(w + k3w * h));
        (
            th + (k1t + k2t * 2.0 + k3t * 2.0 + k4t) * (h / 6.0),
            w + (k1w + k2w * 2.0 + k3w * 2.0 + k4w) * (h / 6.0),
        )
    }

    /// `docs/model.md` R7's check: with ᵖr = 0 and only M_s acting, a body at
    /// rest in {S} stays at rest in {S} while the carrier rolls and pitches.
    /// Equivalently: with M_ca = −M_s applied, it follows the level,
    /// fixed-carrier equation exactly.
    #[test]
    fn carrier_torque_leaves_a_body_at_rest_in_s() {
        let mut p = PlatformParams::default();
        p.com_p_m = [0.0; 3];
        let body = Body::new(&p);
        let cat = Catamaran::new(CatamaranParams::default(), 9.8);
        // start at rest in {S}: R_OP = R_SOᵀ, ω_p = −Rᵀ ω_o
        let s0 = cat.state(0.0);
        let r0 = s0.r_so.transpose();
        let mut th = euler_from_rotation(&r0);
        let mut w = -(r0.transpose() * s0.carrier.omega_o);
        let h = 1e-4;
        // the free body (no torque at all): Euler's equation in {P} with the
        // carrier's terms = M_s exactly
        for k in 0..50_000 {
            let t = k as f64 * h;
            (th, w) = rk4(&body, &cat, t, h, th, w, &|_, _| Vector3::zeros());
        }
        let t_end = 50_000.0 * h;
        let r_sp = cat.state(t_end).r_so * rotation(&th);
        assert_relative_eq!(r_sp, Matrix3::identity(), epsilon = 1e-9);
    }

    /// Conservation of angular momentum of the free body, without gravity
    /// or cables, on a fixed carrier.
    #[test]
    fn free_body_conserves_angular_momentum() {
        let mut p = PlatformParams::default();
        p.gravity_mps2 = 0.0;
        let body = Body::new(&p);
        let mut cp = CatamaranParams::default();
        cp.enabled = false;
        let cat = Catamaran::new(cp, 0.0);
        let mut th = Vector3::new(0.1, -0.05, 0.2);
        let mut w = Vector3::new(0.7, -1.3, 0.4);
        let l0 = rotation(&th) * body.inertia * w;
        let e0 = 0.5 * w.dot(&(body.inertia * w));
        for k in 0..20_000 {
            (th, w) = rk4(&body, &cat, k as f64 * 1e-4, 1e-4, th, w, &|_, _| {
                Vector3::zeros()
            });
        }
        let l1 = rotation(&th) * body.inertia * w;
        let e1 = 0.5 * w.dot(&(body.inertia * w));
        assert_relative_eq!(l1, l0, epsilon = 1e-9);
        assert_relative_eq!(e1, e0, epsilon = 1e-9);
    }

    /// The Eq. 30 form and the exact form agree: ω̇_p from the exact equation
    /// equals I⁻¹(M_p + M_g + M_e + M_s − ω_p × I ω_p) for any state.
    #[test]
    fn eq30_form_matches_exact_equation() {
        let body = Body::new(&PlatformParams::default());
        let cat = Catamaran::new(CatamaranParams::default(), 9.8);
        for k in 0..50 {
            let t = 0.37 * k as f64;
            let th = Vector3::new(0.1 * (t).sin(), -0.08 * (2.0 * t).cos(), 0.05 * t.sin());
            let w = Vector3::new(0.3 * t.cos(), 0.2, -0.4 * (3.0 * t).sin());
            let r = rotation(&th);
            let car = cat.state(t).carrier;
            let m = Vector3::new(0.4, -0.2, 0.1);
            let exact = body.omega_p_dot(&r, &w, &m, &car);
            let eq30 = body.inertia_inv
                * (m + body.gravity_torque_p(&r) + body.carrier_torque_p(&r, &w, &car)
                    - body.gyroscopic(&w));
            assert_relative_eq!(exact, eq30, epsilon = 1e-10);
        }
        // and on a level, fixed carrier M_s vanishes
        let level = CarrierState::level(9.8);
        let r = rotation(&Vector3::new(0.1, 0.2, -0.1));
        let ms = body.carrier_torque_p(&r, &Vector3::new(0.5, -0.5, 0.2), &level);
        assert!(ms.norm() < 1e-12);
    }
}
