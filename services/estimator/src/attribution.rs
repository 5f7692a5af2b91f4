//! Which gyro jumped: the carrier filter run twice side by side.
//!
//! When the gyros disagree ([`crate::health::GyroMonitor`]) by `d` (the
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

use nalgebra::{Matrix3, Vector3};

use crate::carrier_ekf::{CarrierEkf, GATE_1, GATE_3};

/// The log-likelihood ratio that decides (e^12: odds of 160 000 to 1).
pub const DECIDE_LLR: f64 = 12.0;
/// Cycles to decide in before the jump is left unattributed.
pub const DECIDE_CYCLES: u32 = 2000;

/// The verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Not yet.
    Pending,
    /// The platform gyro jumped.
    PlatformGyro,
    /// The carrier gyro jumped.
    CarrierGyro,
    /// The readings do not tell.
    Undecided,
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
        if main_nis.is_finite() && shadow_nis.is_finite() {
            self.llr += 0.5 * (main_nis.min(gate) - shadow_nis.min(gate));
        }
    }

    /// The gates of an accelerometer and a heading update.
    pub const GATES: (f64, f64) = (GATE_3, GATE_1);

    /// The verdict so far.
    pub fn verdict(&self) -> Verdict {
        if self.llr > DECIDE_LLR {
            Verdict::CarrierGyro
        } else if self.llr < -DECIDE_LLR {
            Verdict::PlatformGyro
        } else if self.cycles >= DECIDE_CYCLES {
            Verdict::Undecided
        } else {
            Verdict::Pending
        }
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
