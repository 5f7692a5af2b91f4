//! Validation of every field of every sample: finite, in range, fresh, in
//! order. Validators never panic and never allocate.

use crate::samples::*;

/// Why a sample was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reject {
    /// A field was NaN or infinite.
    NonFinite(&'static str),
    /// A field was outside its physical range.
    OutOfRange(&'static str),
    /// The sample was older than allowed when it arrived.
    Stale,
    /// The sequence number did not increase within the same epoch.
    OutOfOrder,
    /// The sample came from an epoch that is not the current publisher's.
    ForeignEpoch,
    /// The sample's time stamps are inconsistent (stamp before origin, or in the future).
    BadStamp,
}

impl Reject {
    /// A short name for counters and logs.
    pub fn name(&self) -> &'static str {
        match self {
            Reject::NonFinite(_) => "non-finite",
            Reject::OutOfRange(_) => "out-of-range",
            Reject::Stale => "stale",
            Reject::OutOfOrder => "out-of-order",
            Reject::ForeignEpoch => "foreign-epoch",
            Reject::BadStamp => "bad-stamp",
        }
    }
    /// The field concerned, if any.
    pub fn field(&self) -> &'static str {
        match self {
            Reject::NonFinite(f) | Reject::OutOfRange(f) => f,
            _ => "header",
        }
    }
}

/// Physical ranges beyond which a value is not a measurement but a fault.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ranges {
    /// Largest plausible angular rate magnitude per axis (rad/s).
    pub gyro_max: f64,
    /// Largest plausible specific force per axis (m/s²).
    pub accel_max: f64,
    /// Cable lengths must lie in `(0, cable_len_max]` (m).
    pub cable_len_max: f64,
    /// Largest tension a winch drive can ever apply (N).
    pub tension_max: f64,
    /// Largest torque magnitude per axis a command may carry (N·m).
    pub torque_max: f64,
    /// Largest attitude magnitude per axis (rad): beyond, the Euler angles
    /// approach their singularity and the platform is outside any workspace.
    pub angle_max: f64,
}

impl Default for Ranges {
    fn default() -> Self {
        Ranges {
            gyro_max: 35.0,      // 2000 °/s, a common MEMS full scale
            accel_max: 160.0,    // 16 g
            cable_len_max: 2.0,  // the platform's cables are ~0.4 m
            tension_max: 1000.0, // well above any drive's T_max
            torque_max: 200.0,   // Σ T_max × lever arm, with margin
            angle_max: 80f64.to_radians(),
        }
    }
}

fn finite<const N: usize>(v: &[f64; N], name: &'static str) -> Result<(), Reject> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(Reject::NonFinite(name))
    }
}

fn within<const N: usize>(v: &[f64; N], max: f64, name: &'static str) -> Result<(), Reject> {
    finite(v, name)?;
    if v.iter().all(|x| x.abs() <= max) {
        Ok(())
    } else {
        Err(Reject::OutOfRange(name))
    }
}

/// Validation of the payload fields of a sample (not its header's timing,
/// which [`SeqTracker`] checks).
pub trait Validate {
    fn validate(&self, r: &Ranges) -> Result<(), Reject>;
}

impl Validate for RawHw {
    /// Raw readings are only checked for being numbers at all: the sensor
    /// stage checks each channel's range and flags it separately.
    fn validate(&self, _r: &Ranges) -> Result<(), Reject> {
        finite(&self.tension_meas, "tension_meas")
    }
}

impl Validate for Truth {
    /// The simulator's truth is only checked for being numbers (it is what
    /// the plant did, in or out of any range).
    fn validate(&self, _r: &Ranges) -> Result<(), Reject> {
        finite(&self.theta, "theta")?;
        finite(&self.omega_p, "omega_p")?;
        finite(&self.theta_cam_s, "theta_cam_s")?;
        finite(&self.theta_o, "theta_o")?;
        finite(&self.omega_o, "omega_o")?;
        finite(&self.wave_torque_p, "wave_torque_p")?;
        finite(&self.gyro_bias_p, "gyro_bias_p")?;
        finite(&self.accel_bias_p, "accel_bias_p")?;
        finite(&self.gyro_bias_o, "gyro_bias_o")?;
        finite(&self.accel_bias_o, "accel_bias_o")?;
        finite(&self.tension, "tension")
    }
}

impl Validate for crate::HeadingSample {
    fn validate(&self, _r: &Ranges) -> Result<(), Reject> {
        within(&[self.heading_rad], core::f64::consts::PI, "heading_rad")?;
        if !(self.sigma_rad.is_finite() && self.sigma_rad > 0.0 && self.sigma_rad < 1.0) {
            return Err(Reject::OutOfRange("sigma_rad"));
        }
        Ok(())
    }
}

impl Validate for SenseSample {
    fn validate(&self, r: &Ranges) -> Result<(), Reject> {
        within(&self.gyro_p, r.gyro_max, "gyro_p")?;
        within(&self.accel_p, r.accel_max, "accel_p")?;
        within(&self.gyro_o, r.gyro_max, "gyro_o")?;
        within(&self.accel_o, r.accel_max, "accel_o")?;
        within(&self.cable_len, r.cable_len_max, "cable_len")?;
        if self.cable_len.iter().any(|&l| l <= 0.0) {
            return Err(Reject::OutOfRange("cable_len"));
        }
        Ok(())
    }
}

impl Validate for EstState {
    fn validate(&self, r: &Ranges) -> Result<(), Reject> {
        within(&self.theta, r.angle_max, "theta")?;
        within(&self.omega_p, r.gyro_max, "omega_p")?;
        finite(&self.gyro_bias_p, "gyro_bias_p")?;
        finite(&self.gyro_bias_o, "gyro_bias_o")?;
        finite(&self.accel_bias_diff_p, "accel_bias_diff_p")?;
        finite(&self.theta_var, "theta_var")?;
        finite(&self.theta_o_var, "theta_o_var")?;
        within(&self.theta_o, core::f64::consts::PI, "theta_o")?;
        within(&self.omega_o, r.gyro_max, "omega_o")?;
        within(&self.alpha_o, 100.0 * r.gyro_max, "alpha_o")?;
        within(&self.specific_force_o, r.accel_max, "specific_force_o")?;
        Ok(())
    }
}

impl Validate for TorqueCmd {
    fn validate(&self, r: &Ranges) -> Result<(), Reject> {
        within(&self.torque_p, r.torque_max, "torque_p")?;
        within(&self.theta, r.angle_max, "theta")?;
        finite(&self.theta_d, "theta_d")?;
        finite(&self.omega_d, "omega_d")?;
        finite(&self.s1, "s1")?;
        finite(&self.s2, "s2")?;
        Ok(())
    }
}

impl Validate for WinchCmd {
    fn validate(&self, r: &Ranges) -> Result<(), Reject> {
        finite(&self.tension, "tension")?;
        if self
            .tension
            .iter()
            .any(|&t| !(0.0..=r.tension_max).contains(&t))
        {
            return Err(Reject::OutOfRange("tension"));
        }
        finite(&self.torque_p, "torque_p")?;
        Ok(())
    }
}

impl Validate for crate::OpCommand {
    /// Only that its numbers are numbers: what a command may ask for is the
    /// controller's to judge, with a reason (`Refusal`).
    fn validate(&self, _r: &Ranges) -> Result<(), Reject> {
        finite(&self.target, "target")?;
        finite(&[self.slew_rad_s], "slew_rad_s")
    }
}

impl Validate for crate::OpStatus {
    fn validate(&self, _r: &Ranges) -> Result<(), Reject> {
        finite(&self.target, "target")?;
        finite(&self.reference, "reference")?;
        finite(&[self.slew_rad_s], "slew_rad_s")?;
        finite(&[self.follow_tau_s, self.frame_yaw_rad], "heading")
    }
}

/// A sample's `origin_ns` may lie at most this far after the receiver's
/// `now` (one clock, CLOCK_MONOTONIC, on the platform computer: only
/// rounding between the two readings; more is a forged or corrupt stamp).
pub const FUTURE_TOLERANCE_NS: u64 = crate::PERIOD_NS;

/// A sample of another epoch is taken as the publisher's restart only if
/// its `origin_ns` is this much (ns) after the last accepted sample's: while
/// the current publisher is live, another epoch is a foreign publisher. A
/// restart takes tens of milliseconds, so a real restart always passes; the
/// origin (not the receiver's clock) is compared, so a receiver that drains
/// late (the recorder) judges a restart the same way.
pub const EPOCH_TAKEOVER_NS: u64 = 5 * crate::PERIOD_NS;

/// After this many consecutive samples of the current epoch rejected as out
/// of order, each with a larger sequence number than the one before, the
/// tracker resynchronises to them: one forged sample with a huge sequence
/// number costs the real stream this many samples, not the rest of the run.
pub const RESYNC_AFTER: u32 = 3;

/// Tracks the order and freshness of one input stream.
///
/// Within an epoch the sequence number and the cycle must both increase
/// (sequence gaps are counted as lost samples). Another epoch is the
/// publisher's restart, and becomes the current one, only once the current
/// epoch has been silent for [`EPOCH_TAKEOVER_NS`] (by `origin_ns`); before
/// that it is [`Reject::ForeignEpoch`]. A run of [`RESYNC_AFTER`] increasing
/// samples rejected as out of order resynchronises the stream (see there).
#[derive(Debug, Clone, Copy, Default)]
pub struct SeqTracker {
    epoch: Option<u32>,
    last_seq: u64,
    last_cycle: u64,
    /// The `origin_ns` of the last accepted sample.
    last_origin_ns: u64,
    /// The run of out-of-order samples: (last sequence number, length).
    behind: Option<(u64, u32)>,
    /// Samples skipped (sequence gaps) within an epoch.
    pub lost: u64,
    /// Epoch changes seen (publisher restarts).
    pub epoch_changes: u64,
    /// Resynchronisations after a run of out-of-order samples.
    pub resyncs: u64,
}

impl SeqTracker {
    /// Check `h` against the stream so far, and against `now_ns` with the
    /// allowed age `max_age_ns` (0 disables the freshness check). On
    /// success the tracker advances.
    pub fn check(&mut self, h: &Header, now_ns: u64, max_age_ns: u64) -> Result<(), Reject> {
        if h.stamp_ns < h.origin_ns || h.origin_ns > now_ns.saturating_add(FUTURE_TOLERANCE_NS) {
            return Err(Reject::BadStamp);
        }
        if max_age_ns > 0 && now_ns.saturating_sub(h.origin_ns) > max_age_ns {
            return Err(Reject::Stale);
        }
        match self.epoch {
            Some(e) if e == h.epoch => {
                // Both must advance: a copy of a real sample under a forged
                // next sequence number repeats its cycle.
                if h.seq <= self.last_seq || h.cycle <= self.last_cycle {
                    if !self.resync(h.seq) {
                        return Err(Reject::OutOfOrder);
                    }
                    self.resyncs += 1;
                } else {
                    self.lost += h.seq - self.last_seq - 1;
                }
            }
            Some(_) => {
                if h.origin_ns.saturating_sub(self.last_origin_ns) < EPOCH_TAKEOVER_NS {
                    return Err(Reject::ForeignEpoch);
                }
                self.epoch_changes += 1;
            }
            None => {}
        }
        self.epoch = Some(h.epoch);
        self.last_seq = h.seq;
        self.last_cycle = h.cycle;
        self.last_origin_ns = h.origin_ns;
        self.behind = None;
        Ok(())
    }

    /// Counts an out-of-order `seq` into the run; true once the run is long
    /// enough to resynchronise to.
    fn resync(&mut self, seq: u64) -> bool {
        let run = match self.behind {
            Some((prev, n)) if seq > prev => n + 1,
            _ => 1,
        };
        self.behind = Some((seq, run));
        run >= RESYNC_AFTER
    }

    /// The current epoch of the stream, if any sample was accepted.
    pub fn epoch(&self) -> Option<u32> {
        self.epoch
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn h(seq: u64, epoch: u32, origin: u64) -> Header {
        Header {
            seq,
            cycle: seq,
            origin_ns: origin,
            stamp_ns: origin + 10,
            epoch,
            flags: 0,
        }
    }

    #[test]
    fn seq_tracker_counts_gaps_and_rejects_repeats() {
        let mut t = SeqTracker::default();
        assert!(t.check(&h(0, 7, 100), 200, 0).is_ok());
        assert!(t.check(&h(1, 7, 100), 200, 0).is_ok());
        assert_eq!(t.check(&h(1, 7, 100), 200, 0), Err(Reject::OutOfOrder));
        assert!(t.check(&h(5, 7, 100), 200, 0).is_ok());
        assert_eq!(t.lost, 3);
        // another epoch while this one is live: a foreign publisher
        assert_eq!(t.check(&h(0, 8, 100), 200, 0), Err(Reject::ForeignEpoch));
        // a restart (the current epoch silent long enough) is accepted
        let later = 200 + EPOCH_TAKEOVER_NS;
        assert!(t.check(&h(0, 8, later), later, 0).is_ok());
        assert_eq!(t.epoch_changes, 1);
        assert_eq!(t.epoch(), Some(8));
    }

    #[test]
    fn one_forged_huge_sequence_number_costs_a_few_samples() {
        let mut t = SeqTracker::default();
        for s in 0..10 {
            assert!(t.check(&h(s, 7, 100), 200, 0).is_ok());
        }
        assert!(t.check(&h(u64::MAX - 1, 7, 100), 200, 0).is_ok());
        for s in 10..10 + u64::from(RESYNC_AFTER) - 1 {
            assert_eq!(t.check(&h(s, 7, 100), 200, 0), Err(Reject::OutOfOrder));
        }
        let s = 10 + u64::from(RESYNC_AFTER) - 1;
        assert!(t.check(&h(s, 7, 100), 200, 0).is_ok());
        assert_eq!(t.resyncs, 1);
        assert!(t.check(&h(s + 1, 7, 100), 200, 0).is_ok());
        // a copy of the last sample under the next sequence number
        let mut replay = h(s + 1, 7, 100);
        replay.seq = s + 2;
        assert_eq!(t.check(&replay, 200, 0), Err(Reject::OutOfOrder));
        // a repeated sequence number never builds a run
        for _ in 0..10 {
            assert_eq!(t.check(&h(s, 7, 100), 200, 0), Err(Reject::OutOfOrder));
        }
        assert_eq!(t.resyncs, 1);
    }

    #[test]
    fn stale_and_bad_stamps_are_rejected() {
        let mut t = SeqTracker::default();
        assert_eq!(
            t.check(&h(0, 1, 100), 10_000_000, 1_000_000),
            Err(Reject::Stale)
        );
        let mut bad = h(0, 1, 100);
        bad.stamp_ns = 50;
        assert_eq!(t.check(&bad, 200, 0), Err(Reject::BadStamp));
        // from the future, beyond rounding
        let future = h(0, 1, 200 + FUTURE_TOLERANCE_NS + 1);
        assert_eq!(t.check(&future, 200, 0), Err(Reject::BadStamp));
        assert!(t.check(&h(0, 1, 200 + FUTURE_TOLERANCE_NS), 200, 0).is_ok());
    }

    #[test]
    fn winch_command_ranges() {
        let r = Ranges::default();
        let mut c = WinchCmd {
            tension: [10.0; 4],
            ..Default::default()
        };
        assert!(c.validate(&r).is_ok());
        c.tension[2] = f64::NAN;
        assert_eq!(c.validate(&r), Err(Reject::NonFinite("tension")));
        c.tension[2] = -1.0;
        assert_eq!(c.validate(&r), Err(Reject::OutOfRange("tension")));
    }
}
