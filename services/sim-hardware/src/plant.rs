//! The plant: the end-effector's attitude and rate, integrated with RK4 at a
//! sub-step inside each period, under cable tensions, wave torque, gravity
//! and the catamaran's motion.

use nalgebra::{Matrix3, Vector3, Vector4};
use platform::catamaran::{Catamaran, CatamaranState};
use platform::dynamics::Body;
use platform::geometry::Geometry;
use platform::rotation::{euler_from_rotation, rotation, EulerTrig};
use platform::waves::{hermite, Waves};
use platform::{a3, v3};
use shared_types::{Header, Truth, PERIOD_NS};

pub use crate::state::PlantState;
use crate::winch::WinchDrives;
use crate::HardwareSetup;

/// Wave torque and its derivative at the two ends of one period.
#[derive(Debug, Clone, Copy)]
struct WaveSpan {
    cycle: u64,
    y0: Vector3<f64>,
    d0: Vector3<f64>,
    y1: Vector3<f64>,
    d1: Vector3<f64>,
}

/// The plant.
pub struct Plant {
    body: Body,
    geom: Geometry,
    waves: Waves,
    cat: Catamaran,
    substep_ns: u64,
    t_ns: u64,
    theta: Vector3<f64>,
    omega_p: Vector3<f64>,
    span: WaveSpan,
}

impl Plant {
    /// The plant at its initial state, t = 0.
    pub fn new(s: &HardwareSetup) -> Self {
        let waves = Waves::new(&s.waves, s.seed);
        let mut plant = Plant {
            body: Body::new(&s.platform),
            geom: Geometry::new(&s.platform),
            cat: Catamaran::new(s.catamaran.clone(), s.platform.gravity_mps2),
            substep_ns: u64::from(s.hardware.sim.substep_us) * 1000,
            t_ns: 0,
            theta: v3(s.hardware.initial.theta_deg).map(f64::to_radians),
            omega_p: v3(s.hardware.initial.omega_dps).map(f64::to_radians),
            span: WaveSpan {
                cycle: u64::MAX,
                y0: Vector3::zeros(),
                d0: Vector3::zeros(),
                y1: Vector3::zeros(),
                d1: Vector3::zeros(),
            },
            waves,
        };
        plant.wave_span(0);
        plant
    }

    /// Simulated time (ns).
    pub fn time_ns(&self) -> u64 {
        self.t_ns
    }

    /// Attitude of {P} relative to {O} (rad).
    pub fn theta(&self) -> Vector3<f64> {
        self.theta
    }

    /// Body rate of {P} relative to {O}, in {P} (rad/s).
    pub fn omega_p(&self) -> Vector3<f64> {
        self.omega_p
    }

    /// The geometry.
    pub fn geometry(&self) -> &Geometry {
        &self.geom
    }

    /// The body.
    pub fn body(&self) -> &Body {
        &self.body
    }

    /// The catamaran's state at simulated time `t_ns`.
    pub fn catamaran(&self, t_ns: u64) -> CatamaranState {
        self.cat.state(t_ns as f64 * 1e-9)
    }

    /// The wave realisation.
    pub fn waves(&self) -> &Waves {
        &self.waves
    }

    fn wave_span(&mut self, cycle: u64) {
        if self.span.cycle == cycle {
            return;
        }
        let p = PERIOD_NS as f64 * 1e-9;
        let (y0, d0) = if self.span.cycle.wrapping_add(1) == cycle {
            (self.span.y1, self.span.d1)
        } else {
            self.waves.torque(cycle as f64 * p)
        };
        let (y1, d1) = self.waves.torque((cycle + 1) as f64 * p);
        self.span = WaveSpan {
            cycle,
            y0,
            d0,
            y1,
            d1,
        };
    }

    /// The wave torque at `t_ns`, in {P}: exact at period boundaries, cubic
    /// Hermite inside (error ≈ 1e-11 relative).
    pub fn wave_torque(&mut self, t_ns: u64) -> Vector3<f64> {
        let cycle = t_ns / PERIOD_NS;
        self.wave_span(cycle);
        let s = (t_ns - cycle * PERIOD_NS) as f64 / PERIOD_NS as f64;
        let sp = &self.span;
        hermite(&sp.y0, &sp.d0, &sp.y1, &sp.d1, PERIOD_NS as f64 * 1e-9, s)
    }

    /// Cable lengths and their rates at (θ, ω_p): l̇ = −J R ω_p.
    pub fn cable_state(&self, theta: &Vector3<f64>, omega: &Vector3<f64>) -> ([f64; 4], [f64; 4]) {
        let r = rotation(theta);
        let c = self.geom.cables(&r);
        let ldot = -(c.jacobian() * (r * omega));
        (c.len, [ldot[0], ldot[1], ldot[2], ldot[3]])
    }

    /// Time derivative of (θ, ω_p) under the drives' tensions (which depend
    /// on the cable state while braked) and wave torque `m_e`.
    fn derivative(
        &self,
        theta: &Vector3<f64>,
        omega: &Vector3<f64>,
        winches: &WinchDrives,
        m_e: &Vector3<f64>,
        cat: &CatamaranState,
    ) -> (Vector3<f64>, Vector3<f64>) {
        let trig = EulerTrig::of(theta);
        let r = trig.rotation();
        let c = self.geom.cables(&r);
        let j = c.jacobian();
        let tension = if winches.holds_lengths() {
            let ldot = -(j * (r * omega));
            Vector4::from(winches.tension(&c.len, &[ldot[0], ldot[1], ldot[2], ldot[3]]))
        } else {
            Vector4::from(*winches.applied())
        };
        let m_cable_p = r.transpose() * (j.transpose() * tension);
        let torque = m_cable_p + m_e;
        (
            trig.jp() * omega,
            self.body.omega_p_dot(&r, omega, &torque, &cat.carrier),
        )
    }

    /// Integrate up to `t_end_ns` with RK4 sub-steps; the drives' applied
    /// tensions are held over each sub-step (zero-order hold).
    pub fn advance_to(&mut self, t_end_ns: u64, winches: &mut WinchDrives) {
        while self.t_ns < t_end_ns {
            // sub-steps stay on the grid of the period so that an early
            // command only splits the sub-step it falls in
            let next_grid = (self.t_ns / self.substep_ns + 1) * self.substep_ns;
            let t1 = next_grid.min(t_end_ns);
            let h_ns = t1 - self.t_ns;
            let h = h_ns as f64 * 1e-9;
            if winches.timed_out(self.t_ns) {
                let (len, ldot) = self.cable_state(&self.theta, &self.omega_p);
                winches.engage(&len, &ldot);
            }
            winches.advance(h);
            let w = &*winches;
            let t0 = self.t_ns;
            let tm = t0 + h_ns / 2;
            let (me0, mem, me1) = (
                self.wave_torque(t0),
                self.wave_torque(tm),
                self.wave_torque(t1),
            );
            let (c0, cm, c1) = (self.catamaran(t0), self.catamaran(tm), self.catamaran(t1));
            let (th, om) = (self.theta, self.omega_p);
            let (k1t, k1w) = self.derivative(&th, &om, w, &me0, &c0);
            let (k2t, k2w) = self.derivative(
                &(th + k1t * (h / 2.0)),
                &(om + k1w * (h / 2.0)),
                w,
                &mem,
                &cm,
            );
            let (k3t, k3w) = self.derivative(
                &(th + k2t * (h / 2.0)),
                &(om + k2w * (h / 2.0)),
                w,
                &mem,
                &cm,
            );
            let (k4t, k4w) = self.derivative(&(th + k3t * h), &(om + k3w * h), w, &me1, &c1);
            self.theta = th + (k1t + k2t * 2.0 + k3t * 2.0 + k4t) * (h / 6.0);
            self.omega_p = om + (k1w + k2w * 2.0 + k3w * 2.0 + k4w) * (h / 6.0);
            self.t_ns = t1;
        }
    }

    /// The true state, for the recorder.
    pub fn truth(&mut self, header: Header, winches: &WinchDrives) -> Truth {
        let cat = self.catamaran(self.t_ns);
        let r = rotation(&self.theta);
        let m_e = self.wave_torque(self.t_ns);
        Truth {
            header,
            theta: a3(&self.theta),
            omega_p: a3(&self.omega_p),
            theta_cam_s: a3(&euler_from_rotation(&(cat.r_so * r))),
            theta_o: a3(&cat.theta_o),
            omega_o: a3(&cat.carrier.omega_o),
            wave_torque_p: a3(&m_e),
            tension: {
                let (len, ldot) = self.cable_state(&self.theta, &self.omega_p);
                winches.tension(&len, &ldot)
            },
            braked: u32::from(winches.braked()),
            ..Truth::default()
        }
    }

    /// The rotation {P} → {O} now.
    pub fn rotation(&self) -> Matrix3<f64> {
        rotation(&self.theta)
    }

    /// A snapshot to resume from.
    pub fn state(&self, w: &WinchDrives) -> PlantState {
        PlantState {
            t_ns: self.t_ns,
            theta: a3(&self.theta),
            omega_p: a3(&self.omega_p),
            setpoint: *w.setpoint(),
            applied: *w.applied(),
            braked: w.braked(),
            hold_len: w.hold().0,
            hold_tension: w.hold().1,
        }
    }

    pub(crate) fn restore(&mut self, s: &PlantState) {
        self.t_ns = s.t_ns;
        self.theta = v3(s.theta);
        self.omega_p = v3(s.omega_p);
    }
}
