//! CMA-ES with IPOP restarts (Hansen, "The CMA Evolution Strategy: A Tutorial", 2016; Auger &
//! Hansen 2005 for IPOP): weighted recombination, cumulative step-size adaptation, rank-one
//! and rank-μ covariance updates, restarts with a doubled population until the budget is spent.
//!
//! It works on the free genes in unit coordinates (log genes already in log space). Bounds are
//! handled by a boundary transformation: the search point y ∈ ℝⁿ is evaluated at the periodic
//! reflection u = r(y) ∈ [0, 1]ⁿ, so every sample is feasible and an optimum on a bound stays
//! reachable. Integer genes keep a floor on their step size. All randomness comes from the
//! engine's streams (seed, generation, index, purpose), and the eigendecomposition is
//! nalgebra's, so runs are bit-for-bit reproducible and resumable.

use nalgebra::{DMatrix, SymmetricEigen};
use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use super::engine::{better, stream, AlgoState, Constraints, Engine, Evaluation};
use super::genes::GeneKind;

const P_CMA: u64 = 0xC3A5_0001;
const P_RESTART: u64 = 0xC3A5_0002;

/// Settings of the CMA-ES engine (`[ga] algorithm = { kind = "cmaes", ... }`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CmaesConfig {
    /// Initial step size in unit coordinates (each gene's range is 1).
    #[serde(default = "default_sigma")]
    pub sigma0: f64,
    /// IPOP restarts: each multiplies λ by this factor (0 restarts when `ipop = false`).
    #[serde(default = "default_true")]
    pub ipop: bool,
    #[serde(default = "default_factor")]
    pub population_factor: f64,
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
            ipop: true,
            population_factor: default_factor(),
        }
    }
}

impl CmaesConfig {
    /// The problem with a setting, if any.
    pub fn check(&self) -> Option<String> {
        if !(self.sigma0.is_finite() && self.sigma0 > 0.0 && self.sigma0 <= 1.0) {
            return Some(format!("sigma0 = {} must be in (0, 1]", self.sigma0));
        }
        if !(self.population_factor.is_finite() && self.population_factor >= 1.0) {
            return Some(format!(
                "population_factor = {} must be >= 1",
                self.population_factor
            ));
        }
        None
    }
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

/// The whole state of one CMA-ES run (what a checkpoint stores).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CmaState {
    pub n: usize,
    pub lambda: usize,
    pub mu: usize,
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
    /// The y samples of the generation in evaluation (same order as the engine's genomes).
    pub pending: Vec<Vec<f64>>,
    /// Generations in this restart, and the restart count.
    pub iteration: u64,
    pub restarts: u32,
    /// Best cost of each recent generation of this restart (stagnation test).
    pub recent_best: Vec<f64>,
    /// Step-size floor per coordinate (integer genes), 0 elsewhere [unit].
    pub floor: Vec<f64>,
}

impl CmaState {
    /// A fresh start at `mean` with population `lambda` (Hansen's default constants).
    pub fn start(
        mean: Vec<f64>,
        lambda: usize,
        sigma: f64,
        floor: Vec<f64>,
        restarts: u32,
    ) -> Self {
        let n = mean.len();
        let nf = n as f64;
        let lambda = lambda.max(2);
        let mu = lambda / 2;
        let raw: Vec<f64> = (0..mu)
            .map(|i| libm::log((lambda as f64 + 1.0) / 2.0) - libm::log(i as f64 + 1.0))
            .collect();
        let sum: f64 = raw.iter().sum();
        let weights: Vec<f64> = raw.iter().map(|w| w / sum).collect();
        let mueff = 1.0 / weights.iter().map(|w| w * w).sum::<f64>();
        let cc = (4.0 + mueff / nf) / (nf + 4.0 + 2.0 * mueff / nf);
        let cs = (mueff + 2.0) / (nf + mueff + 5.0);
        let c1 = 2.0 / ((nf + 1.3) * (nf + 1.3) + mueff);
        let cmu =
            (1.0 - c1).min(2.0 * (mueff - 2.0 + 1.0 / mueff) / ((nf + 2.0) * (nf + 2.0) + mueff));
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
        }
    }

    /// Samples the next λ points: y_k = m + σ B D z_k, z_k ~ N(0, I) from the engine's stream
    /// (seed, generation, k). Returns the reflected unit points to evaluate.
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
        let us = ys
            .iter()
            .map(|y| y.iter().map(|&v| reflect(v)).collect())
            .collect();
        self.pending = ys;
        us
    }

    /// Updates the distribution from the evaluations of the pending samples. Returns true
    /// when the run should restart (stagnation, tiny steps, ill conditioning, flat fitness).
    pub fn update(&mut self, evals: &[Evaluation], cons: &Constraints) -> bool {
        let n = self.n;
        let lambda = self.pending.len().min(evals.len());
        // rank: serial stable sort by the engine's comparison, ties to the lower index
        let mut idx: Vec<usize> = (0..lambda).collect();
        idx.sort_by(|&a, &b| {
            if better(cons, &evals[a], &evals[b]) {
                std::cmp::Ordering::Less
            } else if better(cons, &evals[b], &evals[a]) {
                std::cmp::Ordering::Greater
            } else {
                std::cmp::Ordering::Equal
            }
        });
        let old = self.mean.clone();
        let mu = self.mu.min(lambda);
        // a generation cut short (the local phase's last, when cache hits left budget over)
        // has fewer than μ samples: renormalise its weights so the mean stays a mean
        let wsum: f64 = self.weights.iter().take(mu).sum();
        let scale = if lambda < self.lambda && wsum > 0.0 {
            1.0 / wsum
        } else {
            1.0
        };
        let mut mean = vec![0.0; n];
        for (w, &k) in self.weights.iter().zip(&idx).take(mu) {
            for i in 0..n {
                mean[i] += w * scale * self.pending[k][i];
            }
        }
        // y_w = (m' − m)/σ ; C^{-1/2} y_w = B D^{-1} Bᵀ y_w
        let yw: Vec<f64> = (0..n).map(|i| (mean[i] - old[i]) / self.sigma).collect();
        let mut bt_y = vec![0.0; n];
        for j in 0..n {
            let mut s = 0.0;
            for i in 0..n {
                s += self.b[i * n + j] * yw[i];
            }
            bt_y[j] = s / self.d[j];
        }
        let mut cinv_y = vec![0.0; n];
        for i in 0..n {
            let mut s = 0.0;
            for j in 0..n {
                s += self.b[i * n + j] * bt_y[j];
            }
            cinv_y[i] = s;
        }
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
        for i in 0..n {
            for j in 0..=i {
                let mut rmu = 0.0;
                for (w, &k) in self.weights.iter().zip(&idx).take(mu) {
                    let yi = (self.pending[k][i] - old[i]) / self.sigma;
                    let yj = (self.pending[k][j] - old[j]) / self.sigma;
                    rmu += w * scale * yi * yj;
                }
                let v = (1.0 - self.c1 - self.cmu + dh) * self.c[i * n + j]
                    + self.c1 * self.pc[i] * self.pc[j]
                    + self.cmu * rmu;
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
        // restart tests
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
        !self.sigma.is_finite() || stagnant || tiny || ill || flat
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

    /// The IPOP restart: λ × factor, a uniform random mean from its own stream, σ0, C = I.
    pub fn restart(&self, cfg: &CmaesConfig, seed: u64, generation: u64) -> CmaState {
        let mut rng = stream(seed, generation, self.restarts as u64 + 1, P_RESTART);
        let mean: Vec<f64> = (0..self.n).map(|_| rng.gen()).collect();
        let lambda = ((self.lambda as f64) * cfg.population_factor).round() as usize;
        CmaState::start(
            mean,
            lambda,
            cfg.sigma0,
            self.floor.clone(),
            self.restarts + 1,
        )
    }
}

/// Hansen's default population 4 + ⌊3 ln n⌋.
pub fn default_lambda(n: usize) -> usize {
    4 + (3.0 * libm::log(n.max(1) as f64)).floor() as usize
}

impl Engine {
    /// The step-size floor of each free gene in unit coordinates: half a step of an integer
    /// gene, 0 for a real one.
    pub(super) fn integer_floor(&self) -> Vec<f64> {
        self.free
            .iter()
            .map(|&j| match self.genes.genes[j].kind {
                GeneKind::Integer { lo, hi } => 0.5 / ((hi - lo + 1) as f64),
                _ => 0.0,
            })
            .collect()
    }

    /// CMA-ES: generation 0 (the GA's initial design) sets the first mean by weighted
    /// recombination of its best half; later generations update the distribution, and a
    /// stalled distribution restarts with a larger population (IPOP).
    pub(super) fn breed_cmaes(&mut self, cfg: &CmaesConfig) {
        let seed = self.state.seed;
        let gen_next = self.state.generation + 1;
        let c = self.config.constraints;
        let floor = self.integer_floor();
        let mut st = match std::mem::take(&mut self.state.algo) {
            AlgoState::Cmaes(mut st) => {
                let restart = st.update(&self.state.evals, &c);
                if restart && cfg.ipop {
                    st = st.restart(cfg, seed, gen_next);
                }
                st
            }
            _ => {
                let rank = self.ranking();
                let n0 = rank.len();
                let lambda = self.config.population;
                let mut st =
                    CmaState::start(vec![0.5; self.free.len()], lambda, cfg.sigma0, floor, 0);
                let mu = st.mu.min(n0);
                let mut mean = vec![0.0; self.free.len()];
                let wsum: f64 = st.weights.iter().take(mu).sum();
                for (w, &i) in st.weights.iter().zip(&rank).take(mu) {
                    let u = self.units(&self.state.genomes[i]);
                    for (m, x) in mean.iter_mut().zip(&u) {
                        *m += w / wsum * x;
                    }
                }
                st.mean = mean;
                st
            }
        };
        let units = st.sample(seed, gen_next);
        self.state.algo = AlgoState::Cmaes(st);
        self.next_generation(units);
    }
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
    fn default_weights_sum_to_one_and_decrease() {
        let s = CmaState::start(vec![0.5; 10], default_lambda(10), 0.3, vec![0.0; 10], 0);
        assert_eq!(s.lambda, 10);
        assert!((s.weights.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert!(s.weights.windows(2).all(|w| w[0] > w[1]));
        assert!(s.mueff > 1.0 && s.mueff < s.mu as f64);
    }
}
