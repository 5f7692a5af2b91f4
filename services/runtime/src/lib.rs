//! Shared process runtime.
