//! The sensor stage.
