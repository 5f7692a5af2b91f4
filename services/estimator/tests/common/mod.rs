//! A synthetic trajectory with exact sensor readings (and a noise model).
#![allow(dead_code)]

use nalgebra::Vector3;
use platform::catamaran::{Catamaran, CatamaranParams};
use platform::geometry::Geometry;
use platform::params::PlatformParams;
use platform::rotation::{jp_inv, rotation};
use platform::{a3, deg};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use shared_types::{Header, SenseSample, CH_ALL, PERIOD_NS};

pub const DT: f64 = PERIOD_NS as f64 * 1e-9;

/// The truth at one instant.
#[derive(Debug, Clone, Copy)]
pub struct Truth {
    pub theta: Vector3<f64>,
    pub omega_p: Vector3<f64>,
    pub theta_o: Vector3<f64>,
    pub omega_o: Vector3<f64>,
    pub alpha_o: Vector3<f64>,
    pub specific_force_o: Vector3<f64>,
}

/// θ(t) smooth and analytic, on a rolling catamaran.
pub struct Trajectory {
    pub geom: Geometry,
    pub cat: Catamaran,
    /// The carrier IMU's mount and the joint centre, in {O} (m).
    pub imu_at: Vector3<f64>,
    pub joint_at: Vector3<f64>,
}

impl Trajectory {
    pub fn new() -> Self {
        let p = PlatformParams::default();
        Trajectory {
            geom: Geometry::new(&p),
            cat: Catamaran::new(CatamaranParams::default(), p.gravity_mps2),
            imu_at: platform::v3(platform::sensors::SensorSpecs::default().carrier_imu_position_m),
            joint_at: platform::v3(p.joint_o_m),
        }
    }

    pub fn truth(&self, t: f64) -> Truth {
        let (a1, a2, a3_) = (deg(5.0), deg(4.0), deg(3.0));
        let theta = Vector3::new(
            a1 * t.sin(),
            a2 * (std::f64::consts::PI * t).cos(),
            a3_ * (0.7 * t + 0.3).sin(),
        );
        let theta_dot = Vector3::new(
            a1 * t.cos(),
            -a2 * std::f64::consts::PI * (std::f64::consts::PI * t).sin(),
            0.7 * a3_ * (0.7 * t + 0.3).cos(),
        );
        let omega_p = jp_inv(&theta) * theta_dot;
        let st = self.cat.state(t);
        Truth {
            theta,
            omega_p,
            theta_o: st.theta_o,
            omega_o: st.carrier.omega_o,
            alpha_o: st.carrier.alpha_o,
            specific_force_o: st.carrier.specific_force_o,
        }
    }

    /// The exact (ideal-sensor) sample of hardware cycle `k`.
    pub fn sample(&self, k: u64) -> (SenseSample, Truth) {
        let t = k as f64 * DT;
        let tr = self.truth(t);
        let r = rotation(&tr.theta);
        let gyro_p = tr.omega_p + r.transpose() * tr.omega_o;
        // each accelerometer where it is: the lever arms' accelerations
        let arm = |c: &Vector3<f64>| tr.alpha_o.cross(c) + tr.omega_o.cross(&tr.omega_o.cross(c));
        let accel_o = tr.specific_force_o + arm(&self.imu_at);
        let accel_p = r.transpose() * (tr.specific_force_o + arm(&self.joint_at));
        let s = SenseSample {
            header: Header {
                seq: k,
                cycle: k,
                origin_ns: k * PERIOD_NS,
                stamp_ns: k * PERIOD_NS + 1000,
                epoch: 1,
                flags: 0,
            },
            gyro_p: a3(&gyro_p),
            accel_p: a3(&accel_p),
            gyro_o: a3(&tr.omega_o),
            accel_o: a3(&accel_o),
            cable_len: self.geom.cables(&r).len,
            valid: CH_ALL,
            _pad: 0,
        };
        (s, tr)
    }
}

/// Sensor errors drawn from a seeded RNG.
pub struct Noise {
    rng: ChaCha8Rng,
    std: Normal<f64>,
    pub gyro_p_bias: Vector3<f64>,
    pub gyro_density: f64,
    pub gyro_resolution: f64,
    pub encoder_resolution: f64,
    pub encoder_noise: f64,
    pub accel_density: f64,
}

impl Noise {
    pub fn new(seed: u64, gyro_p_bias: Vector3<f64>) -> Self {
        Noise {
            rng: ChaCha8Rng::seed_from_u64(seed),
            std: Normal::new(0.0, 1.0).unwrap(),
            gyro_p_bias,
            gyro_density: deg(0.005),
            gyro_resolution: 1e-5,
            encoder_resolution: 1e-6,
            encoder_noise: 0.0,
            accel_density: 100e-6 * 9.81,
        }
    }

    fn n(&mut self) -> f64 {
        self.std.sample(&mut self.rng)
    }

    fn quant(x: f64, res: f64) -> f64 {
        if res > 0.0 {
            (x / res).round() * res
        } else {
            x
        }
    }

    /// Add the errors to an exact sample.
    pub fn apply(&mut self, s: &mut SenseSample) {
        let sg = self.gyro_density / DT.sqrt();
        for i in 0..3 {
            let g = s.gyro_p[i] + self.gyro_p_bias[i] + sg * self.n();
            s.gyro_p[i] = Self::quant(g, self.gyro_resolution);
            let g = s.gyro_o[i] + sg * self.n();
            s.gyro_o[i] = Self::quant(g, self.gyro_resolution);
            s.accel_o[i] += self.accel_density / DT.sqrt() * self.n();
        }
        for i in 0..4 {
            let l = s.cable_len[i] + self.encoder_noise * self.n();
            s.cable_len[i] = Self::quant(l, self.encoder_resolution);
        }
    }
}

pub fn max_abs_diff(a: &[f64; 3], b: &Vector3<f64>) -> f64 {
    (0..3).map(|i| (a[i] - b[i]).abs()).fold(0.0, f64::max)
}
