//! Hansen's adaptive bound penalty for CMA-ES with projected bounds ([`super::cmaes`]).

use serde::{Deserialize, Serialize};

use super::core::Evaluation;

/// How far a unit coordinate lies outside [0, 1] (signed; 0 inside).
pub fn outside(v: f64) -> f64 {
    v - v.clamp(0.0, 1.0)
}

/// Hansen's adaptive bound penalty (Hansen, Niederberger, Guzzella & Koumoutsakos 2009, "A
/// method for handling uncertainty in evolutionary optimization...", IEEE TEC, with its
/// addendum; as in pycma's `BoundPenalty`): a sample y outside the box is ranked by its cost
/// at the projection plus Σᵢ γᵢ (yᵢ − proj(y)ᵢ)² / n. The weights start at 2× the median of
/// recent generations' interquartile cost ranges per unit variance once the mean leaves the
/// box, and grow in each coordinate where the mean lies further out than
/// 3·max(1, √n/μ_eff) standard deviations, so the distribution stays at the bound it leans
/// on, while the samples past the bound keep evaluating exactly on it.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct BoundPenalty {
    /// γ per coordinate; empty until the mean first leaves the box (then all γ = 1).
    pub gamma: Vec<f64>,
    /// Recent interquartile ranges of the costs over the mean variance, newest first.
    pub history: Vec<f64>,
    /// μ_eff and λ of the distribution (for the damping and the history length).
    pub mueff: f64,
    pub lambda: usize,
}

impl BoundPenalty {
    /// The penalty of the sample y.
    pub(super) fn of(&self, y: &[f64]) -> f64 {
        if y.is_empty() {
            return 0.0;
        }
        let n = y.len() as f64;
        y.iter()
            .enumerate()
            .map(|(i, &v)| {
                let e = outside(v);
                let g = self.gamma.get(i).copied().unwrap_or(1.0);
                g * e * e
            })
            .sum::<f64>()
            / n
    }

    /// Updates the weights from a generation's costs and the distribution that sampled it.
    pub(super) fn update(&mut self, evals: &[Evaluation], mean: &[f64], sigma: f64, c: &[f64]) {
        let n = mean.len();
        if n == 0 {
            return;
        }
        let var: Vec<f64> = (0..n).map(|i| sigma * sigma * c[i * n + i]).collect();
        let mean_var = var.iter().sum::<f64>() / n as f64;
        let mut f: Vec<f64> = evals
            .iter()
            .filter(|e| e.is_feasible())
            .map(|e| e.cost)
            .collect();
        f.sort_by(f64::total_cmp);
        if !f.is_empty() {
            let l = 1 + f.len();
            let iqr = (f[(3 * l / 4).min(f.len() - 1)] - f[l / 4]) / mean_var;
            if iqr.is_finite() && iqr > 0.0 {
                self.history.insert(0, iqr);
            }
        }
        let keep = 20 + (3 * n) / self.lambda.max(1);
        self.history.truncate(keep);
        if self.history.is_empty() {
            return;
        }
        let mut h = self.history.clone();
        h.sort_by(f64::total_cmp);
        let dfit = if h.len() % 2 == 1 {
            h[h.len() / 2]
        } else {
            0.5 * (h[h.len() / 2 - 1] + h[h.len() / 2])
        };
        let dmean: Vec<f64> = (0..n)
            .map(|i| {
                // 0 inside the box, also when the variance has collapsed (0/0)
                let out = outside(mean[i]);
                if out == 0.0 {
                    0.0
                } else {
                    out / var[i].sqrt()
                }
            })
            .collect();
        if self.gamma.is_empty() {
            if dmean.iter().any(|&d| d != 0.0) {
                self.gamma = vec![2.0 * dfit; n];
            }
            return;
        }
        let damp = (self.mueff / 10.0 / n as f64).min(1.0);
        let reach = 3.0 * ((n as f64).sqrt() / self.mueff).max(1.0);
        for (g, d) in self.gamma.iter_mut().zip(&dmean) {
            let e = d.abs() - reach;
            if e > 0.0 {
                *g *= libm::pow(libm::exp(libm::tanh(e / 3.0) / 2.0), damp);
            }
            if *g > 5.0 * dfit {
                *g *= libm::pow(libm::exp(-1.0 / 3.0), damp);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bound_penalty_starts_when_the_mean_leaves_the_box() {
        let mut p = BoundPenalty {
            mueff: 3.0,
            lambda: 8,
            ..BoundPenalty::default()
        };
        let evals: Vec<Evaluation> = (0..8).map(|k| Evaluation::feasible(k as f64)).collect();
        let c = vec![1.0, 0.0, 0.0, 1.0];
        p.update(&evals, &[0.5, 0.5], 0.1, &c);
        assert!(p.gamma.is_empty(), "inside the box: no weights yet");
        assert_eq!(p.of(&[0.5, 1.5]), 0.5 * 0.25, "γ = 1 before");
        p.update(&evals, &[0.5, 1.05], 0.1, &c);
        // IQR of 0..7 (indices 2 and 6 of 9) = 4, over the variance 0.01
        let g0 = p.gamma[0];
        assert!(
            (g0 - 800.0).abs() < 1e-9 && p.gamma[1] == g0,
            "{:?}",
            p.gamma
        );
        // a mean far out in coordinate 1 raises its weight only
        p.update(&evals, &[0.5, 3.0], 0.1, &c);
        assert_eq!(p.gamma[0], g0);
        assert!(p.gamma[1] > g0);
        assert_eq!(p.of(&[0.3, 0.7]), 0.0);
    }
}
