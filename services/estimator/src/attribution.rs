//! Which of a pair of sensors jumped: the carrier filter run under each
//! hypothesis side by side.
//!
//! Gyros ([`Attribution`]):
//! When the gyros disagree ([`crate::health::PairMonitor`]) by `d` (the
//! platform's rate error `e_p − Rᵀ e_o`, in {P}), either the platform gyro
//! is off by `d` or the carrier gyro by `e_o = −R d`. The carrier filter
//! goes on as it is (the first hypothesis: its gyro is sound) and a copy
//! of it runs with its gyro's bias shifted by `e_o` (the second). Both fuse
//! the same accelerometer and heading readings; the one whose innovations
//! are the smaller is right. The log-likelihood ratio of the two is half
//! the sum of the differences of their normalised innovations squared; a
//! verdict is given when it passes ±[`DECIDE_LLR`], or "undecided" after
//! [`DECIDE_CYCLES`] (a jump about the vertical moves no tilt: without a
//! heading source nothing tells the two apart).
//!
//! Accelerometers ([`AccelAttribution`]): when the platform accelerometer
//! minus the carrier's (rotated, lever arms removed) steps by `d` (in
//! {P}), either the platform's is off by `d` or the carrier's by `−R d`.
//! Two copies of the carrier filter fuse the readings, each with one of
//! them corrected; both then agree with each other, but only the right
//! one with the tilt the gyros carried on from before the jump. The
//! carrier filter itself is the third hypothesis, that neither jumped (a
//! transient of the lever arms' accelerations, after a jump of the
//! carrier gyro, moves the difference for a while too): a verdict needs
//! its hypothesis to beat both others.

use nalgebra::{Matrix3, Vector3};

use crate::carrier_ekf::{CarrierEkf, GATE_1, GATE_3};

/// The log-likelihood ratio that decides (e^12: odds of 160 000 to 1).
pub const DECIDE_LLR: f64 = 12.0;
/// Cycles to decide in before the jump is left unattributed.
pub const DECIDE_CYCLES: u32 = 2000;
/// Cycles an accelerometers' disagreement must last before it is
/// attributed (a transient of the lever arms' accelerations passes).
pub const ACCEL_MIN_CYCLES: u32 = 100;

/// The verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Not yet.
    Pending,
    /// The platform's sensor of the pair jumped.
    Platform,
    /// The carrier's sensor of the pair jumped.
    Carrier,
    /// The readings do not tell.
    Undecided,
}

/// The verdict of a log-likelihood ratio `llr` (> 0: the carrier's
/// sensor jumped) after `cycles`.
fn verdict(llr: f64, cycles: u32) -> Verdict {
    if llr > DECIDE_LLR {
        Verdict::Carrier
    } else if llr < -DECIDE_LLR {
        Verdict::Platform
    } else if cycles >= DECIDE_CYCLES {
        Verdict::Undecided
    } else {
        Verdict::Pending
    }
}

/// Half the difference of two normalised innovations squared, each capped
/// at `gate` (one wild reading weighs no more than an outlier).
fn weigh(a: f64, b: f64, gate: f64) -> f64 {
    if a.is_finite() && b.is_finite() {
        0.5 * (a.min(gate) - b.min(gate))
    } else {
        0.0
    }
}

/// The second hypothesis's carrier filter and the evidence so far.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Attribution {
    /// The carrier filter if its gyro jumped.
    pub shadow: CarrierEkf,
    /// The carrier filter's bias at the onset.
    bias0: Vector3<f64>,
    /// The shadow's bias-corrected rate of the last cycle.
    prev_rate: Option<Vector3<f64>>,
    llr: f64,
    cycles: u32,
}

impl Attribution {
    /// Start from the carrier filter `main` at the onset.
    pub fn start(main: &CarrierEkf) -> Self {
        Attribution {
            shadow: *main,
            bias0: main.gyro_bias(),
            prev_rate: None,
            llr: 0.0,
            cycles: 0,
        }
    }

    /// One cycle: the shadow's bias follows the present disagreement `d`
    /// (in {P}, through `r`: {P} → {O}), then it predicts with the carrier
    /// gyro's reading `reading` over `dt`. Returns the shadow's
    /// bias-corrected carrier rate.
    pub fn predict(
        &mut self,
        d: &Vector3<f64>,
        r: &Matrix3<f64>,
        reading: &Vector3<f64>,
        dt: f64,
    ) -> Vector3<f64> {
        let e_o = -(r * d);
        self.shadow.set_gyro_bias(&(self.bias0 + e_o));
        let w = self.shadow.rate(reading);
        let w0 = self.prev_rate.unwrap_or(w);
        self.shadow.predict(&w0, &w, dt, false);
        self.prev_rate = Some(w);
        self.cycles = self.cycles.saturating_add(1);
        w
    }

    /// The evidence of one update of both filters with the same reading:
    /// their normalised innovations squared (each capped at the gate `gate`:
    /// one wild reading weighs no more than an outlier).
    pub fn evidence(&mut self, main_nis: f64, shadow_nis: f64, gate: f64) {
        self.llr += weigh(main_nis, shadow_nis, gate);
    }

    /// The gates of an accelerometer and a heading update.
    pub const GATES: (f64, f64) = (GATE_3, GATE_1);

    /// The verdict so far.
    pub fn verdict(&self) -> Verdict {
        verdict(self.llr, self.cycles)
    }

    /// The shadow's bias-corrected carrier rate of this cycle.
    pub fn rate(&self) -> Vector3<f64> {
        self.prev_rate.unwrap_or_else(Vector3::zeros)
    }

    /// The log-likelihood ratio so far (> 0: the carrier gyro jumped).
    pub fn llr(&self) -> f64 {
        self.llr
    }
}

/// The two hypotheses of an accelerometer jump: `hyp[0]` the platform's
/// accelerometer jumped, `hyp[1]` the carrier's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AccelAttribution {
    pub hyp: [CarrierEkf; 2],
    /// The present step of the difference (in {P}, m/s²).
    d: Vector3<f64>,
    /// The log-likelihood ratios of the carrier's against the platform's
    /// jump, and of each against neither.
    llr: f64,
    llr_p: f64,
    llr_o: f64,
    cycles: u32,
}

impl AccelAttribution {
    /// Start from the carrier filter `main` at the onset.
    pub fn start(main: &CarrierEkf) -> Self {
        AccelAttribution {
            hyp: [*main; 2],
            d: Vector3::zeros(),
            llr: 0.0,
            llr_p: 0.0,
            llr_o: 0.0,
            cycles: 0,
        }
    }

    /// One cycle: both copies predict over `dt` with the rates `w0`, `w1`
    /// (bias-corrected; `held` while the gyro is out), and the step of the
    /// difference is now `d`.
    pub fn predict(
        &mut self,
        w0: &Vector3<f64>,
        w1: &Vector3<f64>,
        dt: f64,
        held: bool,
        d: &Vector3<f64>,
    ) {
        for h in self.hyp.iter_mut() {
            h.predict(w0, w1, dt, held);
        }
        self.d = *d;
        self.cycles = self.cycles.saturating_add(1);
    }

    /// The readings corrected under hypothesis `i`: (platform, carrier),
    /// with `r` ({P} → {O}).
    pub fn corrected(
        &self,
        i: usize,
        f_p: &Vector3<f64>,
        f_o: &Vector3<f64>,
        r: &Matrix3<f64>,
    ) -> (Vector3<f64>, Vector3<f64>) {
        if i == 0 {
            (f_p - self.d, *f_o)
        } else {
            (*f_p, f_o + r * self.d)
        }
    }

    /// The evidence of one update of both copies and of the carrier filter
    /// itself (`main_nis`) with the same reading: their normalised
    /// innovations squared.
    pub fn evidence(&mut self, main_nis: f64, gate: f64) {
        let (p, o) = (self.hyp[0].nis(), self.hyp[1].nis());
        self.llr += weigh(p, o, gate);
        self.llr_p += weigh(main_nis, p, gate);
        self.llr_o += weigh(main_nis, o, gate);
    }

    /// The verdict so far, for a disagreement that `persists` (the
    /// difference is still beyond its gate).
    pub fn verdict(&self, persists: bool) -> Verdict {
        let ready = persists && self.cycles >= ACCEL_MIN_CYCLES;
        match verdict(self.llr, self.cycles) {
            Verdict::Platform if ready && self.llr_p > DECIDE_LLR => Verdict::Platform,
            Verdict::Carrier if ready && self.llr_o > DECIDE_LLR => Verdict::Carrier,
            _ if self.cycles >= DECIDE_CYCLES => Verdict::Undecided,
            _ => Verdict::Pending,
        }
    }
}
