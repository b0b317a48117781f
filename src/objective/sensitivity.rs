//! Local sensitivity of a tuned genome: each free gene moved by ±1 % and ±10 % of its range
//! (in unit coordinates, clamped to the bounds, log genes in log space), and the change in J
//! and in the scenario-averaged metrics. The perturbed genomes are scored in parallel; the
//! rows come back in gene order, so the table is the same at any thread count.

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
    // the nominal genome and every perturbation as one batch (bit for bit as one at a time)
    let candidates: Vec<_> = std::iter::once(genome)
        .chain(jobs.iter().map(|(_, _, x, _)| x.as_slice()))
        .map(|x| problem.codec.decode(x))
        .collect();
    let mut scores = problem.evaluator.score_batch(&candidates).into_iter();
    let nominal = MetricMeans::of(&scores.next().expect("the nominal genome's score"));
    let rows = jobs
        .into_iter()
        .zip(scores)
        .map(|((gene, step, x, moved), s)| Perturbation {
            value: x[genes.genes.iter().position(|g| g.name == gene).unwrap_or(0)],
            metrics: MetricMeans::of(&s),
            gene,
            step,
            moved,
        })
        .collect();
    Sensitivity { nominal, rows }
}

/// How far past a bound a probe looks, as fractions of the gene's range.
pub const PROBE_STEPS: [f64; 2] = [0.1, 0.5];

/// A one-sided probe past the bound a tuned gene ended on: is the bound an optimum, or only
/// the edge of the box?
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BoundProbe {
    pub gene: String,
    /// `lower` or `upper`.
    pub bound: String,
    pub value: f64,
    pub cost: f64,
    /// (value past the bound, J there); J is +∞ where the controller is infeasible, NaN
    /// where the value is outside the parameter's physical limits (it cannot be probed).
    pub past: Vec<(f64, f64)>,
    /// The largest fall of J past the bound (> 0: the bound is not an optimum).
    pub improvement: f64,
    /// Why a probe could not be taken (a physical limit), if so.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

impl BoundProbe {
    /// True when J still falls past the bound by more than `rel` of J.
    pub fn improves(&self, rel: f64) -> bool {
        self.improvement > rel * self.cost.abs()
    }
}

/// Probes every tuned gene that ended within 0.1 % of its range of a bound: the genome is
/// scored with that gene moved 10 % and 50 % of its range past the bound (in log space for a
/// log gene), the others held, the codec's box ignored but the parameter's physical limits
/// kept.
pub fn bound_probes(problem: &TuningProblem, genome: &[f64]) -> Vec<BoundProbe> {
    use crate::ga::GeneKind;
    let genes = problem.genes();
    let i_max = problem.evaluator.i_max;
    let mut jobs = Vec::new();
    for (j, g) in genes.genes.iter().enumerate() {
        let GeneKind::Real { lo, hi, scale } = g.kind else {
            continue;
        };
        let u = g.to_unit(genome[j]);
        let side = if u <= 1e-3 {
            -1.0
        } else if u >= 1.0 - 1e-3 {
            1.0
        } else {
            continue;
        };
        for step in PROBE_STEPS {
            let x = match scale {
                crate::ga::Scale::Linear => {
                    if side > 0.0 {
                        hi + step * (hi - lo)
                    } else {
                        lo - step * (hi - lo)
                    }
                }
                crate::ga::Scale::Log => {
                    let r = libm::pow(hi / lo, step);
                    if side > 0.0 {
                        hi * r
                    } else {
                        lo / r
                    }
                }
            };
            let mut g2 = genome.to_vec();
            g2[j] = x;
            jobs.push((j, side, x, g2));
        }
    }
    if jobs.is_empty() {
        return Vec::new();
    }
    let cost = problem.score(genome).cost;
    // the probes that decode to a valid controller, as one batch
    let decoded: Vec<_> = jobs
        .iter()
        .map(|(_, _, _, g2)| {
            let (c, ft) = problem.codec.decode(g2);
            match c.check("controller", i_max).and_then(|_| ft.validate()) {
                Err(e) => Err(e.to_string()),
                Ok(()) => Ok((c, ft)),
            }
        })
        .collect();
    let valid: Vec<_> = decoded
        .iter()
        .filter_map(|d| d.as_ref().ok().cloned())
        .collect();
    let mut valid_scores = problem.evaluator.score_batch(&valid).into_iter();
    let scored: Vec<(usize, f64, f64, Result<f64, String>)> = jobs
        .into_iter()
        .zip(decoded)
        .map(|((j, side, x, _), d)| {
            let r = d.map(|_| {
                let s = valid_scores.next().expect("one score per valid probe");
                if s.violation > 0.0 {
                    f64::INFINITY
                } else {
                    s.cost
                }
            });
            (j, side, x, r)
        })
        .collect();
    let mut out: Vec<BoundProbe> = Vec::new();
    for (j, side, x, r) in scored {
        let name = &genes.genes[j].name;
        if out.last().is_none_or(|p| &p.gene != name) {
            out.push(BoundProbe {
                gene: name.clone(),
                bound: if side > 0.0 { "upper" } else { "lower" }.into(),
                value: genome[j],
                cost,
                past: Vec::new(),
                improvement: 0.0,
                note: None,
            });
        }
        let p = out.last_mut().expect("pushed above");
        match r {
            Ok(c) => {
                p.past.push((x, c));
                p.improvement = p.improvement.max(cost - c);
            }
            Err(e) => {
                p.past.push((x, f64::NAN));
                p.note.get_or_insert(format!(
                    "the bound is a physical limit: past it the controller is invalid ({e})"
                ));
            }
        }
    }
    out
}
