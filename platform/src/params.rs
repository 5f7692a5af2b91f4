//! The platform's physical parameters (Table 1 of the paper, in SI), as a
//! typed, serde-deserialised set whose defaults are the paper's.

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// A parameter that makes no physical sense.
#[derive(Debug, Error, PartialEq)]
#[error("{key}: {message}")]
pub struct ParamError {
    /// The launch-file key, dotted.
    pub key: String,
    /// What is wrong and what is allowed.
    pub message: String,
}

impl ParamError {
    /// An error for `key`.
    pub fn new(key: impl Into<String>, message: impl Into<String>) -> Self {
        ParamError {
            key: key.into(),
            message: message.into(),
        }
    }
}

/// Table 1 of the paper, in SI units. Launch-file section `[platform]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlatformParams {
    /// Mass of the end-effector m (kg).
    pub mass_kg: f64,
    /// Centre of mass relative to the joint centre, ᵖr, in {P} (m).
    pub com_p_m: [f64; 3],
    /// Joint centre P relative to O, ᵒp, in {O} (m).
    pub joint_o_m: [f64; 3],
    /// Base anchors ᵒb_i, in {O} (m).
    pub base_anchors_o_m: [[f64; 3]; 4],
    /// Platform anchors ᵖa_i, in {P} (m).
    pub platform_anchors_p_m: [[f64; 3]; 4],
    /// Principal moments of inertia about P, diag(I_p), in {P} (kg·m²).
    pub inertia_p_kgm2: [f64; 3],
    /// Magnitude of gravity (m/s²); the paper uses 9.8.
    pub gravity_mps2: f64,
    /// Minimum cable tension, the pre-tension T_min (N).
    pub tension_min_n: f64,
    /// Maximum allowable cable tension T_max (N).
    pub tension_max_n: f64,
}

impl Default for PlatformParams {
    fn default() -> Self {
        PlatformParams {
            mass_kg: 5.0,
            com_p_m: [0.0, 0.0, 0.03],
            joint_o_m: [0.0, 0.0, 0.3],
            base_anchors_o_m: [
                [0.3, 0.2, 0.0],
                [-0.3, 0.2, 0.0],
                [-0.3, -0.2, 0.0],
                [0.3, -0.2, 0.0],
            ],
            platform_anchors_p_m: [
                [0.05, 0.15, 0.025],
                [-0.05, 0.15, 0.025],
                [-0.05, -0.15, 0.025],
                [0.05, -0.15, 0.025],
            ],
            inertia_p_kgm2: [0.0377, 0.0043, 0.0417],
            gravity_mps2: 9.8,
            tension_min_n: 10.0,
            tension_max_n: 200.0,
        }
    }
}

fn finite_all(key: &str, v: &[f64]) -> Result<(), ParamError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(ParamError::new(key, "must be finite numbers"))
    }
}

impl PlatformParams {
    /// Refuse parameters that make no physical sense, naming the key.
    pub fn validate(&self) -> Result<(), ParamError> {
        if !(self.mass_kg.is_finite() && self.mass_kg > 0.0) {
            return Err(ParamError::new("platform.mass_kg", "must be > 0"));
        }
        finite_all("platform.com_p_m", &self.com_p_m)?;
        finite_all("platform.joint_o_m", &self.joint_o_m)?;
        for b in &self.base_anchors_o_m {
            finite_all("platform.base_anchors_o_m", b)?;
        }
        for a in &self.platform_anchors_p_m {
            finite_all("platform.platform_anchors_p_m", a)?;
        }
        if self
            .inertia_p_kgm2
            .iter()
            .any(|&i| !(i.is_finite() && i > 0.0))
        {
            return Err(ParamError::new(
                "platform.inertia_p_kgm2",
                "every moment must be > 0",
            ));
        }
        let [a, b, c] = self.inertia_p_kgm2;
        if a + b < c || a + c < b || b + c < a {
            return Err(ParamError::new(
                "platform.inertia_p_kgm2",
                "violates the triangle inequality of principal moments",
            ));
        }
        if !(self.gravity_mps2.is_finite() && self.gravity_mps2 >= 0.0) {
            return Err(ParamError::new("platform.gravity_mps2", "must be >= 0"));
        }
        if !(self.tension_min_n.is_finite() && self.tension_min_n >= 0.0) {
            return Err(ParamError::new("platform.tension_min_n", "must be >= 0"));
        }
        if !(self.tension_max_n.is_finite() && self.tension_max_n > self.tension_min_n) {
            return Err(ParamError::new(
                "platform.tension_max_n",
                format!("must be > tension_min_n ({})", self.tension_min_n),
            ));
        }
        Ok(())
    }
}
