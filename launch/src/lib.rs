//! The stillwater command library.
