//! Integration tests, one binary (links once).
#![allow(clippy::needless_range_loop, clippy::field_reassign_with_default)]
// References (closed forms, test signals) may use std's math; mrtune itself uses libm.
#![allow(clippy::disallowed_methods)]

mod alloc;
mod batch;
mod c_lanes;
mod car;
mod cli;
mod clients;
mod common;
mod eval;
mod export;
mod fit;
mod fuzz;
mod ga;
mod ga_local;
mod hardening;
mod islands;
mod isolation;
mod layers;
mod observers;
mod pareto;
mod physics;
mod sd1000;
mod tune;
mod validation;
