//! The allocator stage: the desired torque on the end-effector → four cable
//! tensions inside `[T_min, T_max]`.
//!
//! The cable torque about P in {O} is `Jᵀ T` (`docs/model.md` R3), so the
//! controller's torque in {P} is first rotated into {O}: `τ_o = R τ_p`.
//!
//! Two methods ([`Method`]):
//! - `eq52`: the paper's Eq. 52, `T₅₂ = T_s + J (JᵀJ)⁻¹ (τ_o − Jᵀ T_s)` with
//!   `T_s = (T_min + T_max)/2`, clipped to the bounds (the paper claims the
//!   bounds hold; they do not always, `docs/model.md` R14).
//! - `null-space` (default, `docs/model.md` R14): the redundancy is one, so every
//!   exact solution is `T = T₅₂ + λ n` with `n` the unit null vector of Jᵀ.
//!   The feasible λ form an exact interval; the λ nearest 0 in it is used
//!   (λ = 0, i.e. Eq. 52, whenever Eq. 52 is feasible). When the interval is
//!   empty, the λ minimising the largest bound violation is used, the
//!   tensions are clipped, the output is flagged `FLAG_TENSION_SATURATED` and
//!   the event is counted.
//!
//! Inputs that fail validation, carry a fatal flag or a non-finite number
//! are never computed from: the stage holds its last good command (or the
//! pre-tension `T_s` if there was none) and sets `FLAG_DEGRADED`, on which
//! the winch drives brake.

use nalgebra::{Matrix3, Matrix4x3, Vector3, Vector4};
use platform::geometry::{null_vector, Geometry};
use platform::params::{ParamError, PlatformParams};
use platform::rotation::rotation;
use platform::workspace::{eq52, shortfall, LambdaIntervals};
use platform::{a3, v3};
use serde::{Deserialize, Serialize};
use shared_types::{
    Flags, Ranges, TorqueCmd, Validate, WinchCmd, FLAGS_FATAL, FLAG_DEGRADED,
    FLAG_TENSION_SATURATED,
};
use thiserror::Error;

pub use platform::workspace::NULL_EPS;

/// The tension distribution method. Launch-file key `allocator.method`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Eq. 52 plus the null-space correction nearest Eq. 52 (`docs/model.md` R14).
    #[default]
    NullSpace,
    /// The paper's Eq. 52, clipped to the bounds.
    Eq52,
}

/// Launch-file section `[allocator]`. The tension bounds come from
/// `[platform]` (`tension_min_n`, `tension_max_n`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AllocatorConfig {
    /// `"null-space"` (default) or `"eq52"`.
    pub method: Method,
}

impl AllocatorConfig {
    /// Refuse values that make no sense, naming the key. (Every `method`
    /// serde accepts is valid; the check is here for uniformity.)
    pub fn validate(&self) -> Result<(), ParamError> {
        Ok(())
    }
}

/// Why an allocator could not be built.
#[derive(Debug, Error, PartialEq)]
pub enum ConfigError {
    /// A parameter makes no sense (the key is named).
    #[error("allocator configuration: {0}")]
    Param(#[from] ParamError),
}

/// The result of one tension distribution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Allocation {
    /// The four tensions (N), always finite and within `[T_min, T_max]`.
    pub tension: Vector4<f64>,
    /// The null-space coefficient λ (N) added to Eq. 52 (0 for `eq52`).
    pub lambda: f64,
    /// The demand could not be met within the bounds: the tensions were
    /// clipped (or the Jacobian was singular or not finite, in which case
    /// `tension` is `T_s`).
    pub saturated: bool,
}

/// The allocator stage.
#[derive(Debug, Clone)]
pub struct AllocatorStage {
    method: Method,
    geometry: Geometry,
    t_min: f64,
    t_max: f64,
    ranges: Ranges,
    epoch: u32,
    seq: u64,
    /// The last command computed from a good input: (tension, torque_p, λ).
    last_good: Option<([f64; 4], [f64; 3], f64)>,
    /// The torque the pre-tension produces at home, in {P}.
    torque_ts_home_p: [f64; 3],
    saturated: u64,
    rejected: u64,
}

impl AllocatorStage {
    /// A stage with `cfg`, the tension bounds and geometry of `params`, and
    /// the publisher epoch `epoch`.
    pub fn new(
        cfg: &AllocatorConfig,
        params: &PlatformParams,
        epoch: u32,
    ) -> Result<Self, ConfigError> {
        cfg.validate()?;
        params.validate()?;
        let geometry = Geometry::new(params);
        // The geometry must be force-closed at home (all cables can be
        // tightened together), or no tension distribution exists.
        let cables = geometry.cables(&Matrix3::identity());
        let j = cables.jacobian();
        let n = null_vector(&j);
        if !(j.iter().all(|x| x.is_finite()) && n.iter().all(|&x| x > 0.0)) {
            return Err(ParamError::new(
                "platform.platform_anchors_p_m",
                "the cables are not force-closed at home (the null vector of Jᵀ \
                 must have all components > 0)",
            )
            .into());
        }
        let mut stage = AllocatorStage {
            method: cfg.method,
            geometry,
            t_min: params.tension_min_n,
            t_max: params.tension_max_n,
            ranges: Ranges::default(),
            epoch,
            seq: 0,
            last_good: None,
            torque_ts_home_p: [0.0; 3],
            saturated: 0,
            rejected: 0,
        };
        let tau = j.transpose() * stage.t_s();
        stage.torque_ts_home_p = if tau.iter().all(|x| x.is_finite()) {
            a3(&tau)
        } else {
            [0.0; 3]
        };
        Ok(stage)
    }

    /// The method in use.
    pub fn method(&self) -> Method {
        self.method
    }

    /// The pre-tension `T_s = (T_min + T_max)/2` on every cable.
    pub fn t_s(&self) -> Vector4<f64> {
        Vector4::repeat(0.5 * (self.t_min + self.t_max))
    }

    /// Outputs flagged `FLAG_TENSION_SATURATED` since start.
    pub fn saturated_count(&self) -> u64 {
        self.saturated
    }

    /// Inputs rejected (invalid, non-finite or fatally flagged) since start.
    pub fn rejected_count(&self) -> u64 {
        self.rejected
    }

    /// The sequence number the next output will carry.
    pub fn next_seq(&self) -> u64 {
        self.seq
    }

    /// Clip one tension to the bounds; a NaN becomes `T_s`.
    fn clip(&self, t: f64) -> f64 {
        if t.is_nan() {
            0.5 * (self.t_min + self.t_max)
        } else {
            t.clamp(self.t_min, self.t_max)
        }
    }

    fn clip4(&self, t: &Vector4<f64>) -> Vector4<f64> {
        t.map(|x| self.clip(x))
    }

    /// Eq. 52: `T_s + J (JᵀJ)⁻¹ (τ_o − Jᵀ T_s)`. `None` if `JᵀJ` is singular
    /// or anything is not finite.
    pub fn eq52(&self, j: &Matrix4x3<f64>, tau_o: &Vector3<f64>) -> Option<Vector4<f64>> {
        eq52(j, tau_o, 0.5 * (self.t_min + self.t_max))
    }

    /// Distribute the torque `tau_o` (in {O}, the frame of `j`, the 4×3
    /// Jacobian of Eq. 15) over the four cables with the configured method.
    /// Pure; never panics; the tensions are always finite and within bounds.
    pub fn allocate(&self, j: &Matrix4x3<f64>, tau_o: &Vector3<f64>) -> Allocation {
        let fallback = Allocation {
            tension: self.t_s(),
            lambda: 0.0,
            saturated: true,
        };
        let Some(t52) = self.eq52(j, tau_o) else {
            return fallback;
        };
        match self.method {
            Method::Eq52 => {
                let t = self.clip4(&t52);
                Allocation {
                    tension: t,
                    lambda: 0.0,
                    saturated: t != t52,
                }
            }
            Method::NullSpace => {
                let n = null_vector(j);
                let (lambda, feasible) = self.choose_lambda(&t52, &n);
                let lambda = if lambda.is_finite() { lambda } else { 0.0 };
                let raw = t52 + n * lambda;
                let t = self.clip4(&raw);
                // In the feasible case the clip only removes rounding at an
                // active bound; it is never a saturation.
                Allocation {
                    tension: t,
                    lambda,
                    saturated: !feasible,
                }
            }
        }
    }

    /// The λ of the null-space method, and whether `T₅₂ + λ n` is feasible.
    ///
    /// Cable i with `|n_i| > NULL_EPS` allows λ in `[a_i, b_i]`; allowing a
    /// violation `s` (N) widens that to `[a_i − s/|n_i|, b_i + s/|n_i|]`.
    /// The smallest `s` for which the intervals meet is, exactly,
    /// `max(0, c, max_{i,j} (a_i − b_j)/(1/|n_i| + 1/|n_j|))`, with `c` the
    /// violation of the cables λ cannot move.
    fn choose_lambda(&self, t52: &Vector4<f64>, n: &Vector4<f64>) -> (f64, bool) {
        let iv = LambdaIntervals::new(t52, n, self.t_min, self.t_max);
        if let Some((lo, hi)) = iv.feasible() {
            return (nearest_zero(lo, hi), true);
        }
        // Infeasible: the λ minimising the largest violation.
        let s = shortfall(&iv);
        let mut lo = f64::NEG_INFINITY;
        let mut hi = f64::INFINITY;
        for i in 0..4 {
            if iv.w[i] > 0.0 {
                lo = lo.max(iv.lo[i] - s * iv.w[i]);
                hi = hi.min(iv.hi[i] + s * iv.w[i]);
            }
        }
        let lambda = if lo <= hi {
            nearest_zero(lo, hi)
        } else {
            // the interval is a single point, lost to rounding
            0.5 * (lo + hi)
        };
        (lambda, false)
    }

    /// One cycle: the torque command → the winch command.
    pub fn step(&mut self, input: &TorqueCmd, now_ns: u64) -> WinchCmd {
        let mut own: Flags = 0;
        let good = input.header.flags & FLAGS_FATAL == 0 && input.validate(&self.ranges).is_ok();
        let mut computed = None;
        if good {
            let theta = v3(input.theta);
            let r = rotation(&theta);
            let j = self.geometry.cables(&r).jacobian();
            let tau_o = r * v3(input.torque_p);
            if j.iter().all(|x| x.is_finite()) && tau_o.iter().all(|x| x.is_finite()) {
                let alloc = self.allocate(&j, &tau_o);
                let torque_p = r.transpose() * (j.transpose() * alloc.tension);
                if torque_p.iter().all(|x| x.is_finite()) {
                    if alloc.saturated {
                        own |= FLAG_TENSION_SATURATED;
                        self.saturated += 1;
                    }
                    let cmd = (alloc.tension.into(), a3(&torque_p), alloc.lambda);
                    self.last_good = Some(cmd);
                    computed = Some(cmd);
                }
            }
        }
        let (tension, torque_p, lambda) = match computed {
            Some(c) => c,
            None => {
                self.rejected += 1;
                own |= FLAG_DEGRADED;
                self.last_good
                    .unwrap_or((self.t_s().into(), self.torque_ts_home_p, 0.0))
            }
        };
        let header =
            shared_types::Header::derived(&input.header, self.seq, self.epoch, now_ns, own);
        self.seq = self.seq.wrapping_add(1);
        WinchCmd {
            header,
            tension,
            torque_p,
            lambda,
        }
    }
}

/// The point of `[lo, hi]` (lo ≤ hi) nearest 0.
fn nearest_zero(lo: f64, hi: f64) -> f64 {
    if lo > 0.0 {
        lo
    } else if hi < 0.0 {
        hi
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests;
