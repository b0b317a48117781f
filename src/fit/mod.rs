//! Damper characterisation and model fitting: the virtual crank-slider test rig, the test-data
//! CSV format with validation, and least-squares and GA fits of the damper models.
//!
//! Reads and writes text, never files: the CLI does the I/O.

pub mod data;
pub mod models;
pub mod plan;
pub mod predict;
pub mod rig;
pub mod spencer;
