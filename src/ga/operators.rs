//! Variation and selection operators, each chosen in config by a tagged enum.
//!
//! Crossover and mutation act on unit coordinates of the free genes and report which genes they
//! touched, so that untouched genes keep their phenotype value bit for bit.
//!
//! # References
//! - K. Deb, R. B. Agrawal, "Simulated binary crossover for continuous search space",
//!   Complex Systems 9 (1995) 115–148 (SBX); K. Deb, M. Goyal, "A combined genetic adaptive
//!   search (GeneAS)", Computer Science and Informatics 26 (1996) 30–45 (polynomial mutation).
//! - L. J. Eshelman, J. D. Schaffer, "Real-coded genetic algorithms and interval-schemata",
//!   FOGA 2 (1993) (BLX-α).

use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

/// Parent selection.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Selection {
    /// Best of `size` uniformly drawn individuals.
    Tournament { size: usize },
}

impl Default for Selection {
    fn default() -> Self {
        Selection::Tournament { size: 3 }
    }
}

/// Recombination of two parents into two children.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Crossover {
    /// Simulated binary crossover with distribution index `eta`; each gene crosses with p = 0.5.
    Sbx { probability: f64, eta: f64 },
    /// Blend crossover: each child gene uniform in [min − α d, max + α d].
    Blx { probability: f64, alpha: f64 },
}

impl Default for Crossover {
    fn default() -> Self {
        Crossover::Sbx {
            probability: 0.9,
            eta: 15.0,
        }
    }
}

/// Per-gene mutation; `rate` defaults to 1 / (number of free genes).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Mutation {
    /// Bounded polynomial mutation with distribution index `eta`.
    Polynomial {
        eta: f64,
        #[serde(default)]
        rate: Option<f64>,
    },
    /// Gaussian step with standard deviation `sigma` in unit coordinates (fraction of range).
    Gaussian {
        sigma: f64,
        #[serde(default)]
        rate: Option<f64>,
    },
    /// Self-adaptive Gaussian ([`super::genetic`]): every individual carries its own step,
    /// starting at `sigma0`; children inherit their parents' geometric mean times
    /// exp(N(0, 1)/√n). `rate` (default 1: every free gene) is the share of genes it moves.
    SelfAdaptive {
        #[serde(default = "default_sigma0")]
        sigma0: f64,
        #[serde(default)]
        rate: Option<f64>,
    },
}

fn default_sigma0() -> f64 {
    0.1
}

impl Default for Mutation {
    fn default() -> Self {
        Mutation::Polynomial {
            eta: 20.0,
            rate: None,
        }
    }
}

impl Crossover {
    /// Validation message, if any.
    pub fn check(&self) -> Option<String> {
        let (p, x, name) = match *self {
            Crossover::Sbx { probability, eta } => (probability, eta, "eta"),
            Crossover::Blx { probability, alpha } => (probability, alpha, "alpha"),
        };
        if !(0.0..=1.0).contains(&p) {
            return Some(format!("crossover probability {p} outside [0, 1]"));
        }
        if !(x.is_finite() && x >= 0.0) {
            return Some(format!("crossover {name} = {x} must be >= 0"));
        }
        None
    }

    /// Recombines unit vectors `a`, `b` in place; `touched[i]` is set for genes that changed.
    pub fn apply<R: Rng>(
        &self,
        rng: &mut R,
        a: &mut [f64],
        b: &mut [f64],
        touched_a: &mut [bool],
        touched_b: &mut [bool],
    ) {
        let n = a.len();
        match *self {
            Crossover::Sbx { probability, eta } => {
                if rng.gen::<f64>() >= probability {
                    return;
                }
                for i in 0..n {
                    if rng.gen::<f64>() >= 0.5 {
                        continue;
                    }
                    let (x1, x2) = (a[i].min(b[i]), a[i].max(b[i]));
                    let r: f64 = rng.gen();
                    if x2 - x1 < 1e-14 {
                        continue;
                    }
                    // bounded SBX (Deb & Agrawal) on [0, 1]
                    let child = |beta_bound: f64| {
                        let alpha = 2.0 - libm::pow(beta_bound, -(eta + 1.0));
                        if r <= 1.0 / alpha {
                            libm::pow(r * alpha, 1.0 / (eta + 1.0))
                        } else {
                            libm::pow(1.0 / (2.0 - r * alpha), 1.0 / (eta + 1.0))
                        }
                    };
                    let d = x2 - x1;
                    let b1 = child(1.0 + 2.0 * x1 / d);
                    let b2 = child(1.0 + 2.0 * (1.0 - x2) / d);
                    let c1 = (0.5 * ((x1 + x2) - b1 * d)).clamp(0.0, 1.0);
                    let c2 = (0.5 * ((x1 + x2) + b2 * d)).clamp(0.0, 1.0);
                    let swap = rng.gen::<bool>();
                    let (ca, cb) = if swap { (c2, c1) } else { (c1, c2) };
                    a[i] = ca;
                    b[i] = cb;
                    touched_a[i] = true;
                    touched_b[i] = true;
                }
            }
            Crossover::Blx { probability, alpha } => {
                if rng.gen::<f64>() >= probability {
                    return;
                }
                for i in 0..n {
                    let (lo, hi) = (a[i].min(b[i]), a[i].max(b[i]));
                    let d = hi - lo;
                    let (l, h) = ((lo - alpha * d).max(0.0), (hi + alpha * d).min(1.0));
                    a[i] = l + rng.gen::<f64>() * (h - l);
                    b[i] = l + rng.gen::<f64>() * (h - l);
                    touched_a[i] = true;
                    touched_b[i] = true;
                }
            }
        }
    }
}

impl Mutation {
    /// Validation message, if any.
    pub fn check(&self) -> Option<String> {
        let (x, rate) = match *self {
            Mutation::Polynomial { eta, rate } => (eta, rate),
            Mutation::Gaussian { sigma, rate } => (sigma, rate),
            Mutation::SelfAdaptive { sigma0, rate } => {
                if !(sigma0 > 0.0 && sigma0 <= 1.0) {
                    return Some(format!("mutation sigma0 = {sigma0} must be in (0, 1]"));
                }
                (sigma0, rate)
            }
        };
        if !(x.is_finite() && x >= 0.0) {
            return Some(format!("mutation parameter {x} must be finite and >= 0"));
        }
        if let Some(r) = rate {
            if !(0.0..=1.0).contains(&r) {
                return Some(format!("mutation rate {r} outside [0, 1]"));
            }
        }
        None
    }

    /// Mutates unit vector `u` in place with an individual's own step `sigma` (the
    /// self-adaptive kind; the other kinds ignore `sigma`).
    pub fn apply_with_sigma<R: Rng>(
        &self,
        rng: &mut R,
        u: &mut [f64],
        touched: &mut [bool],
        sigma: f64,
    ) {
        match *self {
            Mutation::SelfAdaptive { rate, .. } => {
                let p = rate.unwrap_or(1.0);
                for i in 0..u.len() {
                    if p < 1.0 && rng.gen::<f64>() >= p {
                        continue;
                    }
                    let z: f64 = rng.sample(StandardNormal);
                    u[i] = (u[i] + sigma * z).clamp(0.0, 1.0);
                    touched[i] = true;
                }
            }
            _ => self.apply(rng, u, touched),
        }
    }

    /// Mutates unit vector `u` in place, marking touched genes.
    pub fn apply<R: Rng>(&self, rng: &mut R, u: &mut [f64], touched: &mut [bool]) {
        let n = u.len();
        if n == 0 {
            return;
        }
        let default_rate = 1.0 / n as f64;
        match *self {
            Mutation::Polynomial { eta, rate } => {
                let p = rate.unwrap_or(default_rate);
                for i in 0..n {
                    if rng.gen::<f64>() >= p {
                        continue;
                    }
                    let x = u[i];
                    let r: f64 = rng.gen();
                    let m = 1.0 / (eta + 1.0);
                    let dq = if r < 0.5 {
                        let xy = 1.0 - x;
                        let val = 2.0 * r + (1.0 - 2.0 * r) * libm::pow(xy, eta + 1.0);
                        libm::pow(val, m) - 1.0
                    } else {
                        let xy = x;
                        let val = 2.0 * (1.0 - r) + 2.0 * (r - 0.5) * libm::pow(xy, eta + 1.0);
                        1.0 - libm::pow(val, m)
                    };
                    u[i] = (x + dq).clamp(0.0, 1.0);
                    touched[i] = true;
                }
            }
            Mutation::Gaussian { sigma, rate } => {
                let p = rate.unwrap_or(default_rate);
                for i in 0..n {
                    if rng.gen::<f64>() >= p {
                        continue;
                    }
                    let z: f64 = rng.sample(StandardNormal);
                    u[i] = (u[i] + sigma * z).clamp(0.0, 1.0);
                    touched[i] = true;
                }
            }
            Mutation::SelfAdaptive { sigma0, .. } => self.apply_with_sigma(rng, u, touched, sigma0),
        }
    }
}
