//! The physics and geometry of the cable-driven underwater camera stabilizer
//! (CDUCSP), pure and IO-free.
//!
//! Frames (as in the paper): {S} inertial, {O} catamaran, {P} platform.
//! Euler angles are Z-Y-X: θ = [α, β, γ] about X, Y, Z, and
//! `R = Rz(γ) Ry(β) Rx(α)` maps {P} to {O} (`docs/model.md` R1–2).
//!
//! Nothing here allocates after construction or panics on any input; a
//! non-finite input gives a non-finite output, which the callers validate.

pub mod catamaran;
pub mod dynamics;
pub mod geometry;
pub mod kinematics;
pub mod params;
pub mod rotation;
pub mod sensors;
pub mod waves;
pub mod workspace;

pub use nalgebra::{Matrix3, Matrix4x3, Vector3, Vector4};

/// Degrees to radians, for the human edge only.
pub fn deg(x: f64) -> f64 {
    x.to_radians()
}

/// Apply `f` to each component of a 3-vector.
pub fn map3(v: &Vector3<f64>, f: impl Fn(f64) -> f64) -> Vector3<f64> {
    Vector3::new(f(v.x), f(v.y), f(v.z))
}

/// `[f64; 3]` to `Vector3`.
pub fn v3(a: [f64; 3]) -> Vector3<f64> {
    Vector3::new(a[0], a[1], a[2])
}

/// `Vector3` to `[f64; 3]`.
pub fn a3(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}
