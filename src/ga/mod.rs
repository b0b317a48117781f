//! The generic optimiser: a parallel, bit-for-bit deterministic, resumable genetic algorithm.
//!
//! Knows nothing of mounts, dampers or files: a [`Problem`] gives genes and evaluates genomes;
//! the [`Engine`] owns population, operators, cache, history and termination; [`checkpoint`]
//! turns its state into bytes and back. Parallelism lives in [`Problem::evaluate_batch`] only.
//!
//! Every algorithm sits in its own file behind the one executor ([`engine`]): the GA
//! ([`genetic`], with its island model in [`islands`]), CMA-ES, SHADE, NSGA-II, the local phase
//! and restarts. Islands are slots of one population, so all islands' genomes are one batch
//! for [`Problem::evaluate_batch`], whatever runs it (threads, or MPI ranks in the CLI).

pub mod bound_penalty;
mod breed;
pub mod checkpoint;
pub mod cmaes;
pub mod core;
pub mod engine;
pub mod genes;
pub mod genetic;
pub mod islands;
pub mod local;
pub mod nsga2;
pub mod observer;
pub mod operators;
pub mod restarts;
pub mod samples;
pub mod settings;
pub mod shade;
pub mod state;

pub use core::{better, stream, Constraints, Evaluation, Generation, Individual, Problem, Report};
pub use engine::Engine;
pub use genes::{Gene, GeneKind, GeneSet, Scale};
pub use observer::{Control, Event, Observer, Quiet, Timing};
pub use operators::{Crossover, Mutation, Selection};
pub use settings::{Algorithm, GaConfig, GaError, Init, Polish, StallReseed, Termination};
pub use state::{AlgoState, GaResult, GaState, GenerationStats, TerminationReason};
