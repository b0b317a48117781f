//! The optimiser's core, below every algorithm and the executor: what a problem is and what
//! an evaluation says ([`Problem`], [`Evaluation`], [`Individual`]), how two evaluations
//! compare ([`Constraints`], [`better`]), the keyed random streams every draw comes from
//! ([`stream`]), and the read-only view of an evaluated generation that an algorithm breeds
//! from ([`Generation`]). It imports nothing from the rest of `ga/` but the gene set.

use std::collections::BTreeMap;
use std::sync::atomic::AtomicBool;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::genes::GeneSet;
use super::operators::Selection;

/// Named metrics a problem attaches to an evaluation; the engine carries them unread.
pub type Report = BTreeMap<String, f64>;

/// The result of evaluating one genome.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// Cost to minimise.
    pub cost: f64,
    /// Objective vector for multi-objective engines (empty for single-objective problems).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub objectives: Vec<f64>,
    /// Constraint violation, 0 = feasible.
    pub violation: f64,
    /// Why the candidate failed (diverged, crashed worker, ...), if it did.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failure: Option<String>,
    /// Metrics for logs and results.
    #[serde(default)]
    pub report: Report,
}

impl Evaluation {
    /// A feasible evaluation with this cost.
    pub fn feasible(cost: f64) -> Self {
        Evaluation {
            cost,
            objectives: Vec::new(),
            violation: 0.0,
            failure: None,
            report: Report::new(),
        }
    }

    /// An infeasible candidate with a reason.
    pub fn failed(violation: f64, reason: impl Into<String>) -> Self {
        Evaluation {
            cost: f64::INFINITY,
            objectives: Vec::new(),
            violation,
            failure: Some(reason.into()),
            report: Report::new(),
        }
    }

    /// Feasible: no violation and a finite cost.
    pub fn is_feasible(&self) -> bool {
        self.violation == 0.0 && self.cost.is_finite()
    }
}

/// An optimisation problem: genes and a deterministic evaluation.
///
/// `evaluate_batch` is the single place where evaluation runs in parallel (rayon, results in
/// input order). Problems that talk to external workers override it.
pub trait Problem: Sync {
    /// The genome layout.
    fn genes(&self) -> &GeneSet;
    /// Evaluates one genome; must be deterministic and must not panic.
    fn evaluate(&self, genome: &[f64]) -> Evaluation;
    /// Evaluates many genomes; the order of the output matches the input.
    fn evaluate_batch(&self, genomes: &[Vec<f64>]) -> Vec<Evaluation> {
        use rayon::prelude::*;
        genomes.par_iter().map(|g| self.evaluate(g)).collect()
    }
    /// Like [`Problem::evaluate_batch`], for a run that can be cancelled. `None` means the batch
    /// was cut short by `cancel` and its results must be thrown away (the engine then keeps
    /// the generation unevaluated, so a resume evaluates it again). The default finishes the
    /// batch: a simulation is short, and its results stay valid.
    fn evaluate_batch_cancellable(
        &self,
        genomes: &[Vec<f64>],
        cancel: &AtomicBool,
    ) -> Option<Vec<Evaluation>> {
        let _ = cancel;
        Some(self.evaluate_batch(genomes))
    }
    /// The reference point for the hypervolume of a multi-objective run (one entry per
    /// objective, each worse than any point worth keeping); `None` for single-objective
    /// problems.
    fn reference_point(&self) -> Option<Vec<f64>> {
        None
    }
    /// Identifies the problem, so a checkpoint is never resumed against another one.
    fn fingerprint(&self) -> String {
        serde_json::to_string(self.genes()).unwrap_or_default()
    }
}

/// Constraint handling.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Constraints {
    /// Deb's feasibility rules: feasible beats infeasible; lower violation beats higher.
    #[default]
    DebRules,
    /// Compare `cost + weight·violation`.
    Penalty { weight: f64 },
}

/// A genome with its evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Individual {
    pub genes: Vec<f64>,
    pub eval: Evaluation,
}

/// RNG purposes (part of the stream key).
pub const P_INIT: u64 = 1;
pub const P_BREED: u64 = 2;
pub const P_RESEED: u64 = 3;

/// The random stream for `(seed, generation, index, purpose)`.
pub fn stream(seed: u64, generation: u64, index: u64, purpose: u64) -> ChaCha8Rng {
    let mut key = [0u8; 32];
    key[0..8].copy_from_slice(&seed.to_le_bytes());
    key[8..16].copy_from_slice(&generation.to_le_bytes());
    key[16..24].copy_from_slice(&index.to_le_bytes());
    key[24..32].copy_from_slice(&purpose.to_le_bytes());
    ChaCha8Rng::from_seed(key)
}

pub fn bits(x: &[f64]) -> Vec<u64> {
    x.iter().map(|v| v.to_bits()).collect()
}

/// Total order used everywhere: true when `a` is strictly better than `b`.
pub fn better(c: &Constraints, a: &Evaluation, b: &Evaluation) -> bool {
    let nan_last = |x: f64| if x.is_nan() { f64::INFINITY } else { x };
    match *c {
        Constraints::DebRules => {
            let (fa, fb) = (a.is_feasible(), b.is_feasible());
            match (fa, fb) {
                (true, false) => true,
                (false, true) => false,
                (true, true) => a.cost < b.cost,
                (false, false) => {
                    let (va, vb) = (nan_last(a.violation), nan_last(b.violation));
                    if va != vb {
                        va < vb
                    } else {
                        nan_last(a.cost) < nan_last(b.cost)
                    }
                }
            }
        }
        Constraints::Penalty { weight } => {
            let pa = nan_last(a.cost + weight * nan_last(a.violation));
            let pb = nan_last(b.cost + weight * nan_last(b.violation));
            pa < pb
        }
    }
}

/// An evaluated generation as an algorithm sees it: the genomes and their evaluations, the
/// gene set with its free genes, the comparison, and the stream key of the next generation.
#[derive(Debug, Clone, Copy)]
pub struct Generation<'a> {
    /// The run's seed.
    pub seed: u64,
    /// The number of the generation being bred (the current one + 1).
    pub next: u64,
    pub genomes: &'a [Vec<f64>],
    pub evals: &'a [Evaluation],
    pub genes: &'a GeneSet,
    /// Indices of the genes that are not fixed.
    pub free: &'a [usize],
    pub constraints: Constraints,
    /// The configured population size.
    pub population: usize,
}

impl Generation<'_> {
    /// The members, best first (stable: ties keep index order).
    pub fn ranking(&self) -> Vec<usize> {
        self.ranking_in(0, self.evals.len())
    }

    /// The indices `lo..hi`, best first (ties to the lower index).
    pub fn ranking_in(&self, lo: usize, hi: usize) -> Vec<usize> {
        let c = self.constraints;
        let ev = self.evals;
        let mut idx: Vec<usize> = (lo..hi).collect();
        idx.sort_by(|&a, &b| {
            if better(&c, &ev[a], &ev[b]) {
                std::cmp::Ordering::Less
            } else if better(&c, &ev[b], &ev[a]) {
                std::cmp::Ordering::Greater
            } else {
                a.cmp(&b)
            }
        });
        idx
    }

    /// A tournament among the members `lo..hi`; returns the winner's index.
    pub fn tournament_in(
        &self,
        selection: Selection,
        rng: &mut ChaCha8Rng,
        lo: usize,
        hi: usize,
    ) -> usize {
        let Selection::Tournament { size } = selection;
        let n = hi - lo;
        let c = self.constraints;
        let mut best = lo + rng.gen_range(0..n);
        for _ in 1..size {
            let k = lo + rng.gen_range(0..n);
            let ev = self.evals;
            if better(&c, &ev[k], &ev[best]) || (!better(&c, &ev[best], &ev[k]) && k < best) {
                best = k;
            }
        }
        best
    }

    /// The free genes of `g` in unit coordinates.
    pub fn units(&self, g: &[f64]) -> Vec<f64> {
        self.free
            .iter()
            .map(|&j| self.genes.genes[j].to_unit(g[j]))
            .collect()
    }

    /// Every member's free genes in unit coordinates.
    pub fn all_units(&self) -> Vec<Vec<f64>> {
        self.genomes.iter().map(|g| self.units(g)).collect()
    }

    /// `parent` with the free genes marked in `touched` set from the unit point `u`, repaired.
    pub fn child(&self, parent: &[f64], u: &[f64], touched: &[bool]) -> Vec<f64> {
        let mut g = parent.to_vec();
        for (k, &j) in self.free.iter().enumerate() {
            if touched[k] {
                g[j] = self.genes.genes[j].from_unit(u[k]);
            }
        }
        self.genes.repair(&mut g);
        g
    }
}
