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
//!
//! # Examples
//!
//! Simulate the rig of a config string at 10 Hz and read its metrics:
//!
//! ```
//! use mrtune::config::{ControllerConfig, RigConfig};
//! use mrtune::sim::Simulator;
//!
//! let mut rig = RigConfig::from_toml(include_str!("../configs/rig.toml"))?;
//! rig.controller = ControllerConfig::Constant { current_a: 1.0 };
//! let sim = Simulator::from(&rig);
//! let metrics = sim.run(&sim.scenario(10.0), &mut sim.workspace()).expect("stable");
//! assert!(metrics.rms[0] > 0.0 && metrics.mean_current_a > 0.9);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! Score a controller against the passive mount under a shipped objective:
//!
//! ```
//! use mrtune::config::{ControllerConfig, ForceTrackingConfig, RigConfig};
//! use mrtune::objective::{Evaluator, ObjectiveConfig};
//!
//! let objective = ObjectiveConfig::from_toml(include_str!("../objectives/thesis_rms_peak.toml"))?;
//! let ev = Evaluator::new(&RigConfig::default(), &objective)?;
//! let on = ev.score(&ControllerConfig::PassiveOn, &ForceTrackingConfig::default());
//! let off = ev.score(&ControllerConfig::PassiveOff, &ForceTrackingConfig::default());
//! // body acceleration alone rewards more damping (spec §4.5, the thesis objective's flaw)
//! assert!(on.cost < off.cost);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! Tune your own [`ga::Problem`] with the engine (any algorithm; here CMA-ES):
//!
//! ```
//! use mrtune::ga::{Algorithm, Engine, Evaluation, GaConfig, Gene, GeneSet, Problem, Quiet,
//!                  Scale, Termination};
//!
//! struct Sphere(GeneSet);
//! impl Problem for Sphere {
//!     fn genes(&self) -> &GeneSet { &self.0 }
//!     fn evaluate(&self, x: &[f64]) -> Evaluation {
//!         Evaluation::feasible(x.iter().map(|v| (v - 1.0) * (v - 1.0)).sum())
//!     }
//! }
//!
//! let genes = (0..4).map(|i| Gene::real(&format!("x{i}"), "-", -5.0, 5.0, Scale::Linear));
//! let genes = GeneSet { genes: genes.collect(), ordered: Vec::new() };
//! let problem = Sphere(genes);
//! let config = GaConfig {
//!     population: 8,
//!     algorithm: Algorithm::Cmaes(Default::default()),
//!     termination: Termination { max_evaluations: Some(3_000), ..Default::default() },
//!     ..Default::default()
//! };
//! let mut engine = Engine::new(config, problem.genes().clone(), 42, &[])?;
//! let result = engine.run(&problem, &mut Quiet, None);
//! assert!(result.best.eval.cost < 1e-10);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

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
