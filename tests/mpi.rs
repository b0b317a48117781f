//! The MPI tests, as their own small test binary: `cargo test --release --features mpi --test
//! mpi` builds the crate with MPI and this file, not the whole integration suite.
#![allow(clippy::disallowed_methods)]

#[path = "it/common.rs"]
mod common;
#[path = "it/mpi.rs"]
mod mpi;
