//! SHADE: success-history based adaptive differential evolution (Tanabe & Fukunaga, IEEE CEC
//! 2013). current-to-pbest/1 mutation with an external archive, binomial crossover, and
//! memories of successful F and CR (weighted Lehmer mean for F, weighted mean for CR, weights
//! by the improvement). Works on the free genes in unit coordinates; a mutant outside [0, 1]
//! is set halfway between its parent and the bound, as in the paper.
//!
//! In the engine's terms a generation is the batch of trial vectors; the algorithm keeps the
//! parent population and their evaluations, and selection happens when the trials are told.

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::core::{better, stream, Constraints, Evaluation, Generation};

const P_SHADE: u64 = 0x0005_AADE_0001;
const P_ARCHIVE: u64 = 0x0005_AADE_0002;

/// Settings of the SHADE engine (`[ga] algorithm = { kind = "shade", ... }`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShadeConfig {
    /// Size H of the F and CR memories.
    #[serde(default = "default_memory")]
    pub memory: usize,
    /// Largest p of current-to-pbest (p is drawn from [2/NP, p_max] per individual).
    #[serde(default = "default_p_max")]
    pub p_max: f64,
    /// Archive size as a multiple of the population.
    #[serde(default = "default_archive")]
    pub archive_rate: f64,
}

fn default_memory() -> usize {
    10
}
fn default_p_max() -> f64 {
    0.2
}
fn default_archive() -> f64 {
    1.0
}

impl Default for ShadeConfig {
    fn default() -> Self {
        ShadeConfig {
            memory: default_memory(),
            p_max: default_p_max(),
            archive_rate: default_archive(),
        }
    }
}

impl ShadeConfig {
    /// The problem with a setting, if any.
    pub fn check(&self) -> Option<String> {
        if self.memory == 0 {
            return Some("memory must be >= 1".into());
        }
        if !(self.p_max > 0.0 && self.p_max <= 1.0) {
            return Some(format!("p_max = {} must be in (0, 1]", self.p_max));
        }
        if !(self.archive_rate.is_finite() && self.archive_rate >= 0.0) {
            return Some(format!("archive_rate = {} must be >= 0", self.archive_rate));
        }
        None
    }
}

/// The whole SHADE state (what a checkpoint stores).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShadeState {
    /// Parents in unit coordinates, with their evaluations (empty before generation 0 is told).
    pub parents: Vec<Vec<f64>>,
    pub parent_evals: Vec<Evaluation>,
    pub archive: Vec<Vec<f64>>,
    pub m_cr: Vec<f64>,
    pub m_f: Vec<f64>,
    /// Next memory slot to overwrite.
    pub k: usize,
    /// F and CR of the trials in evaluation.
    pub f: Vec<f64>,
    pub cr: Vec<f64>,
}

impl ShadeState {
    pub fn new(cfg: &ShadeConfig) -> Self {
        ShadeState {
            parents: Vec::new(),
            parent_evals: Vec::new(),
            archive: Vec::new(),
            m_cr: vec![0.5; cfg.memory],
            m_f: vec![0.5; cfg.memory],
            k: 0,
            f: Vec::new(),
            cr: Vec::new(),
        }
    }

    /// Takes the evaluated batch (the initial population, or the trials of the last
    /// generation), selects, adapts the memories and returns the next trials.
    #[allow(clippy::too_many_arguments)]
    pub fn next(
        &mut self,
        cfg: &ShadeConfig,
        cons: &Constraints,
        units: Vec<Vec<f64>>,
        evals: &[Evaluation],
        seed: u64,
        generation: u64,
    ) -> Vec<Vec<f64>> {
        let np = units.len();
        if self.parents.is_empty() {
            self.parents = units;
            self.parent_evals = evals.to_vec();
        } else {
            // selection, in index order; a trial at least as good replaces its parent
            let (mut s_cr, mut s_f, mut w) = (Vec::new(), Vec::new(), Vec::new());
            for i in 0..np.min(self.parents.len()) {
                let (old, new) = (&self.parent_evals[i], &evals[i]);
                if !better(cons, old, new) {
                    if better(cons, new, old) {
                        let gain = if old.is_feasible() && new.is_feasible() {
                            (old.cost - new.cost).abs()
                        } else {
                            (old.violation - new.violation).abs()
                        };
                        s_cr.push(self.cr[i]);
                        s_f.push(self.f[i]);
                        w.push(if gain.is_finite() { gain } else { 1.0 });
                        self.archive.push(self.parents[i].clone());
                    }
                    self.parents[i] = units[i].clone();
                    self.parent_evals[i] = new.clone();
                }
            }
            let cap = ((np as f64) * cfg.archive_rate).round() as usize;
            let mut rng = stream(seed, generation, 0, P_ARCHIVE);
            while self.archive.len() > cap {
                let j = rng.gen_range(0..self.archive.len());
                self.archive.swap_remove(j);
            }
            let total: f64 = w.iter().sum();
            if !s_f.is_empty() && total > 0.0 {
                let (mut num, mut den, mut cr) = (0.0, 0.0, 0.0);
                for ((f, c), wi) in s_f.iter().zip(&s_cr).zip(&w) {
                    let wk = wi / total;
                    num += wk * f * f;
                    den += wk * f;
                    cr += wk * c;
                }
                let h = self.m_f.len();
                self.m_f[self.k] = if den > 0.0 { num / den } else { 0.5 };
                self.m_cr[self.k] = cr;
                self.k = (self.k + 1) % h;
            }
        }
        self.trials(cfg, cons, seed, generation)
    }

    fn trials(
        &mut self,
        cfg: &ShadeConfig,
        cons: &Constraints,
        seed: u64,
        generation: u64,
    ) -> Vec<Vec<f64>> {
        let np = self.parents.len();
        let n = self.parents.first().map_or(0, |p| p.len());
        // rank the parents once (serial, ties to the lower index)
        let mut rank: Vec<usize> = (0..np).collect();
        rank.sort_by(|&a, &b| {
            if better(cons, &self.parent_evals[a], &self.parent_evals[b]) {
                std::cmp::Ordering::Less
            } else if better(cons, &self.parent_evals[b], &self.parent_evals[a]) {
                std::cmp::Ordering::Greater
            } else {
                std::cmp::Ordering::Equal
            }
        });
        self.f = vec![0.0; np];
        self.cr = vec![0.0; np];
        let mut out = Vec::with_capacity(np);
        for i in 0..np {
            let mut rng = stream(seed, generation, i as u64, P_SHADE);
            let r = rng.gen_range(0..self.m_f.len());
            let cr = (self.m_cr[r] + 0.1 * normal(&mut rng)).clamp(0.0, 1.0);
            let mut f = 0.0;
            // Cauchy(M_F, 0.1): regenerate while <= 0, truncate at 1 (bounded tries)
            for _ in 0..100 {
                let u: f64 = rng.gen();
                f = self.m_f[r] + 0.1 * libm::tan(std::f64::consts::PI * (u - 0.5));
                if f > 0.0 {
                    break;
                }
            }
            let f = if f > 0.0 { f.min(1.0) } else { 0.5 };
            self.f[i] = f;
            self.cr[i] = cr;
            let p_min = 2.0 / np as f64;
            let p = if cfg.p_max > p_min {
                rng.gen_range(p_min..=cfg.p_max)
            } else {
                p_min
            };
            let top = ((p * np as f64).round() as usize).clamp(1, np);
            let pbest = rank[rng.gen_range(0..top)];
            let r1 = pick(&mut rng, np, &[i]);
            let pool = np + self.archive.len();
            let r2 = pick(&mut rng, pool, &[i, r1]);
            let x = &self.parents[i];
            let xr2 = if r2 < np {
                &self.parents[r2]
            } else {
                &self.archive[r2 - np]
            };
            let jrand = rng.gen_range(0..n.max(1));
            let mut u = x.clone();
            for j in 0..n {
                let take = j == jrand || rng.gen::<f64>() < cr;
                if take {
                    let mut v = x[j]
                        + f * (self.parents[pbest][j] - x[j])
                        + f * (self.parents[r1][j] - xr2[j]);
                    if v < 0.0 {
                        v = 0.5 * x[j];
                    } else if v > 1.0 {
                        v = 0.5 * (1.0 + x[j]);
                    }
                    u[j] = v;
                }
            }
            out.push(u);
        }
        out
    }
}

/// A standard normal draw by Box–Muller from two uniforms (libm, so the bits are portable).
fn normal<R: Rng>(rng: &mut R) -> f64 {
    let u1: f64 = rng.gen::<f64>().max(1e-300);
    let u2: f64 = rng.gen();
    libm::sqrt(-2.0 * libm::log(u1)) * libm::cos(2.0 * std::f64::consts::PI * u2)
}

/// A uniform index in [0, n) not in `avoid` (or any index when none is left).
fn pick<R: Rng>(rng: &mut R, n: usize, avoid: &[usize]) -> usize {
    if n <= avoid.len() {
        return rng.gen_range(0..n.max(1));
    }
    loop {
        let k = rng.gen_range(0..n);
        if !avoid.contains(&k) {
            return k;
        }
    }
}

/// SHADE as an algorithm of the executor: selection between parents and the told trials,
/// memory update, new trials. Returns the state to keep and the trials' unit points.
pub fn breed(
    cfg: &ShadeConfig,
    state: Option<ShadeState>,
    gen: &Generation,
) -> (ShadeState, Vec<Vec<f64>>) {
    let mut st = state.unwrap_or_else(|| ShadeState::new(cfg));
    let trials = st.next(
        cfg,
        &gen.constraints,
        gen.all_units(),
        gen.evals,
        gen.seed,
        gen.next,
    );
    (st, trials)
}
