//! Specifications of the platform's sensors: a platform IMU, a carrier IMU
//! and four winch encoders. One spec serves three users: the simulated
//! hardware draws its errors from it, the sensor stage calibrates and
//! validates against it, and the estimator tunes its filter with it (as a
//! real estimator is tuned from the data sheet).

use serde::{Deserialize, Serialize};

use crate::params::ParamError;

/// One three-axis inertial sensor (gyro or accelerometer).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImuAxisSpec {
    /// White-noise density (unit/√Hz: rad/s/√Hz for a gyro, m/s²/√Hz for an
    /// accelerometer). The per-sample standard deviation is `noise_density / √dt`.
    pub noise_density: f64,
    /// Constant bias per axis (unit).
    pub bias: [f64; 3],
    /// Bias random walk (unit/s/√Hz... i.e. unit·s^-1/2): σ of the bias
    /// change over one second.
    pub bias_walk: f64,
    /// Quantisation step (unit); 0 = none.
    pub resolution: f64,
    /// Full scale (unit): readings saturate here.
    pub full_scale: f64,
}

impl ImuAxisSpec {
    /// A typical industrial MEMS gyro (rad/s): 0.005 °/s/√Hz of noise
    /// (0.3°/√h of angle random walk), an uncalibrated bias of up to
    /// 0.05 °/s, and a bias random walk of 0.00005 °/s/√s (10°/h/√h): the
    /// class of an ADIS16470 (0.34°/√h, 8°/h in-run bias stability).
    pub fn gyro() -> Self {
        ImuAxisSpec {
            noise_density: 0.005f64.to_radians(),
            bias: [
                0.05f64.to_radians(),
                -0.03f64.to_radians(),
                0.02f64.to_radians(),
            ],
            bias_walk: 0.00005f64.to_radians(),
            resolution: 1e-5,
            full_scale: 2000f64.to_radians(),
        }
    }
    /// A typical MEMS accelerometer (m/s²): 100 µg/√Hz.
    pub fn accel() -> Self {
        ImuAxisSpec {
            noise_density: 100e-6 * 9.81,
            bias: [0.02, -0.015, 0.01],
            bias_walk: 0.0,
            resolution: 1e-4,
            full_scale: 16.0 * 9.81,
        }
    }
    /// The same sensor, perfect.
    pub fn ideal(&self) -> Self {
        ImuAxisSpec {
            noise_density: 0.0,
            bias: [0.0; 3],
            bias_walk: 0.0,
            resolution: 0.0,
            full_scale: self.full_scale,
        }
    }
    fn validate(&self, key: &str) -> Result<(), ParamError> {
        let nn = |x: f64| x.is_finite() && x >= 0.0;
        if !nn(self.noise_density) {
            return Err(ParamError::new(
                format!("{key}.noise_density"),
                "must be >= 0",
            ));
        }
        if !self.bias.iter().all(|b| b.is_finite()) {
            return Err(ParamError::new(format!("{key}.bias"), "must be finite"));
        }
        if !nn(self.bias_walk) {
            return Err(ParamError::new(format!("{key}.bias_walk"), "must be >= 0"));
        }
        if !nn(self.resolution) {
            return Err(ParamError::new(format!("{key}.resolution"), "must be >= 0"));
        }
        if !(self.full_scale.is_finite() && self.full_scale > 0.0) {
            return Err(ParamError::new(format!("{key}.full_scale"), "must be > 0"));
        }
        Ok(())
    }
}

impl Default for ImuAxisSpec {
    fn default() -> Self {
        Self::gyro()
    }
}

/// The four winch encoders (cable length).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EncoderSpec {
    /// Quantisation step (m); 0 = none.
    pub resolution_m: f64,
    /// White noise per reading, standard deviation (m).
    pub noise_m: f64,
}

impl Default for EncoderSpec {
    fn default() -> Self {
        EncoderSpec {
            resolution_m: 1e-6,
            noise_m: 0.0,
        }
    }
}

/// Launch-file section `[sensors]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorSpecs {
    /// The single switch: every sensor perfect (no noise, bias or quantisation;
    /// the IMU offsets of `[sensor]` are then not applied).
    pub ideal: bool,
    /// Platform IMU gyro, in {P} (rad/s).
    pub platform_gyro: ImuAxisSpec,
    /// Platform IMU accelerometer, in {P} (m/s²).
    pub platform_accel: ImuAxisSpec,
    /// Carrier IMU gyro, in {O} (rad/s).
    pub carrier_gyro: ImuAxisSpec,
    /// Carrier IMU accelerometer, in {O} (m/s²).
    pub carrier_accel: ImuAxisSpec,
    /// Winch encoders.
    pub encoder: EncoderSpec,
    /// Where the carrier IMU is mounted, in {O} from O, the centre the
    /// catamaran rotates about (m): its accelerometer feels the tangential
    /// and centripetal accelerations of this lever arm.
    pub carrier_imu_position_m: [f64; 3],
    /// An optional heading source on the catamaran (a GNSS compass or a
    /// magnetometer), on its own service `hw/heading`.
    pub heading: HeadingSpec,
}

/// Launch-file section `[sensors.heading]`: a heading source measuring the
/// yaw of {O} in {S}.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HeadingSpec {
    /// The platform has one (sim-hardware simulates it, the estimator
    /// fuses it).
    pub enabled: bool,
    /// Samples per second.
    pub rate_hz: f64,
    /// White noise per sample, standard deviation (deg): a dual-antenna
    /// GNSS compass with a 1 m baseline gives about 0.2°.
    pub noise_deg: f64,
}

impl Default for HeadingSpec {
    fn default() -> Self {
        HeadingSpec {
            enabled: false,
            rate_hz: 10.0,
            noise_deg: 0.2,
        }
    }
}

impl Default for SensorSpecs {
    fn default() -> Self {
        SensorSpecs {
            ideal: false,
            platform_gyro: ImuAxisSpec::gyro(),
            platform_accel: ImuAxisSpec::accel(),
            carrier_gyro: ImuAxisSpec::gyro(),
            carrier_accel: ImuAxisSpec::accel(),
            encoder: EncoderSpec::default(),
            carrier_imu_position_m: [0.5, 0.3, -0.2],
            heading: HeadingSpec::default(),
        }
    }
}

impl SensorSpecs {
    /// The specs in effect: all perfect when `ideal` is set.
    pub fn effective(&self) -> SensorSpecs {
        if !self.ideal {
            return self.clone();
        }
        SensorSpecs {
            ideal: true,
            platform_gyro: self.platform_gyro.ideal(),
            platform_accel: self.platform_accel.ideal(),
            carrier_gyro: self.carrier_gyro.ideal(),
            carrier_accel: self.carrier_accel.ideal(),
            encoder: EncoderSpec {
                resolution_m: 0.0,
                noise_m: 0.0,
            },
            carrier_imu_position_m: self.carrier_imu_position_m,
            heading: HeadingSpec {
                noise_deg: 0.0,
                ..self.heading.clone()
            },
        }
    }

    /// Refuse values that make no sense, naming the key.
    pub fn validate(&self) -> Result<(), ParamError> {
        self.platform_gyro.validate("sensors.platform_gyro")?;
        self.platform_accel.validate("sensors.platform_accel")?;
        self.carrier_gyro.validate("sensors.carrier_gyro")?;
        self.carrier_accel.validate("sensors.carrier_accel")?;
        let e = &self.encoder;
        if !(e.resolution_m.is_finite() && (0.0..0.01).contains(&e.resolution_m)) {
            return Err(ParamError::new(
                "sensors.encoder.resolution_m",
                "must be in [0, 0.01) m",
            ));
        }
        if !(e.noise_m.is_finite() && (0.0..0.01).contains(&e.noise_m)) {
            return Err(ParamError::new(
                "sensors.encoder.noise_m",
                "must be in [0, 0.01) m",
            ));
        }
        if !self
            .carrier_imu_position_m
            .iter()
            .all(|x| x.is_finite() && x.abs() <= 20.0)
        {
            return Err(ParamError::new(
                "sensors.carrier_imu_position_m",
                "must be within 20 m of O on every axis",
            ));
        }
        let h = &self.heading;
        if !(h.rate_hz.is_finite() && (0.1..=1000.0).contains(&h.rate_hz)) {
            return Err(ParamError::new(
                "sensors.heading.rate_hz",
                "must be in [0.1, 1000] Hz",
            ));
        }
        if !(h.noise_deg.is_finite() && (0.0..=30.0).contains(&h.noise_deg)) {
            return Err(ParamError::new(
                "sensors.heading.noise_deg",
                "must be in [0, 30] deg",
            ));
        }
        Ok(())
    }
}
