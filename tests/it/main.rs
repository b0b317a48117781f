//! Integration tests, one binary (links once).
#![allow(clippy::needless_range_loop, clippy::field_reassign_with_default)]

mod alloc;
mod cli;
mod eval;
mod fit;
mod ga;
mod physics;
mod tune;
