//! The sensor models of the simulated hardware: each reading is the true
//! value plus bias, white noise and bias random walk, quantised and
//! saturated at full scale, as the spec in `platform::sensors` says.

use nalgebra::Vector3;
use platform::a3;
use platform::sensors::{ImuAxisSpec, SensorSpecs};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use shared_types::{Header, HeadingSample, RawHw};

use crate::plant::Plant;
use crate::winch::WinchDrives;

/// One three-axis inertial sensor with its present bias.
#[derive(Debug, Clone)]
struct Imu {
    spec: ImuAxisSpec,
    bias: Vector3<f64>,
}

impl Imu {
    fn new(spec: &ImuAxisSpec) -> Self {
        Imu {
            spec: spec.clone(),
            bias: platform::v3(spec.bias),
        }
    }

    fn read(&mut self, truth: &Vector3<f64>, dt: f64, rng: &mut ChaCha8Rng) -> [f64; 3] {
        let s = &self.spec;
        let sigma = s.noise_density / dt.sqrt();
        let walk = s.bias_walk * dt.sqrt();
        let mut out = [0.0; 3];
        for i in 0..3 {
            let mut v = truth[i] + self.bias[i];
            if sigma > 0.0 {
                v += sigma * rng.sample::<f64, _>(StandardNormal);
            }
            if walk > 0.0 {
                self.bias[i] += walk * rng.sample::<f64, _>(StandardNormal);
            }
            out[i] = quantise(v, s.resolution).clamp(-s.full_scale, s.full_scale);
        }
        out
    }
}

fn quantise(v: f64, res: f64) -> f64 {
    if res > 0.0 {
        (v / res).round() * res
    } else {
        v
    }
}

/// All the sensors of the platform.
#[derive(Debug, Clone)]
pub struct SensorModel {
    gyro_p: Imu,
    accel_p: Imu,
    gyro_o: Imu,
    accel_o: Imu,
    enc_res: f64,
    enc_noise: f64,
    /// Where the carrier IMU sits in {O}, from O (m).
    carrier_imu_at: Vector3<f64>,
    rng: ChaCha8Rng,
    heading: Option<HeadingSource>,
}

/// The simulated heading source: the catamaran's true yaw plus white noise,
/// every `period_ns`, from a noise stream of its own (switching it on
/// changes no other sensor's noise).
#[derive(Debug, Clone)]
struct HeadingSource {
    period_ns: u64,
    sigma_rad: f64,
    next_ns: u64,
    seq: u64,
    rng: ChaCha8Rng,
}

impl SensorModel {
    /// Sensors with the effective `specs`; their noise is drawn from `seed`.
    pub fn new(specs: &SensorSpecs, seed: u64) -> Self {
        SensorModel {
            gyro_p: Imu::new(&specs.platform_gyro),
            accel_p: Imu::new(&specs.platform_accel),
            gyro_o: Imu::new(&specs.carrier_gyro),
            accel_o: Imu::new(&specs.carrier_accel),
            enc_res: specs.encoder.resolution_m,
            enc_noise: specs.encoder.noise_m,
            carrier_imu_at: platform::v3(specs.carrier_imu_position_m),
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x5345_4e53_4f52_5321),
            heading: specs.heading.enabled.then(|| HeadingSource {
                period_ns: (1e9 / specs.heading.rate_hz).round().max(1.0) as u64,
                sigma_rad: specs.heading.noise_deg.to_radians(),
                next_ns: 0,
                seq: 0,
                rng: ChaCha8Rng::seed_from_u64(seed ^ 0x4845_4144_494e_4721),
            }),
        }
    }

    /// Read every sensor at the plant's present instant.
    pub fn read(&mut self, plant: &Plant, winches: &WinchDrives, header: Header, dt: f64) -> RawHw {
        let cat = plant.catamaran(plant.time_ns());
        let r = plant.rotation();
        let rt = r.transpose();
        let car = &cat.carrier;
        // platform gyro: the absolute rate Ω = ω_p + Rᵀ ω_o, in {P}
        let big_omega = plant.omega_p() + rt * car.omega_o;
        // platform accelerometer at the joint centre P: Rᵀ (a_P − g) in {P}
        let p = plant.body().joint_o;
        let w = car.omega_o;
        let f_p = rt * (car.specific_force_o + car.alpha_o.cross(&p) + w.cross(&w.cross(&p)));
        // carrier accelerometer where it is mounted: plus the tangential
        // and centripetal accelerations of its lever arm
        let c = self.carrier_imu_at;
        let f_o = car.specific_force_o + car.alpha_o.cross(&c) + w.cross(&w.cross(&c));
        let cables = plant.geometry().cables(&r);
        let mut cable_len = cables.len;
        for l in cable_len.iter_mut() {
            let mut v = *l;
            if self.enc_noise > 0.0 {
                v += self.enc_noise * self.rng.sample::<f64, _>(StandardNormal);
            }
            *l = quantise(v, self.enc_res);
        }
        RawHw {
            header,
            gyro_p: self.gyro_p.read(&big_omega, dt, &mut self.rng),
            accel_p: self.accel_p.read(&f_p, dt, &mut self.rng),
            gyro_o: self.gyro_o.read(&car.omega_o, dt, &mut self.rng),
            accel_o: self.accel_o.read(&f_o, dt, &mut self.rng),
            cable_len,
            tension_meas: *winches.applied(),
            stale: 0,
            _pad: 0,
        }
    }

    /// A heading sample when one is due at the plant's present instant
    /// (the heading source's rate), under `header` (of the last read).
    pub fn heading(&mut self, plant: &Plant, header: Header) -> Option<HeadingSample> {
        let h = self.heading.as_mut()?;
        let t = plant.time_ns();
        if t < h.next_ns {
            return None;
        }
        h.next_ns = t + h.period_ns;
        let yaw = plant.catamaran(t).theta_o.z;
        let noise = h.sigma_rad * h.rng.sample::<f64, _>(StandardNormal);
        h.seq += 1;
        Some(HeadingSample {
            header: Header {
                seq: h.seq - 1,
                ..header
            },
            heading_rad: platform::rotation::wrap_pi(yaw + noise),
            // a source states its accuracy; an exact one still says a little
            sigma_rad: h.sigma_rad.max(1e-6),
        })
    }

    /// The platform gyro's present bias (for tests of the estimator).
    pub fn platform_gyro_bias(&self) -> [f64; 3] {
        a3(&self.gyro_p.bias)
    }

    /// The present biases: platform gyro, platform accelerometer, carrier
    /// gyro, carrier accelerometer (the truth the estimator is judged by).
    pub fn biases(&self) -> [[f64; 3]; 4] {
        [
            a3(&self.gyro_p.bias),
            a3(&self.accel_p.bias),
            a3(&self.gyro_o.bias),
            a3(&self.accel_o.bias),
        ]
    }

    /// What a [`Self::read`] changes in the model (the noise generator and
    /// the biases' random walks), to undo a read whose readings are not
    /// used ([`Self::undo_read`]).
    pub fn read_state(&self) -> ReadState {
        ReadState {
            rng: self.rng.clone(),
            bias: [
                self.gyro_p.bias,
                self.accel_p.bias,
                self.gyro_o.bias,
                self.accel_o.bias,
            ],
        }
    }

    /// Back to `s`, as if the reads since [`Self::read_state`] had not
    /// happened.
    pub fn undo_read(&mut self, s: ReadState) {
        self.rng = s.rng;
        [
            self.gyro_p.bias,
            self.accel_p.bias,
            self.gyro_o.bias,
            self.accel_o.bias,
        ] = s.bias;
    }
}

/// The state a read moves on ([`SensorModel::read_state`]).
#[derive(Debug, Clone)]
pub struct ReadState {
    rng: ChaCha8Rng,
    bias: [Vector3<f64>; 4],
}
