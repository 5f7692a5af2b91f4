//! Launch-file section `[controller]`: which law, its gains (Table 2 as
//! defaults, read as in `docs/model.md` R8–9), the switching term and the start
//! of the integral surfaces.

use platform::params::ParamError;
use serde::{Deserialize, Serialize};

/// The control law.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Kind {
    /// The paper's double-loop integral global fast terminal SMC (Eqs. 31–42).
    Digftsmc,
    /// The existing GFTSMC it is compared with (Eqs. 55–57).
    Gftsmc,
    /// The conventional SMC (Eqs. 58–60).
    Smc,
}

impl Kind {
    /// The launch-file spelling.
    pub fn name(&self) -> &'static str {
        match self {
            Kind::Digftsmc => "digftsmc",
            Kind::Gftsmc => "gftsmc",
            Kind::Smc => "smc",
        }
    }
    /// All three, in the paper's order.
    pub const ALL: [Kind; 3] = [Kind::Digftsmc, Kind::Gftsmc, Kind::Smc];
}

/// The switching term of the reaching laws.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Switching {
    /// sat(s/φ) with φ = `boundary_layer_scale` · H · dt (`docs/model.md` R10).
    BoundaryLayer,
    /// The literal sign(s): chatters at 1 kHz.
    Sign,
}

/// Where the integral surfaces start.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SurfaceInit {
    /// The paper's ∫₀ᵗ: the integrals start at 0 (`docs/model.md` R13).
    Paper,
    /// Start each surface at s = 0 (integral = −error): no initial kick.
    ZeroSurface,
}

/// DIGFTSMC gains (Table 2). The attitude loop works in degrees (H2 is
/// 65 °/s), the rate loop and every torque term in SI (`docs/model.md` R9).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DigftsmcGains {
    pub k1: f64,
    pub k2: f64,
    pub a1: f64,
    pub a2: f64,
    pub h1: f64,
    pub h2: f64,
    pub k3: f64,
    pub k4: f64,
    pub a3: f64,
    pub a4: f64,
    pub h3: f64,
    pub h4: f64,
}

impl Default for DigftsmcGains {
    fn default() -> Self {
        DigftsmcGains {
            k1: 1.0,
            k2: 1.0,
            a1: 1.1,
            a2: 0.9,
            h1: 1.0,
            h2: 65.0,
            k3: 1.0,
            k4: 1.0,
            a3: 1.1,
            a4: 0.9,
            h3: 0.3,
            h4: 0.9,
        }
    }
}

/// GFTSMC gains (Table 2), in radians.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GftsmcGains {
    pub k5: f64,
    pub k6: f64,
    pub a5: f64,
    pub a6: f64,
    pub h5: f64,
    pub h6: f64,
}

impl Default for GftsmcGains {
    fn default() -> Self {
        GftsmcGains {
            k5: 20.0,
            k6: 1.5,
            a5: 1.1,
            a6: 0.9,
            h5: 100.0,
            h6: 200.0,
        }
    }
}

/// SMC gains (Table 2), in radians.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SmcGains {
    pub k7: f64,
    pub h7: f64,
    pub h8: f64,
}

impl Default for SmcGains {
    fn default() -> Self {
        SmcGains {
            k7: 10.0,
            h7: 40.0,
            h8: 100.0,
        }
    }
}

/// `[controller]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    pub kind: Kind,
    pub switching: Switching,
    /// φ = scale · H · dt (dimensionless; 2 makes the discrete loop contract
    /// by one half per sample inside the layer).
    pub boundary_layer_scale: f64,
    /// Start of the integral surfaces at t = 0. A controller that starts
    /// mid-run (a restart) always starts at s = 0, bumplessly.
    pub surface_init: SurfaceInit,
    /// Largest torque magnitude per axis the controller may command (N·m).
    pub torque_limit_nm: f64,
    pub digftsmc: DigftsmcGains,
    pub gftsmc: GftsmcGains,
    pub smc: SmcGains,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        ControllerConfig {
            kind: Kind::Digftsmc,
            switching: Switching::BoundaryLayer,
            boundary_layer_scale: 2.0,
            surface_init: SurfaceInit::Paper,
            torque_limit_nm: 30.0,
            digftsmc: DigftsmcGains::default(),
            gftsmc: GftsmcGains::default(),
            smc: SmcGains::default(),
        }
    }
}

fn positive(key: &str, v: f64) -> Result<(), ParamError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(ParamError::new(
            key,
            format!("must be a finite gain > 0 (got {v})"),
        ))
    }
}

fn exponent_ge1(key: &str, v: f64) -> Result<(), ParamError> {
    if v.is_finite() && (1.0..=3.0).contains(&v) {
        Ok(())
    } else {
        Err(ParamError::new(
            key,
            format!("must be in [1, 3] (the paper requires >= 1; got {v})"),
        ))
    }
}

fn exponent_01(key: &str, v: f64) -> Result<(), ParamError> {
    if v.is_finite() && v > 0.0 && v < 1.0 {
        Ok(())
    } else {
        Err(ParamError::new(
            key,
            format!("must be in the open interval (0, 1) (got {v})"),
        ))
    }
}

impl ControllerConfig {
    /// Refuse gains that break the paper's constraints, naming the field.
    pub fn validate(&self) -> Result<(), ParamError> {
        let d = &self.digftsmc;
        for (k, v) in [
            ("k1", d.k1),
            ("k2", d.k2),
            ("h1", d.h1),
            ("h2", d.h2),
            ("k3", d.k3),
            ("k4", d.k4),
            ("h3", d.h3),
            ("h4", d.h4),
        ] {
            positive(&format!("controller.digftsmc.{k}"), v)?;
        }
        exponent_ge1("controller.digftsmc.a1", d.a1)?;
        exponent_01("controller.digftsmc.a2", d.a2)?;
        exponent_ge1("controller.digftsmc.a3", d.a3)?;
        exponent_01("controller.digftsmc.a4", d.a4)?;
        let g = &self.gftsmc;
        for (k, v) in [("k5", g.k5), ("k6", g.k6), ("h5", g.h5), ("h6", g.h6)] {
            positive(&format!("controller.gftsmc.{k}"), v)?;
        }
        exponent_ge1("controller.gftsmc.a5", g.a5)?;
        exponent_01("controller.gftsmc.a6", g.a6)?;
        let s = &self.smc;
        for (k, v) in [("k7", s.k7), ("h7", s.h7), ("h8", s.h8)] {
            positive(&format!("controller.smc.{k}"), v)?;
        }
        if !(self.boundary_layer_scale.is_finite()
            && (0.5..=100.0).contains(&self.boundary_layer_scale))
        {
            return Err(ParamError::new(
                "controller.boundary_layer_scale",
                "must be in [0.5, 100]",
            ));
        }
        if !(self.torque_limit_nm.is_finite() && (0.1..=200.0).contains(&self.torque_limit_nm)) {
            return Err(ParamError::new(
                "controller.torque_limit_nm",
                "must be in [0.1, 200] N·m",
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_constraints_are_enforced_with_the_field_named() {
        assert!(ControllerConfig::default().validate().is_ok());
        let mut c = ControllerConfig::default();
        c.digftsmc.a1 = 0.9;
        assert_eq!(c.validate().unwrap_err().key, "controller.digftsmc.a1");
        let mut c = ControllerConfig::default();
        c.digftsmc.a2 = 1.0;
        assert_eq!(c.validate().unwrap_err().key, "controller.digftsmc.a2");
        let mut c = ControllerConfig::default();
        c.gftsmc.h6 = -1.0;
        assert_eq!(c.validate().unwrap_err().key, "controller.gftsmc.h6");
        let mut c = ControllerConfig::default();
        c.smc.k7 = f64::NAN;
        assert_eq!(c.validate().unwrap_err().key, "controller.smc.k7");
        let mut c = ControllerConfig::default();
        c.gftsmc.a6 = 0.0;
        assert_eq!(c.validate().unwrap_err().key, "controller.gftsmc.a6");
    }
}
