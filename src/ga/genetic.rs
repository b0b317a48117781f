//! The generational GA's breeding step: elitism, tournament selection, crossover and mutation
//! on unit coordinates, the self-adaptive mutation scale, and re-seeding after a stall.
//!
//! Self-adaptation follows Schwefel's one-σ rule for evolution strategies (H.-P. Schwefel,
//! "Evolution and Optimum Seeking", Wiley 1995; H.-G. Beyer, H.-P. Schwefel, "Evolution
//! strategies – A comprehensive introduction", Natural Computing 1 (2002) 3–52): every
//! individual carries its own step size; a child inherits the geometric mean of its parents'
//! steps times exp(τ·N(0, 1)), τ = 1/√n, and selection keeps the steps that produced good
//! children. The steps live in [`AlgoState::Ga`](super::state::AlgoState::Ga), so a checkpoint resumes them exactly.

use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use super::core::{stream, Generation, P_BREED, P_RESEED};
use super::operators::{Crossover, Mutation, Selection};

/// Smallest and largest self-adapted step [unit coordinates].
const SIGMA_MIN: f64 = 1e-12;
const SIGMA_MAX: f64 = 1.0;

/// What the GA carries between generations when its mutation is self-adaptive.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GaAdapt {
    /// Each genome's mutation step [unit coordinates], aligned with the population.
    pub sigmas: Vec<f64>,
}

/// Re-seeding after a stall.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StallReseed {
    /// Generations without improvement that trigger a re-seed.
    pub generations: u64,
    /// Fraction of the non-elite population replaced (half around the best, half uniform).
    pub fraction: f64,
    /// Standard deviation of the perturbation around the best, in unit coordinates.
    pub sigma: f64,
    /// Judge the stall by relative improvement: re-seed when the best cost improved by at most
    /// `relative`·|best| over the last `generations` generations (and at least `generations`
    /// generations have passed since the last re-seed). Unset: any improvement larger than
    /// `termination.stall_tolerance` resets the count.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub relative: Option<f64>,
}

/// The GA's operators, as one deme's breeding reads them.
#[derive(Debug, Clone, Copy)]
pub struct GaOperators {
    /// Best members copied unchanged.
    pub elitism: usize,
    pub selection: Selection,
    pub crossover: Crossover,
    pub mutation: Mutation,
}

/// Breeds the slots `lo..hi` of island `island` from its members alone: its elites, then
/// offspring of tournaments among its members, then (when a stall is due) a share of
/// re-seeded slots. Island `k`'s streams are indexed `k << 40 | i`, so island 0 (and a
/// run without islands) draws exactly the streams of the single-population GA. Returns the
/// genomes, their steps (self-adaptive mutation only) and how many were re-seeded; `reseed`
/// is the stall rule and the best genome when a re-seed is due.
#[allow(clippy::too_many_arguments)]
pub fn breed_deme(
    gen: &Generation,
    ops: &GaOperators,
    island: u64,
    (lo, hi): (usize, usize),
    parents_sigma: &[f64],
    adaptive: Option<f64>,
    reseed: Option<(&StallReseed, &[f64])>,
) -> (Vec<Vec<f64>>, Vec<f64>, usize) {
    let n = hi - lo;
    let gen_next = gen.next;
    let seed = gen.seed;
    let base = island << 40;
    let rank = gen.ranking_in(lo, hi);
    let nf = gen.free.len();
    let elitism = ops.elitism;
    let tau = 1.0 / (nf.max(1) as f64).sqrt();
    let mut next: Vec<Vec<f64>> = Vec::with_capacity(n);
    let mut sigmas: Vec<f64> = Vec::new();
    for &i in rank.iter().take(elitism) {
        next.push(gen.genomes[i].clone());
        if adaptive.is_some() {
            sigmas.push(parents_sigma[i]);
        }
    }
    let mut pair = 0u64;
    while next.len() < n {
        let mut rng = stream(seed, gen_next, base | pair, P_BREED);
        pair += 1;
        let (pa, pb) = (
            gen.tournament_in(ops.selection, &mut rng, lo, hi),
            gen.tournament_in(ops.selection, &mut rng, lo, hi),
        );
        let (ga, gb) = (&gen.genomes[pa], &gen.genomes[pb]);
        let (mut ua, mut ub) = (gen.units(ga), gen.units(gb));
        let (mut ta, mut tb) = (vec![false; nf], vec![false; nf]);
        ops.crossover
            .apply(&mut rng, &mut ua, &mut ub, &mut ta, &mut tb);
        if adaptive.is_some() {
            // children inherit the geometric mean of the parents' steps, then mutate it
            let mean = 0.5 * (libm::log(parents_sigma[pa]) + libm::log(parents_sigma[pb]));
            let za: f64 = rng.sample(StandardNormal);
            let zb: f64 = rng.sample(StandardNormal);
            let sa = libm::exp(mean + tau * za).clamp(SIGMA_MIN, SIGMA_MAX);
            let sb = libm::exp(mean + tau * zb).clamp(SIGMA_MIN, SIGMA_MAX);
            ops.mutation
                .apply_with_sigma(&mut rng, &mut ua, &mut ta, sa);
            ops.mutation
                .apply_with_sigma(&mut rng, &mut ub, &mut tb, sb);
            sigmas.push(sa);
            if next.len() + 1 < n {
                sigmas.push(sb);
            }
        } else {
            ops.mutation.apply(&mut rng, &mut ua, &mut ta);
            ops.mutation.apply(&mut rng, &mut ub, &mut tb);
        }
        let ca = gen.child(ga, &ua, &ta);
        let cb = gen.child(gb, &ub, &tb);
        next.push(ca);
        if next.len() < n {
            next.push(cb);
        }
    }
    // stall: re-seed part of the offspring around the best and at random
    let mut count = 0;
    if let Some((s, best)) = reseed {
        let slots = n - elitism;
        count = ((slots as f64) * s.fraction).round() as usize;
        let bu = gen.units(best);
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
            let g = gen.child(best, &u, &vec![true; nf]);
            next[elitism + k] = g;
            if let Some(s0) = adaptive {
                sigmas[elitism + k] = s0;
            }
        }
    }
    (next, sigmas, count)
}
