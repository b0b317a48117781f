//! Watching a run: the [`Observer`] callbacks, the [`Event`]s they hear, and the
//! wall-clock [`Timing`] they get (never stored in the history).

use std::time::Duration;

use super::core::Individual;
use super::engine::Engine;
use super::state::{GaResult, GenerationStats};

/// What happened, for observers.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    Reseeded {
        generation: u64,
        count: usize,
    },
    PolishStarted {
        evaluations: u64,
    },
    /// A new independent run of the global phase began (`run` of `runs`, 1-based).
    Restarted {
        generation: u64,
        run: u32,
        runs: u32,
    },
    /// The local CMA-ES phase began (budget in evaluations).
    LocalStarted {
        evaluations: u64,
    },
    /// The local phase restarted from the best with population `lambda`.
    LocalRestarted {
        generation: u64,
        lambda: usize,
    },
    PolishImproved {
        from: f64,
        to: f64,
    },
}

impl std::fmt::Display for Event {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Event::Reseeded { generation, count } => write!(
                f,
                "generation {generation}: stalled, re-seeded {count} individuals around the best and at random"
            ),
            Event::PolishStarted { evaluations } => {
                write!(f, "polishing the best with Nelder–Mead (up to {evaluations} evaluations)")
            }
            Event::Restarted { generation, run, runs } => write!(
                f,
                "generation {generation}: run {run} of {runs} starts from a fresh population (the best so far is kept)"
            ),
            Event::LocalStarted { evaluations } => {
                write!(f, "local CMA-ES phase from the best (up to {evaluations} evaluations)")
            }
            Event::LocalRestarted { generation, lambda } => {
                write!(f, "generation {generation}: local phase converged, restarted from the best with λ = {lambda}")
            }
            Event::PolishImproved { from, to } => write!(f, "polish improved the best cost from {from:.6} to {to:.6}"),
        }
    }
}

/// Observer verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Control {
    Continue,
    Stop,
}

/// Wall-clock facts handed to observers (never stored in the history).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timing {
    pub elapsed: Duration,
    /// Evaluations per second over the last generation.
    pub evals_per_s: f64,
}

/// Watches a run; any callback may be left out.
pub trait Observer {
    fn on_generation(
        &mut self,
        _stats: &GenerationStats,
        _engine: &Engine,
        _t: &Timing,
    ) -> Control {
        Control::Continue
    }
    fn on_new_best(&mut self, _best: &Individual, _generation: u64) {}
    fn on_event(&mut self, _event: &Event) {}
    fn on_finish(&mut self, _result: &GaResult) {}
}

/// Observer that does nothing.
pub struct Quiet;
impl Observer for Quiet {}
