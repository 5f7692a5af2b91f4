//! The three control laws behind one trait.
//!
//! Each computes the cable torque M_p in {P} from the estimated state, the
//! reference and the carrier compensation terms. Common to all: the
//! gyroscopic term ω_p × I ω_p, the gravity torque M_g (Eq. 19) and the
//! catamaran compensation M_ca = −M_s (Eq. 29), computed by the caller in
//! [`Plant`].

use nalgebra::Vector3;
use platform::rotation::{body_rate_and_accel, EulerTrig};

use crate::config::{DigftsmcGains, GftsmcGains, SmcGains, Switching};
use crate::reference::Ref;

/// The model terms every law uses, evaluated once per cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plant {
    /// Estimated attitude θ of {P} relative to {O} (rad).
    pub theta: Vector3<f64>,
    /// The sines and cosines of `theta` ([`EulerTrig::of`]).
    pub trig: EulerTrig,
    /// Estimated body rate ω_p (rad/s).
    pub omega_p: Vector3<f64>,
    /// Diagonal of I_p (kg·m²).
    pub inertia: Vector3<f64>,
    /// ω_p × I ω_p.
    pub gyroscopic: Vector3<f64>,
    /// M_g at θ.
    pub m_g: Vector3<f64>,
    /// M_ca = −M_s from the carrier estimate.
    pub m_ca: Vector3<f64>,
}

/// What a law returns besides the torque, for the trace.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LawOutput {
    /// Cable torque M_p in {P} (N·m).
    pub torque_p: Vector3<f64>,
    /// The rate command ω_d (rad/s).
    pub omega_d: Vector3<f64>,
}

/// A control law with integral or switching state.
pub trait ControlLaw: Send {
    /// One control step of length `dt` (s). Never panics; non-finite inputs
    /// give non-finite outputs, which the stage refuses to publish.
    fn step(&mut self, plant: &Plant, r: &Ref, dt: f64) -> LawOutput;
    /// Start every integral surface at s = 0 on the next step (bumpless
    /// start: the first torque does not jump).
    fn start_at_zero_surface(&mut self) {
        self.start_at_surfaces([Vector3::zeros(); 2]);
    }
    /// Start the integral surfaces at `s` (as [`Self::surfaces`] reports
    /// them) on the next step: the integrals take whatever value puts this
    /// step's surfaces there. How a tracking controller takes over another
    /// chain's law without a jump. No-op for a law without integrals.
    fn start_at_surfaces(&mut self, _s: [Vector3<f64>; 2]) {}
    /// Do not integrate on the next step: the torque does not reach the
    /// platform (the drives hold the cables), so the error of that step is
    /// not the law's to integrate. No-op for a law without integrals.
    fn hold_integrals(&mut self) {}
    /// The sliding variables of the last step, for diagnostics.
    fn surfaces(&self) -> [Vector3<f64>; 2];
}

/// sig^a(x) = |x|^a sign(x) (Eq. 32), per component.
pub fn sig(x: &Vector3<f64>, a: f64) -> Vector3<f64> {
    x.map(|v| {
        if v == 0.0 {
            0.0
        } else {
            v.abs().powf(a).copysign(v)
        }
    })
}

/// a |x|^(a−1), the derivative factor of sig^a (Eq. 33 as `docs/model.md` R11
/// reads it), with |x| guarded at `floor` where a < 1 makes it singular.
pub fn dsig(x: &Vector3<f64>, a: f64, floor: f64) -> Vector3<f64> {
    x.map(|v| a * v.abs().max(floor).powf(a - 1.0))
}

/// sig^a(x) and its derivative factor a |x|^(a−1) together ([`sig`],
/// [`dsig`]), from one `powf` per component: a |x|^(a−1) = a |x|^a / |x|
/// where |x| ≥ `floor`. `powf` is the laws' costliest call (its code and
/// tables are cold at every cycle of the running stack).
pub fn sig_dsig(x: &Vector3<f64>, a: f64, floor: f64) -> (Vector3<f64>, Vector3<f64>) {
    let mut s = Vector3::zeros();
    let mut d = Vector3::zeros();
    for i in 0..3 {
        let m = x[i].abs();
        if m >= floor {
            let p = m.powf(a);
            s[i] = p.copysign(x[i]);
            d[i] = a * p / m;
        } else {
            s[i] = if m == 0.0 {
                0.0
            } else {
                m.powf(a).copysign(x[i])
            };
            d[i] = a * floor.powf(a - 1.0);
        }
    }
    (s, d)
}

/// The switching function: sat(s/φ) with a boundary layer, or sign(s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Switch {
    pub mode: Switching,
    /// Boundary-layer width per axis.
    pub phi: Vector3<f64>,
}

impl Switch {
    /// A boundary layer φ = scale·gain·dt on every axis (GFTSMC, SMC and the
    /// attitude loop of DIGFTSMC).
    pub fn uniform(mode: Switching, scale: f64, gain: f64, dt: f64) -> Self {
        Switch {
            mode,
            phi: Vector3::repeat(scale * gain * dt),
        }
    }

    pub fn apply(&self, s: &Vector3<f64>) -> Vector3<f64> {
        match self.mode {
            Switching::Sign => s.map(|v| {
                if v > 0.0 {
                    1.0
                } else if v < 0.0 {
                    -1.0
                } else {
                    0.0
                }
            }),
            Switching::BoundaryLayer => s.zip_map(&self.phi, |v, p| (v / p).clamp(-1.0, 1.0)),
        }
    }
}

const DEG: f64 = 180.0 / core::f64::consts::PI;
/// |θ_e| guard of the singular exponents (`docs/model.md` R11), in the loop's unit.
const FLOOR: f64 = 1e-6;

/// DIGFTSMC: attitude loop (Eqs. 31–36) in degrees, rate loop (Eqs. 39–42)
/// in SI. ω̇_d is the analytic derivative of Eq. 36 with the switching term
/// held constant (its derivative is the impulse train of the sign, or the
/// high gain of the layer, which would feed the gyro noise into the torque).
#[derive(Debug, Clone)]
pub struct Digftsmc {
    g: DigftsmcGains,
    sw1: Switch,
    sw2: Switch,
    int1: Vector3<f64>,
    int2: Vector3<f64>,
    s1: Vector3<f64>,
    s2: Vector3<f64>,
    /// The surfaces the next step starts at ([`ControlLaw::start_at_surfaces`]).
    start_at: Option<[Vector3<f64>; 2]>,
    hold: bool,
}

impl Digftsmc {
    /// With `mode` switching, φ = scale·H·dt per loop (rate loop: divided by I_jj).
    pub fn new(
        g: &DigftsmcGains,
        mode: Switching,
        scale: f64,
        dt: f64,
        inertia: &Vector3<f64>,
    ) -> Self {
        let phi2 = inertia.map(|i| scale * g.h4 * dt / i);
        Digftsmc {
            g: g.clone(),
            sw1: Switch::uniform(mode, scale, g.h2, dt),
            sw2: Switch { mode, phi: phi2 },
            int1: Vector3::zeros(),
            int2: Vector3::zeros(),
            s1: Vector3::zeros(),
            s2: Vector3::zeros(),
            start_at: None,
            hold: false,
        }
    }
}

impl ControlLaw for Digftsmc {
    fn step(&mut self, p: &Plant, r: &Ref, dt: f64) -> LawOutput {
        let g = &self.g;
        // attitude loop, in degrees
        let e = (r.theta_d - p.theta) * DEG;
        let thd_d = r.theta_d_dot * DEG;
        let thdd_d = r.theta_d_ddot * DEG;
        let (sig1, dsig1) = sig_dsig(&e, g.a1, FLOOR);
        let (sig2, dsig2) = sig_dsig(&e, g.a2, FLOOR);
        let reach1 = sig1 * g.k1 + sig2 * g.k2;
        if let Some([s1, _]) = self.start_at {
            self.int1 = s1 - e;
        }
        self.s1 = e + self.int1; // Eq. 31
        let v = thd_d + reach1 + self.s1 * g.h1 + self.sw1.apply(&self.s1) * g.h2;
        let ji = p.trig.jp_inv();
        let omega_d = ji * v / DEG; // Eq. 36, rad/s
                                    // ω̇_d: d/dt of Eq. 36 along the present motion
        let theta_dot = p.trig.jp() * p.omega_p;
        let e_dot = thd_d - theta_dot * DEG;
        let s1_dot = e_dot + reach1;
        let v_dot = thdd_d + (dsig1 * g.k1 + dsig2 * g.k2).component_mul(&e_dot) + s1_dot * g.h1;
        let omega_d_dot = (p.trig.jp_inv_dot(&theta_dot) * v + ji * v_dot) / DEG;
        // rate loop, SI
        let we = omega_d - p.omega_p;
        let reach2 = sig(&we, g.a3) * g.k3 + sig(&we, g.a4) * g.k4;
        if let Some([_, s2]) = self.start_at.take() {
            self.int2 = s2 - we;
        }
        self.s2 = we + self.int2; // Eq. 39
        let torque = (omega_d_dot + reach2).component_mul(&p.inertia)
            + self.s2 * g.h3
            + self.sw2.apply(&self.s2) * g.h4
            + p.gyroscopic
            - p.m_g
            + p.m_ca; // Eq. 42
                      // the integrals of Eqs. 31 and 39 (forward Euler, after use)
        if !core::mem::take(&mut self.hold) {
            self.int1 += reach1 * dt;
            self.int2 += reach2 * dt;
        }
        LawOutput {
            torque_p: torque,
            omega_d,
        }
    }

    fn start_at_surfaces(&mut self, s: [Vector3<f64>; 2]) {
        self.start_at = Some(s);
    }

    fn hold_integrals(&mut self) {
        self.hold = true;
    }

    fn surfaces(&self) -> [Vector3<f64>; 2] {
        [self.s1, self.s2]
    }
}

/// What the single-loop laws (GFTSMC, SMC) start from: the reference's
/// body rate ω_d and its derivative (`docs/model.md` R12: J_p(θ_d)⁻¹ θ̇_d and
/// its exact derivative), the attitude error θ_e and its rate θ̇_e.
struct Errors {
    omega_d: Vector3<f64>,
    omega_d_dot: Vector3<f64>,
    e: Vector3<f64>,
    e_dot: Vector3<f64>,
}

fn errors(p: &Plant, r: &Ref) -> Errors {
    let (omega_d, omega_d_dot) = body_rate_and_accel(&r.theta_d, &r.theta_d_dot, &r.theta_d_ddot);
    Errors {
        omega_d,
        omega_d_dot,
        e: r.theta_d - p.theta,
        e_dot: r.theta_d_dot - p.trig.jp() * p.omega_p,
    }
}

/// The torque of the single-loop laws (Eqs. 57, 60): the commanded angular
/// acceleration `inner` times I, plus the gyroscopic, gravity and carrier
/// compensation.
fn single_loop_torque(inner: Vector3<f64>, p: &Plant) -> Vector3<f64> {
    inner.component_mul(&p.inertia) + p.gyroscopic - p.m_g + p.m_ca
}

/// GFTSMC (Eqs. 55–57), in radians, with Eq. 57's −M_e read as −M_g.
#[derive(Debug, Clone)]
pub struct Gftsmc {
    g: GftsmcGains,
    sw: Switch,
    s: Vector3<f64>,
}

impl Gftsmc {
    pub fn new(g: &GftsmcGains, mode: Switching, scale: f64, dt: f64) -> Self {
        Gftsmc {
            g: g.clone(),
            sw: Switch::uniform(mode, scale, g.h6, dt),
            s: Vector3::zeros(),
        }
    }
}

impl ControlLaw for Gftsmc {
    fn step(&mut self, p: &Plant, r: &Ref, _dt: f64) -> LawOutput {
        let g = &self.g;
        let Errors {
            omega_d,
            omega_d_dot,
            e,
            e_dot,
        } = errors(p, r);
        let (sig5, dsig5) = sig_dsig(&e, g.a5, FLOOR);
        let (sig6, dsig6) = sig_dsig(&e, g.a6, FLOOR);
        self.s = (omega_d - p.omega_p) + sig5 * g.k5 + sig6 * g.k6; // Eq. 55
        let inner = e_dot.component_mul(&(dsig5 * g.k5 + dsig6 * g.k6))
            + omega_d_dot
            + self.s * g.h5
            + self.sw.apply(&self.s) * g.h6;
        LawOutput {
            torque_p: single_loop_torque(inner, p), // Eq. 57
            omega_d,
        }
    }

    fn surfaces(&self) -> [Vector3<f64>; 2] {
        [self.s, Vector3::zeros()]
    }
}

/// Conventional SMC (Eqs. 58–60), in radians, with Eq. 60's K7 θ_e read as
/// K7 θ̇_e (`docs/model.md` R11).
#[derive(Debug, Clone)]
pub struct Smc {
    g: SmcGains,
    sw: Switch,
    s: Vector3<f64>,
}

impl Smc {
    pub fn new(g: &SmcGains, mode: Switching, scale: f64, dt: f64) -> Self {
        Smc {
            g: g.clone(),
            sw: Switch::uniform(mode, scale, g.h8, dt),
            s: Vector3::zeros(),
        }
    }
}

impl ControlLaw for Smc {
    fn step(&mut self, p: &Plant, r: &Ref, _dt: f64) -> LawOutput {
        let g = &self.g;
        let Errors {
            omega_d,
            omega_d_dot,
            e,
            e_dot,
        } = errors(p, r);
        self.s = (omega_d - p.omega_p) + e * g.k7; // Eq. 58
        let inner = omega_d_dot + e_dot * g.k7 + self.s * g.h7 + self.sw.apply(&self.s) * g.h8;
        LawOutput {
            torque_p: single_loop_torque(inner, p), // Eq. 60
            omega_d,
        }
    }

    fn surfaces(&self) -> [Vector3<f64>; 2] {
        [self.s, Vector3::zeros()]
    }
}

/// One of the three laws, chosen by `[controller] kind`: a value (no box),
/// so that the stage is `Clone` without allocating (its warm-up copy,
/// `processes.NAME.warm_lead_us`).
#[allow(clippy::large_enum_variant)] // one per stage, by value on purpose
#[derive(Debug, Clone)]
pub enum Law {
    Digftsmc(Digftsmc),
    Gftsmc(Gftsmc),
    Smc(Smc),
}

impl Law {
    fn law(&mut self) -> &mut dyn ControlLaw {
        match self {
            Law::Digftsmc(l) => l,
            Law::Gftsmc(l) => l,
            Law::Smc(l) => l,
        }
    }

    fn law_ref(&self) -> &dyn ControlLaw {
        match self {
            Law::Digftsmc(l) => l,
            Law::Gftsmc(l) => l,
            Law::Smc(l) => l,
        }
    }
}

impl ControlLaw for Law {
    fn step(&mut self, plant: &Plant, r: &Ref, dt: f64) -> LawOutput {
        self.law().step(plant, r, dt)
    }
    fn start_at_zero_surface(&mut self) {
        self.law().start_at_zero_surface();
    }
    fn start_at_surfaces(&mut self, s: [Vector3<f64>; 2]) {
        self.law().start_at_surfaces(s);
    }
    fn hold_integrals(&mut self) {
        self.law().hold_integrals();
    }
    fn surfaces(&self) -> [Vector3<f64>; 2] {
        self.law_ref().surfaces()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sig_and_dsig() {
        let x = Vector3::new(-4.0, 0.0, 9.0);
        assert_eq!(sig(&x, 0.5), Vector3::new(-2.0, 0.0, 3.0));
        let d = dsig(&Vector3::new(0.0, 1.0, 4.0), 0.5, 1e-6);
        assert!((d.x - 0.5 * 1e-6f64.powf(-0.5)).abs() < 1e-6);
        assert_eq!(d.y, 0.5);
        assert_eq!(d.z, 0.25);
    }

    #[test]
    fn sig_dsig_is_sig_and_dsig() {
        for a in [0.3, 0.5, 0.7, 1.0, 1.5] {
            for x in [-3.0, -0.2, -1e-7, 0.0, 1e-9, 2e-6, 0.01, 0.8, 45.0] {
                let v = Vector3::new(x, -x, 0.5 * x);
                let (s, d) = sig_dsig(&v, a, FLOOR);
                let (s0, d0) = (sig(&v, a), dsig(&v, a, FLOOR));
                for i in 0..3 {
                    let close = |p: f64, q: f64| (p - q).abs() <= 1e-12 * q.abs().max(1e-300);
                    assert!(
                        close(s[i], s0[i]),
                        "sig a {a} x {}: {} {}",
                        v[i],
                        s[i],
                        s0[i]
                    );
                    assert!(
                        close(d[i], d0[i]),
                        "dsig a {a} x {}: {} {}",
                        v[i],
                        d[i],
                        d0[i]
                    );
                }
            }
        }
    }
}
