//! The IMU calibration of `stillwater calibrate`: the sensor stage's
//! offsets (`[sensor] *_offset`) from a still period.
//!
//! The platform is held still at home relative to a catamaran at rest (at
//! the dock, on its trailer: `catamaran.enabled = false`, no waves), so
//! every gyro should read zero and every accelerometer gravity alone. Over
//! the still period (after `settle_s`):
//! - gyro offsets: the mean reading of each gyro;
//! - carrier accelerometer: mean − (0, 0, g): the catamaran at rest
//!   *defines* level (a tilt of the hull at the dock and an accelerometer
//!   bias look alike; the horizon the stabilizer holds is the one the
//!   catamaran had when it was calibrated);
//! - platform accelerometer: mean − R(θ)ᵀ (0, 0, g), θ the estimator's
//!   attitude of {P} (forward kinematics of the encoders).
//!
//! With the simulated hardware the still period is simulated; the same
//! arithmetic applies to a recording of real hardware at the dock. The
//! earth's rotation (up to 15°/h) is part of what a real gyro reads at
//! rest: it ends up in the gyro offsets, which is right for as long as the
//! platform's heading and latitude stay those of the calibration.

use nalgebra::Vector3;
use serde::Serialize;

use launch_config::LaunchConfig;
use platform::rotation::rotation;
use platform::{a3, v3};

use crate::Chain;

/// What a calibration found.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Calibration {
    /// `[sensor]` offsets, in sensor units (rad/s, m/s²).
    pub gyro_p_offset: [f64; 3],
    pub accel_p_offset: [f64; 3],
    pub gyro_o_offset: [f64; 3],
    pub accel_o_offset: [f64; 3],
    /// The still readings the means are taken of.
    pub samples: u64,
    /// The largest standard deviation of a mean, per kind (rad/s, m/s²):
    /// how well the offsets are known.
    pub gyro_sigma: f64,
    pub accel_sigma: f64,
}

/// Sums of a mean and its spread.
#[derive(Debug, Clone, Copy, Default)]
struct Acc {
    n: u64,
    sum: Vector3<f64>,
    sq: Vector3<f64>,
}

impl Acc {
    fn push(&mut self, x: &Vector3<f64>) {
        self.n += 1;
        self.sum += x;
        self.sq += x.component_mul(x);
    }
    fn mean(&self) -> Vector3<f64> {
        self.sum / self.n.max(1) as f64
    }
    /// The largest standard deviation of the mean over the axes.
    fn sigma_of_mean(&self) -> f64 {
        let n = self.n.max(2) as f64;
        let m = self.mean();
        let var = (self.sq / n - m.component_mul(&m)).map(|v| v.max(0.0));
        (var.max() / n).sqrt()
    }
}

/// `cfg` at the dock: the catamaran at rest, no waves, the platform held
/// at home, the calibration under test off (offsets 0, scales kept).
pub fn dock(cfg: &LaunchConfig, duration_s: f64) -> LaunchConfig {
    let mut c = cfg.clone();
    c.catamaran.enabled = false;
    c.waves.enabled = false;
    c.reference.scenario = controller::reference::Scenario::Hold;
    c.reference.hold_deg = [0.0; 3];
    c.run.duration_s = duration_s;
    c.run.until_stopped = false;
    c.sensor.gyro_p_offset = [0.0; 3];
    c.sensor.accel_p_offset = [0.0; 3];
    c.sensor.gyro_o_offset = [0.0; 3];
    c.sensor.accel_o_offset = [0.0; 3];
    c
}

/// Calibrate the simulated IMUs of `cfg`: `duration_s` at the dock, the
/// first `settle_s` left out.
pub fn calibrate(
    cfg: &LaunchConfig,
    duration_s: f64,
    settle_s: f64,
) -> anyhow::Result<Calibration> {
    anyhow::ensure!(
        duration_s.is_finite() && settle_s.is_finite() && duration_s >= settle_s + 1.0,
        "the still period must last at least a second after settle_s ({settle_s} s)"
    );
    let c = dock(cfg, duration_s);
    let g = c.platform.gravity_mps2;
    let mut chain = Chain::new(&c)?;
    let (mut gp, mut ap, mut go, mut ao) = (
        Acc::default(),
        Acc::default(),
        Acc::default(),
        Acc::default(),
    );
    let settle = (settle_s * 1e9 / shared_types::PERIOD_NS as f64) as u64;
    for k in 0..c.cycles() {
        let (raw, est) = chain.cycle_raw();
        if k < settle {
            continue;
        }
        let up_p = rotation(&v3(est.theta)).transpose() * Vector3::new(0.0, 0.0, g);
        gp.push(&v3(raw.gyro_p));
        go.push(&v3(raw.gyro_o));
        ao.push(&(v3(raw.accel_o) - Vector3::new(0.0, 0.0, g)));
        ap.push(&(v3(raw.accel_p) - up_p));
    }
    Ok(Calibration {
        gyro_p_offset: a3(&gp.mean()),
        accel_p_offset: a3(&ap.mean()),
        gyro_o_offset: a3(&go.mean()),
        accel_o_offset: a3(&ao.mean()),
        samples: gp.n,
        gyro_sigma: gp.sigma_of_mean().max(go.sigma_of_mean()),
        accel_sigma: ap.sigma_of_mean().max(ao.sigma_of_mean()),
    })
}

impl Calibration {
    /// The `[sensor]` lines of a launch file.
    pub fn to_toml(&self) -> String {
        let f = |v: &[f64; 3]| format!("[{:e}, {:e}, {:e}]", v[0], v[1], v[2]);
        format!(
            "# stillwater calibrate: {} still readings; the offsets are known to \
             {:.1e} rad/s (gyros) and {:.1e} m/s² (accelerometers), 1 σ\n\
             [sensor]\ngyro_p_offset = {}\naccel_p_offset = {}\ngyro_o_offset = {}\naccel_o_offset = {}\n",
            self.samples,
            self.gyro_sigma,
            self.accel_sigma,
            f(&self.gyro_p_offset),
            f(&self.accel_p_offset),
            f(&self.gyro_o_offset),
            f(&self.accel_o_offset),
        )
    }
}
