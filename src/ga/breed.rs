//! How the executor asks each algorithm for the next generation: one arm per algorithm
//! (the registration of a new one), each handing the algorithm its own state and config and
//! a read-only [`Generation`], and taking back the state and the next genomes. The GA's arm
//! is a composition: islands (migration, demes) and stall re-seeding around one deme's
//! breeding ([`genetic::breed_deme`](super::genetic::breed_deme)).

use super::cmaes;
use super::engine::Engine;
use super::genetic::{breed_deme, GaAdapt, GaOperators, StallReseed};
use super::nsga2;
use super::operators::Mutation;
use super::settings::Algorithm;
use super::shade;
use super::state::AlgoState;

impl Engine {
    /// Replaces the evaluated generation by the next one.
    ///
    /// # Panics
    /// If the current generation has not been told its evaluations (a driver bug).
    pub fn breed(&mut self) {
        assert!(
            !self.state.evals.is_empty(),
            "breed() needs an evaluated generation"
        );
        if self.state.local.is_some() {
            return self.breed_local();
        }
        let algo = std::mem::take(&mut self.state.algo);
        let (state, units) = match self.config.algorithm {
            Algorithm::Ga => {
                self.state.algo = algo;
                return self.breed_ga();
            }
            Algorithm::Cmaes(c) => {
                let prev = match algo {
                    AlgoState::Cmaes(s) => Some(s),
                    _ => None,
                };
                let (s, u) = cmaes::breed(&c, prev, &self.view());
                (AlgoState::Cmaes(s), u)
            }
            Algorithm::Shade(c) => {
                let prev = match algo {
                    AlgoState::Shade(s) => Some(s),
                    _ => None,
                };
                let (s, u) = shade::breed(&c, prev, &self.view());
                (AlgoState::Shade(s), u)
            }
            Algorithm::Nsga2(_) => {
                let prev = match algo {
                    AlgoState::Nsga2(s) => Some(s),
                    _ => None,
                };
                let ops = (self.config.crossover, self.config.mutation);
                let (s, u) = nsga2::breed(prev, &self.view(), ops);
                (AlgoState::Nsga2(s), u)
            }
        };
        self.state.algo = state;
        self.next_generation(units);
    }

    /// Maps unit points of the free genes to genomes (repaired) and starts the generation.
    pub(super) fn next_generation(&mut self, units: Vec<Vec<f64>>) {
        let base: Vec<f64> = self.genes.genes.iter().map(|g| g.midpoint()).collect();
        let nf = self.free.len();
        let next = units
            .iter()
            .map(|u| self.child(&base, u, &vec![true; nf]))
            .collect();
        self.state.reseeded = false;
        self.state.genomes = next;
        self.state.evals.clear();
        self.state.generation += 1;
    }

    /// Whether the stall rule fires for the generation about to be bred.
    ///
    /// Without `relative`: `generations` generations without an improvement larger than
    /// `termination.stall_tolerance`. With it: at least `generations` generations since the
    /// last re-seed, and the best cost improved by at most `relative`·|best| over the last
    /// `generations` generations, so that a trickle of tiny improvements no longer hides a
    /// stall.
    fn stall_due(&self, s: &StallReseed) -> bool {
        let st = &self.state;
        match s.relative {
            None => st.since_reseed >= s.generations,
            Some(rel) => {
                let h = &st.history;
                let w = s.generations as usize;
                if st.generation < st.last_reseed + s.generations || h.len() <= w {
                    return false;
                }
                let old = h[h.len() - 1 - w].best_cost;
                let new = h[h.len() - 1].best_cost;
                old.is_finite() && new.is_finite() && old - new <= rel * old.abs()
            }
        }
    }

    /// The GA's breeding step: each island (the whole population without islands) breeds
    /// its own slots from its own members, after the migration that is due, if any.
    fn breed_ga(&mut self) {
        let n = self.config.population;
        let gen_next = self.state.generation + 1;
        let adaptive = match self.config.mutation {
            Mutation::SelfAdaptive { sigma0, .. } => Some(sigma0),
            _ => None,
        };
        let mut parents_sigma: Vec<f64> = match (&self.state.algo, adaptive) {
            (AlgoState::Ga(a), Some(_)) if a.sigmas.len() == self.state.genomes.len() => {
                a.sigmas.clone()
            }
            (_, Some(s0)) => vec![s0; self.state.genomes.len()],
            _ => Vec::new(),
        };
        if let Some(isl) = self.config.islands {
            self.migrate(&isl, &mut parents_sigma);
        }
        let demes = self.demes();
        let stall_due = match (self.config.stall, self.state.best.as_ref()) {
            (Some(s), Some(_)) => self.stall_due(&s),
            _ => false,
        };
        let mut next: Vec<Vec<f64>> = Vec::with_capacity(n);
        let mut sigmas: Vec<f64> = Vec::new();
        let mut reseeded = 0;
        let ops = GaOperators {
            elitism: self.config.elitism,
            selection: self.config.selection,
            crossover: self.config.crossover,
            mutation: self.config.mutation,
        };
        let reseed = match (stall_due, &self.config.stall, &self.state.best) {
            (true, Some(s), Some(best)) => Some((s, best.genes.as_slice())),
            _ => None,
        };
        let view = self.view();
        let mut bred = Vec::with_capacity(demes.len());
        for (k, &range) in demes.iter().enumerate() {
            bred.push(breed_deme(
                &view,
                &ops,
                k as u64,
                range,
                &parents_sigma,
                adaptive,
                reseed,
            ));
        }
        for (g, s, r) in bred {
            next.extend(g);
            sigmas.extend(s);
            reseeded += r;
        }
        self.state.reseeded = false;
        if stall_due {
            self.state.since_reseed = 0;
            self.state.last_reseed = gen_next;
            self.state.reseeded = reseeded > 0;
            self.state.reseeded_count = reseeded;
        }
        if adaptive.is_some() {
            self.state.algo = AlgoState::Ga(GaAdapt { sigmas });
        }
        self.state.genomes = next;
        self.state.evals.clear();
        self.state.generation = gen_next;
    }
}
