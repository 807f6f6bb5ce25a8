//! Shared helpers for the examples live in the example files themselves.
