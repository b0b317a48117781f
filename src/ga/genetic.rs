//! The generational GA's breeding step: elitism, tournament selection, crossover and mutation
//! on unit coordinates, the self-adaptive mutation scale, and re-seeding after a stall.
//!
//! Self-adaptation follows Schwefel's one-σ rule for evolution strategies (H.-P. Schwefel,
//! "Evolution and Optimum Seeking", Wiley 1995; H.-G. Beyer, H.-P. Schwefel, "Evolution
//! strategies – A comprehensive introduction", Natural Computing 1 (2002) 3–52): every
//! individual carries its own step size; a child inherits the geometric mean of its parents'
//! steps times exp(τ·N(0, 1)), τ = 1/√n, and selection keeps the steps that produced good
//! children. The steps live in [`AlgoState::Ga`], so a checkpoint resumes them exactly.

use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use super::engine::{stream, AlgoState, Engine, StallReseed, P_BREED, P_RESEED};
use super::operators::Mutation;

/// Smallest and largest self-adapted step [unit coordinates].
const SIGMA_MIN: f64 = 1e-12;
const SIGMA_MAX: f64 = 1.0;

/// What the GA carries between generations when its mutation is self-adaptive.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GaAdapt {
    /// Each genome's mutation step [unit coordinates], aligned with the population.
    pub sigmas: Vec<f64>,
}

impl Engine {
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

    /// The GA's breeding step.
    pub(super) fn breed_ga(&mut self) {
        let n = self.config.population;
        let gen_next = self.state.generation + 1;
        let seed = self.state.seed;
        let rank = self.ranking();
        let nf = self.free.len();
        let adaptive = match self.config.mutation {
            Mutation::SelfAdaptive { sigma0, .. } => Some(sigma0),
            _ => None,
        };
        let parents_sigma: Vec<f64> = match (&self.state.algo, adaptive) {
            (AlgoState::Ga(a), Some(_)) if a.sigmas.len() == self.state.genomes.len() => {
                a.sigmas.clone()
            }
            (_, Some(s0)) => vec![s0; self.state.genomes.len()],
            _ => Vec::new(),
        };
        let tau = 1.0 / (nf.max(1) as f64).sqrt();
        let mut next: Vec<Vec<f64>> = Vec::with_capacity(n);
        let mut sigmas: Vec<f64> = Vec::new();
        for &i in rank.iter().take(self.config.elitism) {
            next.push(self.state.genomes[i].clone());
            if adaptive.is_some() {
                sigmas.push(parents_sigma[i]);
            }
        }
        let mut pair = 0u64;
        while next.len() < n {
            let mut rng = stream(seed, gen_next, pair, P_BREED);
            pair += 1;
            let (pa, pb) = (self.tournament(&mut rng), self.tournament(&mut rng));
            let (ga, gb) = (&self.state.genomes[pa], &self.state.genomes[pb]);
            let (mut ua, mut ub) = (self.units(ga), self.units(gb));
            let (mut ta, mut tb) = (vec![false; nf], vec![false; nf]);
            self.config
                .crossover
                .apply(&mut rng, &mut ua, &mut ub, &mut ta, &mut tb);
            if adaptive.is_some() {
                // children inherit the geometric mean of the parents' steps, then mutate it
                let mean = 0.5 * (libm::log(parents_sigma[pa]) + libm::log(parents_sigma[pb]));
                let za: f64 = rng.sample(StandardNormal);
                let zb: f64 = rng.sample(StandardNormal);
                let sa = libm::exp(mean + tau * za).clamp(SIGMA_MIN, SIGMA_MAX);
                let sb = libm::exp(mean + tau * zb).clamp(SIGMA_MIN, SIGMA_MAX);
                self.config
                    .mutation
                    .apply_with_sigma(&mut rng, &mut ua, &mut ta, sa);
                self.config
                    .mutation
                    .apply_with_sigma(&mut rng, &mut ub, &mut tb, sb);
                sigmas.push(sa);
                if next.len() + 1 < n {
                    sigmas.push(sb);
                }
            } else {
                self.config.mutation.apply(&mut rng, &mut ua, &mut ta);
                self.config.mutation.apply(&mut rng, &mut ub, &mut tb);
            }
            let ca = self.child(ga, &ua, &ta);
            let cb = self.child(gb, &ub, &tb);
            next.push(ca);
            if next.len() < n {
                next.push(cb);
            }
        }
        // stall: re-seed part of the offspring around the best and at random
        self.state.reseeded = false;
        if let (Some(s), Some(best)) = (self.config.stall, self.state.best.as_ref()) {
            if self.stall_due(&s) {
                let slots = n - self.config.elitism;
                let count = ((slots as f64) * s.fraction).round() as usize;
                let bu = self.units(&best.genes);
                for k in 0..count {
                    let mut rng = stream(seed, gen_next, k as u64, P_RESEED);
                    let u: Vec<f64> = if k % 2 == 0 {
                        (0..nf)
                            .map(|j| {
                                let z: f64 = rng.sample(StandardNormal);
                                (bu[j] + s.sigma * z).clamp(0.0, 1.0)
                            })
                            .collect()
                    } else {
                        (0..nf).map(|_| rng.gen()).collect()
                    };
                    let g = self.child(&best.genes, &u, &vec![true; nf]);
                    next[self.config.elitism + k] = g;
                    if let Some(s0) = adaptive {
                        sigmas[self.config.elitism + k] = s0;
                    }
                }
                self.state.since_reseed = 0;
                self.state.last_reseed = gen_next;
                self.state.reseeded = count > 0;
                self.state.reseeded_count = count;
            }
        }
        if adaptive.is_some() {
            self.state.algo = AlgoState::Ga(GaAdapt { sigmas });
        }
        self.state.genomes = next;
        self.state.evals.clear();
        self.state.generation = gen_next;
    }
}
