//! The estimator stage of stillwater: `sense/sample` in, `est/state` out.
//!
//! A plain struct, [`EstimatorStage`], with a `step` that takes a
//! [`shared_types::SenseSample`] and the current time and returns an
//! [`shared_types::EstState`]: no IO, no allocation, no panic on any input,
//! never a non-finite number out (the stage pattern of
//! `docs/architecture.md`). Its process main (`process/`) receives,
//! validates, steps and publishes.
//!
//! # What it estimates, and how
//!
//! **Platform attitude θ and body rate ω_p (relative to {O}).** An extended
//! Kalman filter ([`ekf`]) with state [θ, b]: θ the Z-Y-X attitude of {P}
//! relative to {O}, b the platform gyro bias. The gyro measures the
//! *absolute* rate, so the prediction is `ω_p = g_p − b − R(θ)ᵀ g_o`,
//! `θ⁺ = θ + dt J_p(θ) ω_p`; the measurement is the attitude that forward
//! kinematics ([`platform::kinematics::forward_kinematics`], started from the
//! predicted attitude) finds from the four encoder lengths, with covariance
//! `σ_l² (AᵀA)⁻¹` (σ_l² = noise² + resolution²/12 from the encoder spec,
//! A = ∂l/∂θ). The process noise comes from the gyro data sheets (noise
//! density, quantisation, bias random walk), the initial bias covariance
//! from the data-sheet bias magnitude.
//!
//! *Why an EKF and not a complementary filter:* forward kinematics alone is
//! an absolute attitude but only as good as the encoders' quantisation and
//! its difference is far too noisy for a rate; the gyro alone drifts with
//! its bias. The EKF weighs the two by their data-sheet noise, estimates the
//! gyro bias (observable because FK measures θ absolutely), so that the
//! published rate `ω_p = g_p − b̂ − R(θ̂)ᵀ g_o` is bias-free, and it reports
//! a variance. *Why it is exact with ideal sensors:* with
//! `specs.ideal = true` the measurement covariance R is 0 and the bias
//! covariance is 0, so the gain is K = [P_θθ P_θθ⁻¹; 0] = [I; 0] — the
//! update returns θ_FK itself (exact to the FK's convergence, ≈1e-15 rad)
//! and b stays exactly 0, whence ω_p is exact too. The update solves with a
//! Cholesky factor of S = HPHᵀ + R, uses the Joseph form and symmetrises P;
//! a floor of 1e-14 rad² on the attitude block of Q keeps S positive
//! definite when R = 0.
//!
//! The filter is initialised from the first converged FK (cold start from
//! θ = 0, with four times the usual iterations), so a restarted estimator
//! starts from the present sensor data (bumpless); `FLAG_EST_INIT` is set
//! until then. The platform accelerometer is not used: FK already gives an
//! absolute attitude relative to {O}, which is what the cables control.
//!
//! **Carrier.** A second EKF ([`carrier_ekf`]) of the catamaran's attitude
//! `theta_o` and the carrier gyro's bias, predicted with the carrier gyro
//! and corrected by both accelerometers and, when there is one, the heading
//! source; `omega_o` is the carrier gyro less that bias, `alpha_o` the
//! angular acceleration of a steady-state α-β tracker ([`carrier`]),
//! `specific_force_o` the carrier accelerometer low-passed, and the two
//! accelerometers' bias difference low-passed ([`accel_difference`])
//! (`docs/model.md`, "The catamaran and the IMU biases").
//!
//! **A cycle's order.** `step` returns what the controller acts on as
//! soon as it has it: the platform filter's update, the carrier filter's
//! predicted attitude with this cycle's gyro (and its variances, computed
//! alone), the sensors found faulty so far. The carrier filter's covariance
//! propagation and its corrections by this cycle's accelerometers and
//! heading, and the verdicts of the sensors' checks, come after it
//! ([`EstimatorStage::settle`]): the process runs them between two steps,
//! at the warm-up's wake (off the chain's path), the lockstep right after
//! the step, and a step makes any still left before anything else. The
//! filters see the same operations in the same order wherever they run;
//! each correction shows in the next cycle's estimate.
//!
//! **Invalid input.** A channel is used only if its `valid` bit is set and
//! all its numbers are finite and within [`shared_types::Ranges`]. Without
//! valid encoders, or when FK does not converge or leaves the workspace,
//! there is no update that cycle (`FLAG_FK_POOR` if FK ran,
//! `FLAG_EST_PREDICT_ONLY` in either case). Without a valid platform gyro
//! the last ω_p is held (and the filter propagates θ with it, with
//! `estimator.hold_rate_sigma_rad_s` of uncertainty); without a valid
//! carrier gyro its last rate is held. If FK fails from the predicted
//! attitude it is retried from home; an innovation larger than
//! `estimator.reinit_innovation_rad` (no motion of one step explains it:
//! the filter was led astray) re-initialises the filter from FK. After `estimator.max_predict_cycles`
//! consecutive cycles without an update, or without both gyros,
//! `FLAG_DEGRADED` is set.
//!
//! **Step length.** dt = (Δ `header.cycle`) × `estimator.dt_s` (default
//! one `PERIOD_NS`), so a skipped cycle is a 2 ms step; a gap is clamped to
//! `estimator.max_gap_cycles`, and a non-increasing cycle (an upstream
//! restart) counts as one.

pub mod accel_difference;
pub mod attribution;
pub mod carrier;
pub mod carrier_ekf;
pub mod chol3;
pub mod config;
pub mod ekf;
pub mod health;
pub mod stage;

pub use config::{ConfigError, EstimatorConfig};
pub use stage::EstimatorStage;
