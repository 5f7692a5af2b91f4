//! Random waves from the Pierson-Moskowitz spectrum (Eqs. 21–23,
//! `docs/model.md` R5), and the wave torque on the end-effector.
//!
//! ζ(t) = Σ ζ_i cos(ω_i t + ε_i) with ζ_i = √(2 S(ω_i) Δω), S(ω) = A/ω⁵
//! exp(−B/ω⁴), A = 8.11·10⁻³ g², B = 3.11/h²₁/₃, N equal intervals of
//! [ω_min, ω_max] sampled at their midpoints, uniform random phases from a
//! seeded RNG, one independent realisation per axis of {P}. The torque is
//! M_e = k ζ(t) per axis (the paper never gives its "slicing method").

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::params::ParamError;

/// Launch-file section `[waves]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WaveParams {
    /// Off: no wave torque.
    pub enabled: bool,
    /// Significant wave height h₁/₃ (m).
    pub significant_height_m: f64,
    /// Number of component waves N.
    pub components: usize,
    /// Lowest frequency of the band (rad/s).
    pub omega_min_rad_s: f64,
    /// Highest frequency of the band (rad/s).
    pub omega_max_rad_s: f64,
    /// Torque per metre of elevation k (N·m/m), per axis of {P}.
    pub gain: f64,
    /// Gravity (m/s²) in the spectrum's A.
    pub gravity_mps2: f64,
}

impl Default for WaveParams {
    fn default() -> Self {
        WaveParams {
            enabled: true,
            significant_height_m: 0.25,
            components: 100,
            omega_min_rad_s: 1.6,
            omega_max_rad_s: 8.4,
            gain: 2.0,
            gravity_mps2: 9.8,
        }
    }
}

impl WaveParams {
    /// Refuse values that make no sense, naming the key.
    pub fn validate(&self) -> Result<(), ParamError> {
        if !(self.significant_height_m.is_finite()
            && (0.0..=20.0).contains(&self.significant_height_m))
        {
            return Err(ParamError::new(
                "waves.significant_height_m",
                "must be in [0, 20] m",
            ));
        }
        if !(1..=10_000).contains(&self.components) {
            return Err(ParamError::new("waves.components", "must be in [1, 10000]"));
        }
        if !(self.omega_min_rad_s.is_finite() && self.omega_min_rad_s > 0.0) {
            return Err(ParamError::new("waves.omega_min_rad_s", "must be > 0"));
        }
        if !(self.omega_max_rad_s.is_finite() && self.omega_max_rad_s > self.omega_min_rad_s) {
            return Err(ParamError::new(
                "waves.omega_max_rad_s",
                "must be > omega_min_rad_s",
            ));
        }
        if !(self.gain.is_finite() && self.gain >= 0.0) {
            return Err(ParamError::new(
                "waves.gain",
                "must be >= 0 (N·m per metre)",
            ));
        }
        Ok(())
    }

    /// The P-M spectral density S(ω) (m²·s).
    pub fn spectrum(&self, w: f64) -> f64 {
        let a = 8.11e-3 * self.gravity_mps2 * self.gravity_mps2;
        let h = self.significant_height_m;
        if h <= 0.0 {
            return 0.0;
        }
        let b = 3.11 / (h * h);
        a / w.powi(5) * (-b / w.powi(4)).exp()
    }
}

/// A seeded realisation of the wave torque.
#[derive(Debug, Clone, PartialEq)]
pub struct Waves {
    omega: Vec<f64>,
    /// k ζ_i: torque amplitude of each component (N·m).
    amp: Vec<f64>,
    /// Phases ε per axis.
    phase: [Vec<f64>; 3],
    enabled: bool,
}

impl Waves {
    /// A realisation for `p` from `seed` (the same seed gives the same waves).
    pub fn new(p: &WaveParams, seed: u64) -> Self {
        let n = p.components.max(1);
        let dw = (p.omega_max_rad_s - p.omega_min_rad_s) / n as f64;
        let omega: Vec<f64> = (0..n)
            .map(|i| p.omega_min_rad_s + (i as f64 + 0.5) * dw)
            .collect();
        let amp = omega
            .iter()
            .map(|&w| p.gain * (2.0 * p.spectrum(w) * dw).sqrt())
            .collect();
        // A stream of its own, so that other consumers of the seed do not
        // shift the waves.
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5741_5645_535f_504d);
        let tau = core::f64::consts::TAU;
        let phase = core::array::from_fn(|_| (0..n).map(|_| rng.random::<f64>() * tau).collect());
        Waves {
            omega,
            amp,
            phase,
            enabled: p.enabled,
        }
    }

    /// M_e at `t` and its time derivative, in {P} (N·m, N·m/s).
    pub fn torque(&self, t: f64) -> (Vector3<f64>, Vector3<f64>) {
        let mut m = Vector3::zeros();
        let mut md = Vector3::zeros();
        if !self.enabled {
            return (m, md);
        }
        for axis in 0..3 {
            let (mut v, mut d) = (0.0, 0.0);
            for i in 0..self.omega.len() {
                let (s, c) = (self.omega[i] * t + self.phase[axis][i]).sin_cos();
                v += self.amp[i] * c;
                d -= self.amp[i] * self.omega[i] * s;
            }
            m[axis] = v;
            md[axis] = d;
        }
        (m, md)
    }

    /// Largest possible |M_e| per axis (the sum of the amplitudes): the bound
    /// that the DIGFTSMC robustness condition H4 > |M_e| is checked against.
    pub fn bound(&self) -> f64 {
        if self.enabled {
            self.amp.iter().sum()
        } else {
            0.0
        }
    }
}

/// Cubic Hermite interpolation of a signal known with its derivative at the
/// two ends of an interval of length `h`, at fraction `s` in [0, 1]. Used to
/// evaluate the wave torque inside a control period: its highest component
/// (8.4 rad/s) makes the error at 1 ms of order (ωh)⁴ ≈ 10⁻¹¹ relative.
pub fn hermite(
    y0: &Vector3<f64>,
    d0: &Vector3<f64>,
    y1: &Vector3<f64>,
    d1: &Vector3<f64>,
    h: f64,
    s: f64,
) -> Vector3<f64> {
    let s2 = s * s;
    let s3 = s2 * s;
    let h00 = 2.0 * s3 - 3.0 * s2 + 1.0;
    let h10 = s3 - 2.0 * s2 + s;
    let h01 = -2.0 * s3 + 3.0 * s2;
    let h11 = s3 - s2;
    y0 * h00 + d0 * (h10 * h) + y1 * h01 + d1 * (h11 * h)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn spectrum_peak_and_variance() {
        let p = WaveParams::default();
        // peak at ω⁴ = 4B/5
        let b = 3.11 / (0.25f64 * 0.25);
        let wp = (0.8 * b).powf(0.25);
        assert!((wp - 2.51).abs() < 0.01);
        assert!(p.spectrum(wp) > p.spectrum(wp * 1.05) && p.spectrum(wp) > p.spectrum(wp * 0.95));
        // variance of ζ over the band ≈ ∫S dω ≈ 99 % of h²/16
        let w = Waves::new(
            &WaveParams {
                gain: 1.0,
                ..p.clone()
            },
            1,
        );
        let var: f64 = w.amp.iter().map(|a| a * a / 2.0).sum();
        let total = 0.25f64 * 0.25 / 16.0;
        assert!((var / total - 0.99).abs() < 0.02, "ratio {}", var / total);
    }

    #[test]
    fn seeded_and_derivative_consistent() {
        let p = WaveParams::default();
        let a = Waves::new(&p, 42);
        let b = Waves::new(&p, 42);
        let c = Waves::new(&p, 43);
        assert_eq!(a.torque(3.3), b.torque(3.3));
        assert_ne!(a.torque(3.3), c.torque(3.3));
        let h = 1e-6;
        let fd = (a.torque(2.0 + h).0 - a.torque(2.0 - h).0) / (2.0 * h);
        assert_relative_eq!(fd, a.torque(2.0).1, epsilon = 1e-6);
        // peaks of a few tenths of a N·m, bounded by the sum of amplitudes
        let peak = (0..15_000)
            .map(|k| a.torque(k as f64 * 1e-3).0.amax())
            .fold(0.0, f64::max);
        assert!(
            peak > 0.1 && peak < a.bound(),
            "peak {peak}, bound {}",
            a.bound()
        );
    }

    #[test]
    fn hermite_is_accurate_within_a_period() {
        let a = Waves::new(&WaveParams::default(), 7);
        let (t0, h) = (1.234, 1e-3);
        let (y0, d0) = a.torque(t0);
        let (y1, d1) = a.torque(t0 + h);
        for k in 0..=10 {
            let s = k as f64 / 10.0;
            let exact = a.torque(t0 + s * h).0;
            assert_relative_eq!(hermite(&y0, &d0, &y1, &d1, h, s), exact, epsilon = 1e-11);
        }
    }
}
