//! Independent restarts of the global phase: `runs` runs, each from a fresh population drawn
//! from its own stream, share the evaluation budget (every run but the last stops at its
//! share; with only a generation limit, each run gets that many generations). The best of
//! all runs is kept throughout, and the local phase, if any, starts from it after the last.
//!
//! This is a multi-start, the cure for a landscape with a few large basins of which a run
//! falls into one early: with a chance p of ending in the wrong basin, k runs all end there
//! with chance p^k.

use serde::{Deserialize, Serialize};

use super::core::stream;
use super::engine::{draw_population, Engine};
use super::observer::{Event, Observer};
use super::state::{AlgoState, TerminationReason};

/// Purpose of the restart populations' streams.
const P_RESTART_POP: u64 = 0x5245_5354;

/// `[ga] restarts = { runs = 3 }`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Restarts {
    /// Independent runs of the global phase (1 = no restart).
    pub runs: u32,
}

impl Engine {
    /// Starts the next run when the current one ended for `reason` and runs remain. Returns
    /// false (and changes nothing) otherwise, or when a target cost was reached.
    pub(super) fn restart_run(
        &mut self,
        reason: TerminationReason,
        observer: &mut dyn Observer,
    ) -> bool {
        let Some(r) = self.config.restarts else {
            return false;
        };
        if self.state.run + 1 >= r.runs || reason == TerminationReason::TargetCost {
            return false;
        }
        let st = &mut self.state;
        st.run += 1;
        st.generation += 1;
        st.run_start_generation = st.generation;
        st.run_start_evaluations = st.evaluations;
        st.since_improvement = 0;
        st.since_reseed = 0;
        st.last_reseed = st.generation;
        st.algo = AlgoState::None;
        st.reseeded = false;
        let mut rng = stream(st.seed, st.generation, st.run as u64, P_RESTART_POP);
        let genomes = draw_population(
            &self.genes,
            &self.free,
            self.config.init,
            self.config.population,
            &mut rng,
        );
        self.state.genomes = genomes;
        self.state.evals.clear();
        observer.on_event(&Event::Restarted {
            generation: self.state.generation,
            run: self.state.run + 1,
            runs: r.runs,
        });
        true
    }
}
