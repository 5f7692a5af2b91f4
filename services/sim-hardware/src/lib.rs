//! The simulated hardware stage.
