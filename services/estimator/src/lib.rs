//! The estimator stage.
