//! # mrtune
//!
//! Simulator and parallel genetic-algorithm tuner for the controllers of a semi-active
//! magnetorheological (MR) damper engine-mounting system (after M. Z. Sariman's UTeM MSc thesis).
//!
//! ```text
//!  config (TOML) ──► model (plant, damper, excitation) ─┐
//!                    control (PID, fuzzy PID, force PI) ─┼─► sim (RK4 loop, metrics) ──► Metrics
//!                                                        │
//!  objective (decode genes → rig, score vs passive) ◄────┘
//!        ▲  Problem trait
//!  ga (population, operators, checkpoints; parallel evaluation in one place)
//! ```
//!
//! Terminology: *scenario* = one excitation frequency; *passive* = no MR force (the baseline of
//! every reduction); *gain set* = named controller parameters with the metrics they gave.
//!
//! Determinism contract: for the same version, configuration and seed, every result is
//! bit-identical at any thread count, and a resumed run ends where an uninterrupted one does.
//! The physics layers (`model`, `control`, `sim`) hold no randomness and no threads.

// One audited exception: `sim` calls its AVX2 copy of the step loop after detecting the CPU
// features at run time (see `Simulator::run_traced`). Nothing else may use `unsafe`.
#![deny(unsafe_code)]
// Index loops over small fixed arrays mirror the equations (row r, damper d) and keep the hot
// loops in the shape the vectoriser wants.
#![allow(clippy::needless_range_loop)]
// Model and controller enums are held by value in the hot loop on purpose: boxing the large
// variants would add an indirection per stage.
#![allow(clippy::large_enum_variant)]

pub mod config;
pub mod control;
pub mod fit;
pub mod ga;
pub mod model;
pub mod objective;
pub mod sim;
