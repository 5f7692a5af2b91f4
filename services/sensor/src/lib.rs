//! The sensor stage: raw hardware readings ([`RawHw`]) → calibrated,
//! validated SI samples ([`SenseSample`]) with per-channel validity.
//!
//! Channels (the `CH_*` bits of `SenseSample::valid`): the platform gyro and
//! accelerometer, the carrier gyro and accelerometer (three axes each, one
//! bit per sensor) and the four winch encoders (one bit each,
//! `CH_ENCODER_0 << i`).
//!
//! Per channel, every cycle:
//! - calibration: `value = (raw − offset) · scale` per axis (encoders: `raw − offset`);
//! - a non-finite raw reading → `FLAG_NON_FINITE`;
//! - an IMU reading at or beyond its full scale (it saturated), or a
//!   calibrated value outside the ranges the downstream validator accepts
//!   (`shared_types::Ranges::default()`; cable lengths in `(0, 2]` m)
//!   → `FLAG_OUT_OF_RANGE`;
//! - a reading bit-identical for [`stuck_after`] consecutive cycles on a
//!   sensor whose spec has noise → `FLAG_STUCK` (an ideal sensor may
//!   legitimately repeat itself, so it is never called stuck). The count
//!   follows from the data sheet: the fewest repeats a live sensor makes
//!   less than once in 10¹³ cycles (6 for the default IMUs), at most
//!   `stuck_cycles`;
//! - a channel the hardware marks stale (`RawHw::stale`: its sensor
//!   delivered no new reading) for `silent_cycles` cycles in a row
//!   → `FLAG_SILENT` (the sensor stopped); a stale reading under that
//!   count passes as it is (the last one the sensor delivered).
//!
//! A bad channel has its `valid` bit cleared and its value replaced by the
//! channel's last valid value (0 if it never had one), so the sample never
//! carries a non-finite number. The header carries the union of the
//! channels' fault flags.

use platform::params::ParamError;
use platform::sensors::SensorSpecs;
use serde::{Deserialize, Serialize};
use shared_types::{
    Flags, Header, Ranges, RawHw, SenseSample, CH_ACCEL_O, CH_ACCEL_P, CH_ALL, CH_ENCODER_0,
    CH_GYRO_O, CH_GYRO_P, FLAG_NON_FINITE, FLAG_OUT_OF_RANGE, FLAG_SILENT, FLAG_STUCK, PERIOD_NS,
};
use thiserror::Error;

/// Number of channels (bits of `SenseSample::valid`).
pub const N_CHANNELS: usize = 8;

/// Names of the channels, by bit index, for logs and reports (the first
/// of `shared_types::SENSOR_FAULT_NAMES`).
pub const CHANNEL_NAMES: &[&str] = shared_types::SENSOR_FAULT_NAMES.split_at(N_CHANNELS).0;

/// Launch-file section `[sensor]`: the calibration of each channel and the
/// stuck detector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorConfig {
    /// Platform gyro scale per axis (calibrated = (raw − offset) · scale).
    pub gyro_p_scale: [f64; 3],
    /// Platform gyro offset per axis (rad/s).
    pub gyro_p_offset: [f64; 3],
    /// Platform accelerometer scale per axis.
    pub accel_p_scale: [f64; 3],
    /// Platform accelerometer offset per axis (m/s²).
    pub accel_p_offset: [f64; 3],
    /// Carrier gyro scale per axis.
    pub gyro_o_scale: [f64; 3],
    /// Carrier gyro offset per axis (rad/s).
    pub gyro_o_offset: [f64; 3],
    /// Carrier accelerometer scale per axis.
    pub accel_o_scale: [f64; 3],
    /// Carrier accelerometer offset per axis (m/s²).
    pub accel_o_offset: [f64; 3],
    /// Encoder offsets (m): cable length = raw − offset.
    pub encoder_offset_m: [f64; 4],
    /// A noisy channel whose reading is bit-identical for this many
    /// consecutive cycles is stuck, or sooner when its data sheet makes
    /// that many repeats unlikely enough ([`stuck_after`]). 0 switches the
    /// detector off.
    pub stuck_cycles: u32,
    /// A channel whose sensor delivers no new reading for this many cycles
    /// in a row has stopped (an IMU may skip one sample now and then
    /// against the hardware's clock). 0 switches the detector off.
    pub silent_cycles: u32,
}

impl Default for SensorConfig {
    fn default() -> Self {
        SensorConfig {
            gyro_p_scale: [1.0; 3],
            gyro_p_offset: [0.0; 3],
            accel_p_scale: [1.0; 3],
            accel_p_offset: [0.0; 3],
            gyro_o_scale: [1.0; 3],
            gyro_o_offset: [0.0; 3],
            accel_o_scale: [1.0; 3],
            accel_o_offset: [0.0; 3],
            encoder_offset_m: [0.0; 4],
            stuck_cycles: 50,
            silent_cycles: 3,
        }
    }
}

fn check_scale(key: &str, v: &[f64]) -> Result<(), ParamError> {
    if v.iter().all(|x| x.is_finite() && *x != 0.0) {
        Ok(())
    } else {
        Err(ParamError::new(
            key,
            "every scale must be a finite, non-zero number",
        ))
    }
}

fn check_offset(key: &str, v: &[f64]) -> Result<(), ParamError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(ParamError::new(key, "every offset must be a finite number"))
    }
}

impl SensorConfig {
    /// This calibration for the sensors `specs`: with `sensors.ideal`
    /// (perfect sensors, no bias) the IMU offsets are 0.
    pub fn for_specs(&self, specs: &SensorSpecs) -> SensorConfig {
        if !specs.ideal {
            return self.clone();
        }
        SensorConfig {
            gyro_p_offset: [0.0; 3],
            accel_p_offset: [0.0; 3],
            gyro_o_offset: [0.0; 3],
            accel_o_offset: [0.0; 3],
            ..self.clone()
        }
    }

    /// The IMU offsets: platform gyro, platform accelerometer, carrier
    /// gyro, carrier accelerometer.
    pub fn imu_offsets(&self) -> [[f64; 3]; 4] {
        [
            self.gyro_p_offset,
            self.accel_p_offset,
            self.gyro_o_offset,
            self.accel_o_offset,
        ]
    }

    /// Refuse values that make no sense, naming the launch-file key.
    pub fn validate(&self) -> Result<(), ParamError> {
        check_scale("sensor.gyro_p_scale", &self.gyro_p_scale)?;
        check_offset("sensor.gyro_p_offset", &self.gyro_p_offset)?;
        check_scale("sensor.accel_p_scale", &self.accel_p_scale)?;
        check_offset("sensor.accel_p_offset", &self.accel_p_offset)?;
        check_scale("sensor.gyro_o_scale", &self.gyro_o_scale)?;
        check_offset("sensor.gyro_o_offset", &self.gyro_o_offset)?;
        check_scale("sensor.accel_o_scale", &self.accel_o_scale)?;
        check_offset("sensor.accel_o_offset", &self.accel_o_offset)?;
        check_offset("sensor.encoder_offset_m", &self.encoder_offset_m)?;
        if self.stuck_cycles == 1 {
            return Err(ParamError::new(
                "sensor.stuck_cycles",
                "must be 0 (off) or >= 2: every reading equals itself for one cycle",
            ));
        }
        if self.silent_cycles > 1000 {
            return Err(ParamError::new(
                "sensor.silent_cycles",
                "must be at most 1000 (a second of a stopped sensor passing as live)",
            ));
        }
        Ok(())
    }
}

/// Why a sensor stage could not be built.
#[derive(Debug, Error, PartialEq)]
pub enum ConfigError {
    /// A parameter makes no sense (the key is named).
    #[error("sensor configuration: {0}")]
    Param(#[from] ParamError),
}

/// Counts of invalid channel readings since start, per fault kind and per
/// channel (index = bit index of `CH_*`, see [`CHANNEL_NAMES`]). A reading
/// with several faults counts in each of its kinds, once in `invalid`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RejectedChannels {
    /// Non-finite readings.
    pub non_finite: [u64; N_CHANNELS],
    /// Saturated or out-of-range readings.
    pub out_of_range: [u64; N_CHANNELS],
    /// Stuck readings.
    pub stuck: [u64; N_CHANNELS],
    /// Readings of a sensor that stopped (silent).
    pub silent: [u64; N_CHANNELS],
    /// Cycles each channel was invalid, for any reason.
    pub invalid: [u64; N_CHANNELS],
}

impl RejectedChannels {
    /// All invalid channel readings since start.
    pub fn total(&self) -> u64 {
        self.invalid.iter().sum()
    }
    /// Non-finite readings over all channels.
    pub fn total_non_finite(&self) -> u64 {
        self.non_finite.iter().sum()
    }
    /// Out-of-range readings over all channels.
    pub fn total_out_of_range(&self) -> u64 {
        self.out_of_range.iter().sum()
    }
    /// Stuck readings over all channels.
    pub fn total_stuck(&self) -> u64 {
        self.stuck.iter().sum()
    }
    /// Silent readings over all channels.
    pub fn total_silent(&self) -> u64 {
        self.silent.iter().sum()
    }
}

/// The range a channel's values must lie in.
#[derive(Debug, Clone, Copy)]
enum Limits {
    /// An IMU axis: the raw reading below full scale, the calibrated value within ±max.
    Symmetric { full_scale: f64, max: f64 },
    /// A length: the calibrated value in (0, max].
    Positive { max: f64 },
}

/// The running state of one channel of `N` axes.
#[derive(Debug, Clone, Copy)]
struct Channel<const N: usize> {
    offset: [f64; N],
    scale: [f64; N],
    limits: Limits,
    /// Consecutive identical readings that make the channel stuck; 0 = off.
    stuck_after: u32,
    /// Consecutive stale readings that make the channel silent; 0 = off.
    silent_after: u32,
    last_valid: [f64; N],
    last_bits: [u64; N],
    repeats: [u32; N],
    /// Stale readings in a row.
    stale_run: u32,
}

impl<const N: usize> Channel<N> {
    fn new(
        offset: [f64; N],
        scale: [f64; N],
        limits: Limits,
        stuck_after: u32,
        silent_after: u32,
    ) -> Self {
        Channel {
            offset,
            scale,
            limits,
            stuck_after,
            silent_after,
            last_valid: [0.0; N],
            last_bits: [0; N],
            repeats: [0; N],
            stale_run: 0,
        }
    }

    /// Calibrate and check one reading (`stale`: the sensor delivered no
    /// new one, this is its last): the value to publish and the channel's
    /// fault flags (0 = valid).
    fn process(&mut self, raw: &[f64; N], stale: bool) -> ([f64; N], Flags) {
        let mut faults: Flags = 0;
        if stale {
            self.stale_run = self.stale_run.saturating_add(1);
            if self.silent_after > 0 && self.stale_run >= self.silent_after {
                faults |= FLAG_SILENT;
            }
        } else {
            self.stale_run = 0;
        }
        let mut cal = [0.0; N];
        for i in 0..N {
            let x = raw[i];
            let bits = x.to_bits();
            // a reading the sensor repeats as new counts; its last one,
            // held by the hardware while it delivers none, does not
            if !stale {
                if self.repeats[i] > 0 && bits == self.last_bits[i] {
                    self.repeats[i] = self.repeats[i].saturating_add(1);
                } else {
                    self.repeats[i] = 1;
                    self.last_bits[i] = bits;
                }
            }
            if self.stuck_after > 0 && self.repeats[i] >= self.stuck_after {
                faults |= FLAG_STUCK;
            }
            if !x.is_finite() {
                faults |= FLAG_NON_FINITE;
                continue;
            }
            let v = (x - self.offset[i]) * self.scale[i];
            cal[i] = v;
            let in_range = match self.limits {
                Limits::Symmetric { full_scale, max } => x.abs() < full_scale && v.abs() <= max,
                Limits::Positive { max } => v > 0.0 && v <= max,
            };
            if !in_range {
                faults |= FLAG_OUT_OF_RANGE;
            }
        }
        if faults == 0 {
            self.last_valid = cal;
            (cal, 0)
        } else {
            (self.last_valid, faults)
        }
    }
}

/// How many bit-identical readings in a row make a channel stuck, for a
/// sensor whose readings have white noise `sigma` per sample and are
/// quantised to `resolution` (same unit), at most `cap` (0: never stuck).
///
/// Two readings of a sensor held still coincide with probability about
/// p = resolution / (2 σ √π) (their difference is N(0, 2σ²), and they
/// coincide when it rounds to 0); n readings in a row with p^(n−1). The
/// count is the smallest n ≥ 3 with p^(n−1) ≤ 10⁻¹³ (a live axis called
/// stuck less than once in 300 years at 1 kHz); `cap` when p ≥ ½ (a sensor
/// quieter than its resolution legitimately repeats itself), 0 without
/// noise. Default IMUs: p ≈ 0.001, n = 6.
pub fn stuck_after(sigma: f64, resolution: f64, cap: u32) -> u32 {
    if cap == 0 || !(sigma.is_finite() && sigma > 0.0) {
        return 0;
    }
    let p = if resolution > 0.0 && resolution.is_finite() {
        resolution / (2.0 * sigma * std::f64::consts::PI.sqrt())
    } else {
        0.0
    };
    if p >= 0.5 {
        return cap;
    }
    let n = if p <= 0.0 {
        3
    } else {
        1 + (1e-13f64.ln() / p.ln()).ceil() as u32
    };
    n.clamp(3, cap.max(3)).min(cap)
}

/// The sensor stage.
#[derive(Debug, Clone)]
pub struct SensorStage {
    gyro_p: Channel<3>,
    accel_p: Channel<3>,
    gyro_o: Channel<3>,
    accel_o: Channel<3>,
    encoders: [Channel<1>; 4],
    epoch: u32,
    seq: u64,
    rejected: RejectedChannels,
}

impl SensorStage {
    /// A stage with the calibration `cfg`, validating against the effective
    /// `specs` (`specs.effective()`), publishing with `epoch`.
    pub fn new(cfg: &SensorConfig, specs: &SensorSpecs, epoch: u32) -> Result<Self, ConfigError> {
        cfg.validate()?;
        specs.validate()?;
        let s = specs.effective();
        let r = Ranges::default();
        let silent = cfg.silent_cycles;
        let stuck = |sigma: f64, resolution: f64| stuck_after(sigma, resolution, cfg.stuck_cycles);
        let dt = PERIOD_NS as f64 * 1e-9;
        // perfect sensors (`sensors.ideal`) have no bias to calibrate away:
        // the IMU offsets are for the real (or realistically simulated) ones
        let cfg = &cfg.for_specs(specs);
        let imu =
            |offset: [f64; 3], scale: [f64; 3], spec: &platform::sensors::ImuAxisSpec, max| {
                Channel::new(
                    offset,
                    scale,
                    Limits::Symmetric {
                        full_scale: spec.full_scale,
                        max,
                    },
                    stuck(spec.noise_density / dt.sqrt(), spec.resolution),
                    silent,
                )
            };
        let enc_stuck = stuck(s.encoder.noise_m, s.encoder.resolution_m);
        let enc = |i: usize| {
            Channel::new(
                [cfg.encoder_offset_m[i]],
                [1.0],
                Limits::Positive {
                    max: r.cable_len_max,
                },
                enc_stuck,
                silent,
            )
        };
        Ok(SensorStage {
            gyro_p: imu(
                cfg.gyro_p_offset,
                cfg.gyro_p_scale,
                &s.platform_gyro,
                r.gyro_max,
            ),
            accel_p: imu(
                cfg.accel_p_offset,
                cfg.accel_p_scale,
                &s.platform_accel,
                r.accel_max,
            ),
            gyro_o: imu(
                cfg.gyro_o_offset,
                cfg.gyro_o_scale,
                &s.carrier_gyro,
                r.gyro_max,
            ),
            accel_o: imu(
                cfg.accel_o_offset,
                cfg.accel_o_scale,
                &s.carrier_accel,
                r.accel_max,
            ),
            encoders: [enc(0), enc(1), enc(2), enc(3)],
            epoch,
            seq: 0,
            rejected: RejectedChannels::default(),
        })
    }

    /// Invalid channel readings since start, per kind and channel.
    pub fn rejected_channels(&self) -> &RejectedChannels {
        &self.rejected
    }

    /// The sequence number the next output will carry.
    pub fn next_seq(&self) -> u64 {
        self.seq
    }

    fn count(&mut self, ch: usize, faults: Flags) {
        let r = &mut self.rejected;
        if faults & FLAG_NON_FINITE != 0 {
            r.non_finite[ch] += 1;
        }
        if faults & FLAG_OUT_OF_RANGE != 0 {
            r.out_of_range[ch] += 1;
        }
        if faults & FLAG_STUCK != 0 {
            r.stuck[ch] += 1;
        }
        if faults & FLAG_SILENT != 0 {
            r.silent[ch] += 1;
        }
        if faults != 0 {
            r.invalid[ch] += 1;
        }
    }

    /// One cycle: raw readings → the calibrated sample. The load-cell
    /// tensions of `RawHw` are not part of the sample and are ignored.
    pub fn step(&mut self, input: &RawHw, now_ns: u64) -> SenseSample {
        let mut valid = CH_ALL;
        let mut flags: Flags = 0;
        let stale = |bit: u32| input.stale & bit != 0;
        let (gyro_p, f0) = self.gyro_p.process(&input.gyro_p, stale(CH_GYRO_P));
        let (accel_p, f1) = self.accel_p.process(&input.accel_p, stale(CH_ACCEL_P));
        let (gyro_o, f2) = self.gyro_o.process(&input.gyro_o, stale(CH_GYRO_O));
        let (accel_o, f3) = self.accel_o.process(&input.accel_o, stale(CH_ACCEL_O));
        for (ch, (bit, f)) in [
            (CH_GYRO_P, f0),
            (CH_ACCEL_P, f1),
            (CH_GYRO_O, f2),
            (CH_ACCEL_O, f3),
        ]
        .into_iter()
        .enumerate()
        {
            if f != 0 {
                valid &= !bit;
                flags |= f;
                self.count(ch, f);
            }
        }
        let mut cable_len = [0.0; 4];
        for (i, out) in cable_len.iter_mut().enumerate() {
            let ([l], f) =
                self.encoders[i].process(&[input.cable_len[i]], stale(CH_ENCODER_0 << i));
            *out = l;
            if f != 0 {
                valid &= !(CH_ENCODER_0 << i);
                flags |= f;
                self.count(4 + i, f);
            }
        }
        let header = Header::derived(&input.header, self.seq, self.epoch, now_ns, flags);
        self.seq = self.seq.wrapping_add(1);
        SenseSample {
            header,
            gyro_p,
            accel_p,
            gyro_o,
            accel_o,
            cable_len,
            valid,
            _pad: 0,
        }
    }
}

#[cfg(test)]
mod tests;
