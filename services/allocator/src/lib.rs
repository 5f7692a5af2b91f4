//! The allocator stage.
