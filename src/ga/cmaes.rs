//! CMA-ES with active covariance updates and BIPOP or IPOP restarts (Hansen, "The CMA
//! Evolution Strategy: A Tutorial", 2016, for the update and its constants; Jastrebski &
//! Arnold 2006 for the active update; Auger & Hansen 2005 for IPOP; Hansen 2009, "Benchmarking
//! a BI-population CMA-ES on the BBOB-2009 function testbed", for BIPOP): weighted
//! recombination, cumulative step-size adaptation, rank-one and rank-λ covariance updates
//! (the worse half of each generation enters with negative weights), restarts until the
//! budget is spent.
//!
//! It works on the free genes in unit coordinates (log genes already in log space). Bounds:
//! - `project` (default): the search point y ∈ ℝⁿ is evaluated at its projection onto the
//!   box [0, 1]ⁿ and ranked by that cost plus Hansen's adaptive bound penalty
//!   ([`super::bound_penalty`]), which keeps the mean at a bound it leans on instead of
//!   letting it wander off where the cost no longer changes. The distribution learns from y
//!   itself, so an optimum on a bound (or in a corner) is hit exactly as soon as samples
//!   reach past it, with no need for σ to shrink onto it. Samples with equal ranking costs
//!   rank by their distance from the box, nearest first. (Two simpler forms failed on BBOB
//!   f5 in 5-D: learning from the projected points shortened every step along a bound and
//!   CSA shrank σ before the other coordinates arrived, 0 of 5 solved; clamping the mean
//!   without the penalty let σ collapse at a wrong corner.)
//! - `reflect`: the search point y ∈ ℝⁿ is evaluated at its periodic reflection into [0, 1]ⁿ
//!   and the distribution learns from y (the form before active updates).
//!
//! Integer genes keep a floor on their step size. All randomness comes from the engine's
//! streams (seed, generation, index, purpose), and the eigendecomposition is nalgebra's, so
//! runs are bit-for-bit reproducible and resumable.

use nalgebra::{DMatrix, SymmetricEigen};
use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use super::bound_penalty::{outside, BoundPenalty};
use super::core::{better, stream, Constraints, Evaluation, Generation};
use super::genes::GeneKind;

const P_CMA: u64 = 0xC3A5_0001;
const P_RESTART: u64 = 0xC3A5_0002;

/// What follows a run that has converged or stalled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    /// Hansen's BI-population scheme: restarts with a growing (large) population alternate
    /// with short local runs of a small population and a small step, whichever regime has
    /// spent fewer evaluations going next.
    #[default]
    Bipop,
    /// Each restart multiplies λ by `population_factor`.
    Ipop,
    /// No restart: the run goes on with its converged distribution.
    None,
}

/// How a sample outside the unit box is treated (see the module notes).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BoundHandling {
    #[default]
    Project,
    Reflect,
}

/// Settings of the CMA-ES engine (`[optimizer] kind = "cmaes"`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CmaesConfig {
    /// Initial step size in unit coordinates (each gene's range is 1).
    #[serde(default = "default_sigma")]
    pub sigma0: f64,
    /// Restart policy after convergence or stagnation.
    #[serde(default)]
    pub restarts: RestartPolicy,
    /// The growth of λ from one large (IPOP or BIPOP-large) run to the next.
    #[serde(default = "default_factor")]
    pub population_factor: f64,
    /// Active covariance update (negative weights for the worse half of each generation).
    #[serde(default = "default_true")]
    pub active: bool,
    /// Bound handling: `project` or `reflect`.
    #[serde(default)]
    pub bounds: BoundHandling,
}

fn default_sigma() -> f64 {
    0.3
}
fn default_true() -> bool {
    true
}
fn default_factor() -> f64 {
    2.0
}

impl Default for CmaesConfig {
    fn default() -> Self {
        CmaesConfig {
            sigma0: default_sigma(),
            restarts: RestartPolicy::default(),
            population_factor: default_factor(),
            active: true,
            bounds: BoundHandling::default(),
        }
    }
}

impl CmaesConfig {
    /// The problem with a setting, if any.
    pub fn check(&self) -> Option<String> {
        if !(self.sigma0.is_finite() && self.sigma0 > 0.0 && self.sigma0 <= 1.0) {
            return Some(format!("sigma0 = {} must be in (0, 1]", self.sigma0));
        }
        if !(self.population_factor.is_finite()
            && self.population_factor >= 1.0
            && self.population_factor <= 10.0)
        {
            return Some(format!(
                "population_factor = {} must be in [1, 10]",
                self.population_factor
            ));
        }
        None
    }

    /// The options of the distribution itself.
    pub fn options(&self) -> CmaOptions {
        CmaOptions {
            active: self.active,
            bounds: self.bounds,
        }
    }
}

/// The options a [`CmaState`] is built with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct CmaOptions {
    pub active: bool,
    pub bounds: BoundHandling,
}

impl CmaOptions {
    /// The form of the local phase and of runs before active updates: passive, reflected.
    pub const PASSIVE: CmaOptions = CmaOptions {
        active: false,
        bounds: BoundHandling::Reflect,
    };
}

/// The periodic reflection of y into [0, 1] (a triangle wave of period 2).
pub fn reflect(y: f64) -> f64 {
    let t = y.rem_euclid(2.0);
    if t > 1.0 {
        2.0 - t
    } else {
        t
    }
}

/// The restart bookkeeping carried from run to run (BIPOP's budgets of its two regimes).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RestartBook {
    /// λ of the first run.
    pub lambda0: usize,
    /// Large-population runs started so far (the first run is not one).
    pub large_runs: u32,
    /// Evaluations spent by finished runs of each regime (the first run counts as small).
    pub small_evals: u64,
    pub large_evals: u64,
    /// Whether the current run belongs to the small regime.
    pub small: bool,
    /// Evaluations the current run has spent, and its limit (0: none).
    pub run_evals: u64,
    pub run_limit: u64,
}

/// The whole state of one CMA-ES run (what a checkpoint stores).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CmaState {
    pub n: usize,
    pub lambda: usize,
    pub mu: usize,
    /// Recombination weights by rank: μ positive ones summing to 1, then (active) λ − μ
    /// non-positive ones.
    pub weights: Vec<f64>,
    pub mueff: f64,
    pub cc: f64,
    pub cs: f64,
    pub c1: f64,
    pub cmu: f64,
    pub damps: f64,
    pub chi_n: f64,
    pub mean: Vec<f64>,
    pub sigma: f64,
    /// Covariance, row-major n×n.
    pub c: Vec<f64>,
    pub pc: Vec<f64>,
    pub ps: Vec<f64>,
    /// Eigenvectors (columns, row-major n×n) and the square roots of the eigenvalues.
    pub b: Vec<f64>,
    pub d: Vec<f64>,
    /// The y samples of the generation in evaluation (same order as the engine's genomes);
    /// the update learns from them, not from their projected or reflected images.
    pub pending: Vec<Vec<f64>>,
    /// Generations in this restart, and the restart count.
    pub iteration: u64,
    pub restarts: u32,
    /// Best cost of each recent generation of this restart (stagnation test).
    pub recent_best: Vec<f64>,
    /// Step-size floor per coordinate (integer genes), 0 elsewhere [unit].
    pub floor: Vec<f64>,
    pub options: CmaOptions,
    pub book: RestartBook,
    /// The bound penalty's weights (with projection).
    pub penalty: BoundPenalty,
}

impl CmaState {
    /// A fresh start at `mean` with population `lambda` (Hansen's default constants; with
    /// active updates, the 2016 tutorial's negative weights and learning rates).
    pub fn start(
        mean: Vec<f64>,
        lambda: usize,
        sigma: f64,
        floor: Vec<f64>,
        restarts: u32,
        options: CmaOptions,
    ) -> Self {
        let n = mean.len();
        let nf = n as f64;
        let lambda = lambda.max(2);
        let mu = lambda / 2;
        let count = if options.active { lambda } else { mu };
        let raw: Vec<f64> = (0..count)
            .map(|i| libm::log((lambda as f64 + 1.0) / 2.0) - libm::log(i as f64 + 1.0))
            .collect();
        let sum: f64 = raw[..mu].iter().sum();
        let mut weights: Vec<f64> = raw.iter().map(|w| w / sum).collect();
        let mueff = 1.0 / weights[..mu].iter().map(|w| w * w).sum::<f64>();
        let cc = (4.0 + mueff / nf) / (nf + 4.0 + 2.0 * mueff / nf);
        let cs = (mueff + 2.0) / (nf + mueff + 5.0);
        let c1 = 2.0 / ((nf + 1.3) * (nf + 1.3) + mueff);
        let cmu = if options.active {
            (1.0 - c1)
                .min(2.0 * (0.25 + mueff + 1.0 / mueff - 2.0) / ((nf + 2.0) * (nf + 2.0) + mueff))
        } else {
            (1.0 - c1).min(2.0 * (mueff - 2.0 + 1.0 / mueff) / ((nf + 2.0) * (nf + 2.0) + mueff))
        };
        if options.active && lambda > mu {
            // scale the negative raw weights so their sum is −min(α_μ⁻, α_μeff⁻, α_posdef⁻)
            let neg = &raw[mu..];
            let neg_sum: f64 = neg.iter().map(|w| w.abs()).sum();
            if neg_sum > 0.0 {
                let mueff_neg = neg_sum * neg_sum / neg.iter().map(|w| w * w).sum::<f64>();
                let alpha_mu = 1.0 + c1 / cmu;
                let alpha_mueff = 1.0 + 2.0 * mueff_neg / (mueff + 2.0);
                let alpha_posdef = (1.0 - c1 - cmu) / (nf * cmu);
                let alpha = alpha_mu.min(alpha_mueff).min(alpha_posdef);
                for (w, r) in weights[mu..].iter_mut().zip(neg) {
                    *w = alpha * r / neg_sum;
                }
            }
        }
        let damps = 1.0 + 2.0 * (0.0_f64).max(((mueff - 1.0) / (nf + 1.0)).sqrt() - 1.0) + cs;
        let chi_n = nf.sqrt() * (1.0 - 1.0 / (4.0 * nf) + 1.0 / (21.0 * nf * nf));
        let mut c = vec![0.0; n * n];
        let mut b = vec![0.0; n * n];
        for i in 0..n {
            c[i * n + i] = 1.0;
            b[i * n + i] = 1.0;
        }
        CmaState {
            n,
            lambda,
            mu,
            weights,
            mueff,
            cc,
            cs,
            c1,
            cmu,
            damps,
            chi_n,
            mean,
            sigma,
            c,
            pc: vec![0.0; n],
            ps: vec![0.0; n],
            b,
            d: vec![1.0; n],
            pending: Vec::new(),
            iteration: 0,
            restarts,
            recent_best: Vec::new(),
            floor,
            options,
            book: RestartBook {
                lambda0: lambda,
                small: true,
                ..RestartBook::default()
            },
            penalty: BoundPenalty {
                mueff,
                lambda,
                ..BoundPenalty::default()
            },
        }
    }

    /// D⁻¹ Bᵀ v, written into `out`: v in the eigenbasis, scaled to unit variance.
    fn whiten(&self, v: &[f64], out: &mut [f64]) {
        let n = self.n;
        for j in 0..n {
            let mut s = 0.0;
            for i in 0..n {
                s += self.b[i * n + j] * v[i];
            }
            out[j] = s / self.d[j];
        }
    }

    /// C^{-1/2} v = B D⁻¹ Bᵀ v, written into `out` (`tmp` holds D⁻¹ Bᵀ v).
    fn inv_sqrt(&self, v: &[f64], tmp: &mut [f64], out: &mut [f64]) {
        let n = self.n;
        self.whiten(v, tmp);
        for i in 0..n {
            let mut s = 0.0;
            for j in 0..n {
                s += self.b[i * n + j] * tmp[j];
            }
            out[i] = s;
        }
    }

    /// ‖C^{-1/2} v‖² = ‖D⁻¹ Bᵀ v‖².
    fn mahalanobis2(&self, v: &[f64]) -> f64 {
        let mut t = vec![0.0; self.n];
        self.whiten(v, &mut t);
        t.iter().map(|x| x * x).sum()
    }

    /// Samples the next λ points: y_k = m + σ B D z_k, z_k ~ N(0, I) from the engine's stream
    /// (seed, generation, k). Returns the unit points to evaluate (projected or reflected).
    pub fn sample(&mut self, seed: u64, generation: u64) -> Vec<Vec<f64>> {
        let n = self.n;
        let mut ys = Vec::with_capacity(self.lambda);
        for k in 0..self.lambda {
            let mut rng = stream(seed, generation, k as u64, P_CMA);
            let z: Vec<f64> = (0..n).map(|_| rng.sample(StandardNormal)).collect();
            let mut y = self.mean.clone();
            for i in 0..n {
                let mut s = 0.0;
                for j in 0..n {
                    s += self.b[i * n + j] * self.d[j] * z[j];
                }
                y[i] += self.sigma * s;
            }
            ys.push(y);
        }
        let image = |v: f64| match self.options.bounds {
            BoundHandling::Reflect => reflect(v),
            BoundHandling::Project => v.clamp(0.0, 1.0),
        };
        let us = ys
            .iter()
            .map(|y| y.iter().map(|&v| image(v)).collect())
            .collect();
        self.pending = ys;
        us
    }

    /// How far a pending sample lies outside the unit box (Σ of squared excess; 0 when
    /// reflecting, where every sample is its own feasible image).
    fn excess(&self, k: usize) -> f64 {
        match self.options.bounds {
            BoundHandling::Reflect => 0.0,
            BoundHandling::Project => self.pending[k]
                .iter()
                .map(|&v| {
                    let e = outside(v);
                    e * e
                })
                .sum(),
        }
    }

    /// Updates the distribution from the evaluations of the pending samples. Returns true
    /// when the run should restart (stagnation, tiny steps, ill conditioning, flat fitness,
    /// or a BIPOP small run's budget spent).
    pub fn update(&mut self, evals: &[Evaluation], cons: &Constraints) -> bool {
        let n = self.n;
        let lambda = self.pending.len().min(evals.len());
        let idx = self.rank(evals, cons, lambda);
        let old = self.mean.clone();
        let mu = self.mu.min(lambda);
        // a generation cut short (the local phase's last, when cache hits left budget over)
        // has fewer than μ samples: renormalise its weights so the mean stays a mean, and
        // learn from no negative weight
        let short = lambda < self.lambda;
        let wsum: f64 = self.weights.iter().take(mu).sum();
        let scale = if short && wsum > 0.0 { 1.0 / wsum } else { 1.0 };
        let mut mean = vec![0.0; n];
        for (w, &k) in self.weights.iter().zip(&idx).take(mu) {
            for i in 0..n {
                mean[i] += w * scale * self.pending[k][i];
            }
        }
        // y_w = (m' − m)/σ
        let yw: Vec<f64> = (0..n).map(|i| (mean[i] - old[i]) / self.sigma).collect();
        let mut tmp = vec![0.0; n];
        let mut cinv_y = vec![0.0; n];
        self.inv_sqrt(&yw, &mut tmp, &mut cinv_y);
        let csn = (self.cs * (2.0 - self.cs) * self.mueff).sqrt();
        for i in 0..n {
            self.ps[i] = (1.0 - self.cs) * self.ps[i] + csn * cinv_y[i];
        }
        let ps_norm = self.ps.iter().map(|x| x * x).sum::<f64>().sqrt();
        self.iteration += 1;
        let denom = (1.0 - libm::pow(1.0 - self.cs, 2.0 * self.iteration as f64)).sqrt();
        let hsig = ps_norm / denom / self.chi_n < 1.4 + 2.0 / (n as f64 + 1.0);
        let ccn = (self.cc * (2.0 - self.cc) * self.mueff).sqrt();
        for i in 0..n {
            self.pc[i] = (1.0 - self.cc) * self.pc[i] + if hsig { ccn * yw[i] } else { 0.0 };
        }
        let dh = if hsig {
            0.0
        } else {
            self.c1 * self.cc * (2.0 - self.cc)
        };
        // the rank-λ terms: (weight, step) by rank; a negative weight is scaled by
        // n / ‖C^{-1/2} y‖² so that its term cannot break positive definiteness
        let ranks = if short {
            mu
        } else {
            self.weights.len().min(lambda)
        };
        let mut terms: Vec<(f64, Vec<f64>)> = Vec::with_capacity(ranks);
        for (&w, &k) in self.weights.iter().zip(&idx).take(ranks) {
            let y: Vec<f64> = (0..n)
                .map(|i| (self.pending[k][i] - old[i]) / self.sigma)
                .collect();
            let w = if w < 0.0 {
                let m2 = self.mahalanobis2(&y);
                if m2 > 0.0 {
                    w * n as f64 / m2
                } else {
                    0.0
                }
            } else {
                w * scale
            };
            terms.push((w, y));
        }
        let wall: f64 = if self.options.active {
            self.weights.iter().take(ranks).map(|w| w * scale).sum()
        } else {
            1.0
        };
        let decay = 1.0 - self.c1 - self.cmu * wall + dh;
        for i in 0..n {
            for j in 0..=i {
                let mut rmu = 0.0;
                for (w, y) in &terms {
                    rmu += w * y[i] * y[j];
                }
                let v =
                    decay * self.c[i * n + j] + self.c1 * self.pc[i] * self.pc[j] + self.cmu * rmu;
                self.c[i * n + j] = v;
                self.c[j * n + i] = v;
            }
        }
        self.sigma *= libm::exp((self.cs / self.damps) * (ps_norm / self.chi_n - 1.0));
        self.mean = mean;
        // integer genes: keep σ·sqrt(C_jj) at or above the floor
        for j in 0..n {
            let f = self.floor[j];
            if f > 0.0 && self.sigma * self.c[j * n + j].sqrt() < f {
                let r = f / self.sigma;
                self.c[j * n + j] = r * r;
            }
        }
        self.decompose();
        self.stalled(evals, &idx, lambda)
    }

    /// The ranks of the first `lambda` samples, best first: a serial stable sort by the
    /// engine's comparison (with projection, of the costs plus the bound penalty, whose
    /// weights this generation updates); ties to the sample nearer the box, then to the lower
    /// index.
    fn rank(&mut self, evals: &[Evaluation], cons: &Constraints, lambda: usize) -> Vec<usize> {
        let ranked: Vec<Evaluation> = match self.options.bounds {
            BoundHandling::Reflect => Vec::new(),
            BoundHandling::Project => {
                self.penalty
                    .update(&evals[..lambda], &self.mean, self.sigma, &self.c);
                (0..lambda)
                    .map(|k| Evaluation {
                        cost: evals[k].cost + self.penalty.of(&self.pending[k]),
                        violation: evals[k].violation,
                        ..Evaluation::feasible(0.0)
                    })
                    .collect()
            }
        };
        let keys = if ranked.is_empty() { evals } else { &ranked };
        let mut idx: Vec<usize> = (0..lambda).collect();
        idx.sort_by(|&a, &b| {
            if better(cons, &keys[a], &keys[b]) {
                std::cmp::Ordering::Less
            } else if better(cons, &keys[b], &keys[a]) {
                std::cmp::Ordering::Greater
            } else {
                self.excess(a).total_cmp(&self.excess(b))
            }
        });
        idx
    }

    /// The restart tests after an update from the ranked generation `idx`: stagnation, tiny
    /// steps, ill conditioning, flat fitness, or a BIPOP small run's budget spent.
    fn stalled(&mut self, evals: &[Evaluation], idx: &[usize], lambda: usize) -> bool {
        let n = self.n;
        self.book.run_evals += lambda as u64;
        let best = evals[idx[0]].cost;
        let worst = evals[idx[lambda - 1]].cost;
        self.recent_best.push(best);
        let window = 10 + (30 * n).div_ceil(self.lambda);
        if self.recent_best.len() > window {
            self.recent_best.remove(0);
        }
        let stagnant = self.recent_best.len() >= window && {
            let (lo, hi) = self
                .recent_best
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
                    (a.min(x), b.max(x))
                });
            hi - lo <= 1e-12 * lo.abs().max(1e-12)
        };
        let dmax = self.d.iter().copied().fold(0.0, f64::max);
        let dmin = self.d.iter().copied().fold(f64::INFINITY, f64::min);
        let tiny = self.sigma * dmax < 1e-12;
        let ill = dmin <= 0.0 || (dmax / dmin) * (dmax / dmin) > 1e14;
        let flat = best == worst && lambda > 1 && best.is_finite();
        let spent = self.book.run_limit > 0 && self.book.run_evals >= self.book.run_limit;
        !self.sigma.is_finite() || stagnant || tiny || ill || flat || spent
    }

    /// Replaces the covariance (row-major n×n, symmetric positive definite) and recomputes
    /// its eigendecomposition; for a start from a known spread.
    pub fn set_covariance(&mut self, c: Vec<f64>) {
        debug_assert_eq!(c.len(), self.n * self.n);
        self.c = c;
        self.decompose();
    }

    /// B and D from C (symmetric eigendecomposition; eigenvalues floored at 0).
    fn decompose(&mut self) {
        let n = self.n;
        let m = DMatrix::from_row_slice(n, n, &self.c);
        let e = SymmetricEigen::new(m);
        for j in 0..n {
            self.d[j] = e.eigenvalues[j].max(0.0).sqrt();
            for i in 0..n {
                self.b[i * n + j] = e.eigenvectors[(i, j)];
            }
        }
    }

    /// The next run after this one stalled: a uniform random mean from its own stream, C = I,
    /// and (IPOP) λ × factor with σ0, or (BIPOP) the regime that has spent fewer
    /// evaluations: a large run with λ0 × factor^k and σ0, or a small run with
    /// λ0 × (factor^k)^{U²}, σ0 × 10^{−2U'} and at most half the large runs' evaluations.
    pub fn restart(&self, cfg: &CmaesConfig, seed: u64, generation: u64) -> CmaState {
        let mut rng = stream(seed, generation, self.restarts as u64 + 1, P_RESTART);
        let mean: Vec<f64> = (0..self.n).map(|_| rng.gen()).collect();
        let mut book = self.book.clone();
        if book.small {
            book.small_evals += book.run_evals;
        } else {
            book.large_evals += book.run_evals;
        }
        book.run_evals = 0;
        book.run_limit = 0;
        let f = cfg.population_factor;
        let (lambda, sigma) = match cfg.restarts {
            RestartPolicy::Bipop if book.small_evals < book.large_evals => {
                let (u, v): (f64, f64) = (rng.gen(), rng.gen());
                book.small = true;
                let grow = libm::pow(f, book.large_runs as f64 * u * u);
                let lambda = ((book.lambda0 as f64 * grow).floor() as usize).max(2);
                book.run_limit = (book.large_evals / 2).max(lambda as u64);
                (lambda, cfg.sigma0 * libm::pow(10.0, -2.0 * v))
            }
            RestartPolicy::Bipop => {
                book.small = false;
                book.large_runs += 1;
                let grow = libm::pow(f, book.large_runs as f64);
                ((book.lambda0 as f64 * grow).round() as usize, cfg.sigma0)
            }
            _ => {
                book.small = false;
                (((self.lambda as f64) * f).round() as usize, cfg.sigma0)
            }
        };
        let mut next = CmaState::start(
            mean,
            lambda,
            sigma,
            self.floor.clone(),
            self.restarts + 1,
            self.options,
        );
        next.book = book;
        next
    }
}

/// Hansen's default population 4 + ⌊3 ln n⌋.
pub fn default_lambda(n: usize) -> usize {
    4 + (3.0 * libm::log(n.max(1) as f64)).floor() as usize
}

/// The step-size floor of each free gene in unit coordinates: half a step of an integer
/// gene, 0 for a real one.
pub fn integer_floor(gen: &Generation) -> Vec<f64> {
    gen.free
        .iter()
        .map(|&j| match gen.genes.genes[j].kind {
            GeneKind::Integer { lo, hi } => 0.5 / ((hi - lo + 1) as f64),
            _ => 0.0,
        })
        .collect()
}

/// CMA-ES as an algorithm of the executor: generation 0 (the executor's initial design) sets
/// the first mean by weighted recombination of its best half; later generations update the
/// distribution, and a stalled distribution restarts by the configured policy (BIPOP or
/// IPOP). Returns the state to keep and the next generation's unit points.
pub fn breed(
    cfg: &CmaesConfig,
    state: Option<CmaState>,
    gen: &Generation,
) -> (CmaState, Vec<Vec<f64>>) {
    let c = gen.constraints;
    let mut st = match state {
        Some(mut st) => {
            let restart = st.update(gen.evals, &c);
            if restart && cfg.restarts != RestartPolicy::None {
                st = st.restart(cfg, gen.seed, gen.next);
            }
            st
        }
        None => {
            let rank = gen.ranking();
            let n0 = rank.len();
            let mut st = CmaState::start(
                vec![0.5; gen.free.len()],
                gen.population,
                cfg.sigma0,
                integer_floor(gen),
                0,
                cfg.options(),
            );
            let mu = st.mu.min(n0);
            let mut mean = vec![0.0; gen.free.len()];
            let wsum: f64 = st.weights.iter().take(mu).sum();
            for (w, &i) in st.weights.iter().zip(&rank).take(mu) {
                let u = gen.units(&gen.genomes[i]);
                for (m, x) in mean.iter_mut().zip(&u) {
                    *m += w / wsum * x;
                }
            }
            st.mean = mean;
            st
        }
    };
    let units = st.sample(gen.seed, gen.next);
    (st, units)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reflection_is_periodic_and_keeps_the_bounds_reachable() {
        assert_eq!(reflect(0.3), 0.3);
        assert_eq!(reflect(1.0), 1.0);
        assert_eq!(reflect(0.0), 0.0);
        assert!((reflect(1.2) - 0.8).abs() < 1e-15);
        assert!((reflect(-0.2) - 0.2).abs() < 1e-15);
        assert!((reflect(2.3) - 0.3).abs() < 1e-15);
    }

    #[test]
    fn active_weights_follow_the_tutorial() {
        for n in [2, 5, 10, 40] {
            for lambda in [default_lambda(n), 4 * default_lambda(n), 101] {
                let s = CmaState::start(
                    vec![0.5; n],
                    lambda,
                    0.3,
                    vec![0.0; n],
                    0,
                    CmaesConfig::default().options(),
                );
                assert_eq!(s.weights.len(), s.lambda);
                let pos: f64 = s.weights[..s.mu].iter().sum();
                let neg: f64 = s.weights[s.mu..].iter().sum();
                assert!((pos - 1.0).abs() < 1e-12, "n {n} λ {lambda}: Σw⁺ = {pos}");
                assert!(s.weights.windows(2).all(|w| w[0] >= w[1]));
                assert!(s.weights[s.mu..].iter().all(|&w| w <= 0.0));
                // Σ|w⁻| = min(1 + c1/cμ, 1 + 2μ⁻/(μ + 2), (1 − c1 − cμ)/(n cμ))
                let posdef = (1.0 - s.c1 - s.cmu) / (n as f64 * s.cmu);
                let decay = 1.0 + s.c1 / s.cmu;
                assert!(-neg <= posdef * (1.0 + 1e-12) && -neg <= decay * (1.0 + 1e-12));
                // the worse half learns, unless cμ = 1 − c1 leaves no room (tiny n, huge λ)
                if s.c1 + s.cmu < 1.0 - 1e-9 {
                    assert!(neg < 0.0, "n {n} λ {lambda}: Σw⁻ = {neg}");
                }
            }
        }
    }

    #[test]
    fn default_weights_sum_to_one_and_decrease() {
        let s = CmaState::start(
            vec![0.5; 10],
            default_lambda(10),
            0.3,
            vec![0.0; 10],
            0,
            CmaOptions::PASSIVE,
        );
        assert_eq!(s.lambda, 10);
        assert!((s.weights.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert!(s.weights.windows(2).all(|w| w[0] > w[1]));
        assert!(s.mueff > 1.0 && s.mueff < s.mu as f64);
    }
}
