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

    /// The GA's breeding step: each island (the whole population without islands) breeds
    /// its own slots from its own members, after the migration that is due, if any.
    pub(super) fn breed_ga(&mut self) {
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
        for (k, &(lo, hi)) in demes.iter().enumerate() {
            let (g, s, r) = self.breed_deme(k as u64, lo, hi, &parents_sigma, adaptive, stall_due);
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

    /// Breeds the slots `lo..hi` of island `island` from its members alone: its elites, then
    /// offspring of tournaments among its members, then (when a stall is due) a share of
    /// re-seeded slots. Island `k`'s streams are indexed `k << 40 | i`, so island 0 (and a
    /// run without islands) draws exactly the streams of the single-population GA. Returns the
    /// genomes, their steps (self-adaptive mutation only) and how many were re-seeded.
    fn breed_deme(
        &self,
        island: u64,
        lo: usize,
        hi: usize,
        parents_sigma: &[f64],
        adaptive: Option<f64>,
        stall_due: bool,
    ) -> (Vec<Vec<f64>>, Vec<f64>, usize) {
        let n = hi - lo;
        let gen_next = self.state.generation + 1;
        let seed = self.state.seed;
        let base = island << 40;
        let rank = self.ranking_in(lo, hi);
        let nf = self.free.len();
        let elitism = self.config.elitism;
        let tau = 1.0 / (nf.max(1) as f64).sqrt();
        let mut next: Vec<Vec<f64>> = Vec::with_capacity(n);
        let mut sigmas: Vec<f64> = Vec::new();
        for &i in rank.iter().take(elitism) {
            next.push(self.state.genomes[i].clone());
            if adaptive.is_some() {
                sigmas.push(parents_sigma[i]);
            }
        }
        let mut pair = 0u64;
        while next.len() < n {
            let mut rng = stream(seed, gen_next, base | pair, P_BREED);
            pair += 1;
            let (pa, pb) = (
                self.tournament_in(&mut rng, lo, hi),
                self.tournament_in(&mut rng, lo, hi),
            );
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
        let mut count = 0;
        if let (true, Some(s), Some(best)) =
            (stall_due, self.config.stall, self.state.best.as_ref())
        {
            let slots = n - elitism;
            count = ((slots as f64) * s.fraction).round() as usize;
            let bu = self.units(&best.genes);
            for k in 0..count {
                let mut rng = stream(seed, gen_next, base | k as u64, P_RESEED);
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
                next[elitism + k] = g;
                if let Some(s0) = adaptive {
                    sigmas[elitism + k] = s0;
                }
            }
        }
        (next, sigmas, count)
    }
}
