//! Platform physics.
