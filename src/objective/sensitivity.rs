//! Local sensitivity of a tuned genome: each free gene moved by ±1 % and ±10 % of its range
//! (in unit coordinates, clamped to the bounds, log genes in log space), and the change in J
//! and in the scenario-averaged metrics. The perturbed genomes are scored in parallel; the
//! rows come back in gene order, so the table is the same at any thread count.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::{Score, TuningProblem};
use crate::ga::Problem;

/// The perturbations, as fractions of a gene's range.
pub const STEPS: [f64; 4] = [-0.10, -0.01, 0.01, 0.10];

/// Scenario means of the metrics a reader compares.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MetricMeans {
    pub cost: f64,
    /// Mean over scenarios of the RMS reduction against passive [%] (bounce, pitch, roll).
    pub rms_reduction_pct: [f64; 3],
    /// Mean over scenarios of the transmitted-force RMS reduction [%].
    pub transmitted_force_rms_reduction_pct: f64,
    pub mean_current_a: f64,
}

impl MetricMeans {
    /// The scenario means of a score (the cost is infinite for an infeasible one).
    pub fn of(s: &Score) -> Self {
        let n = s.reports.len().max(1) as f64;
        let mut m = MetricMeans {
            cost: s.cost,
            rms_reduction_pct: [0.0; 3],
            transmitted_force_rms_reduction_pct: 0.0,
            mean_current_a: 0.0,
        };
        for r in &s.reports {
            let a = r.rms_reduction_pct.to_array();
            for k in 0..3 {
                m.rms_reduction_pct[k] += a[k] / n;
            }
            m.transmitted_force_rms_reduction_pct += r.transmitted_force_rms_reduction_pct / n;
            m.mean_current_a += r.mean_current_a / n;
        }
        if !s.cost.is_finite() || s.violation > 0.0 {
            m.cost = f64::INFINITY;
        }
        m
    }
}

/// One gene moved by one step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Perturbation {
    pub gene: String,
    /// The step as a fraction of the range (−0.1, −0.01, 0.01, 0.1).
    pub step: f64,
    /// The gene's value after the step (clamped to its bounds).
    pub value: f64,
    /// False when the bound left no room for the step (the value did not move).
    pub moved: bool,
    pub metrics: MetricMeans,
}

/// The sensitivity table of a genome.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sensitivity {
    pub nominal: MetricMeans,
    pub rows: Vec<Perturbation>,
}

impl Sensitivity {
    /// The largest |ΔJ| of a gene over its steps (infeasible steps count as infinite).
    pub fn swing(&self, gene: &str) -> f64 {
        self.rows
            .iter()
            .filter(|r| r.gene == gene && r.moved)
            .map(|r| (r.metrics.cost - self.nominal.cost).abs())
            .fold(0.0, f64::max)
    }
}

/// Scores the genome and each free gene at the four steps.
pub fn sensitivity(problem: &TuningProblem, genome: &[f64]) -> Sensitivity {
    let genes = problem.genes();
    let mut jobs: Vec<(String, f64, Vec<f64>, bool)> = Vec::new();
    for (j, g) in genes.genes.iter().enumerate() {
        if !g.is_free() {
            continue;
        }
        let u0 = g.to_unit(genome[j]);
        for step in STEPS {
            let u = (u0 + step).clamp(0.0, 1.0);
            let mut x = genome.to_vec();
            x[j] = g.from_unit(u);
            genes.repair(&mut x);
            let moved = x[j] != genome[j];
            jobs.push((g.name.clone(), step, x, moved));
        }
    }
    let nominal = MetricMeans::of(&problem.score(genome));
    let rows = jobs
        .into_par_iter()
        .map(|(gene, step, x, moved)| Perturbation {
            value: x[genes.genes.iter().position(|g| g.name == gene).unwrap_or(0)],
            metrics: MetricMeans::of(&problem.score(&x)),
            gene,
            step,
            moved,
        })
        .collect();
    Sensitivity { nominal, rows }
}
