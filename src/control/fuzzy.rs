//! Zero-order Sugeno gain scheduler of Kp and Ki (spec §4.4, after Zhao, Tomizuka & Isaka 1993).
//!
//! Inputs are normalised and clipped, `â = clip(z̈/A_n)`, `v̂ = clip(ż/V_n)`. Each input has
//! triangular membership functions centred at ascending breakpoints; a function rises from the
//! previous centre and falls to the next one, and the outer ones saturate. With the default
//! centres (−1, −0.5, 0, 0.5, 1) that is exactly `μ_j(u) = max(0, 1 − |u − c_j|/0.5)`.
//! The functions form a partition of unity, so at most 2×2 rules fire and the weighted average
//! needs no division: `K = Σ μ_j(â) μ_k(v̂) K_out[R_jk]`.
//!
//! # References
//! - Z.-Y. Zhao, M. Tomizuka, S. Isaka, "Fuzzy gain scheduling of PID controllers",
//!   IEEE Trans. SMC 23(5) (1993) 1392–1398, doi:10.1109/21.260670.

/// Most membership functions per input.
pub const MAX_SETS: usize = 9;

/// The scheduler with its tables in fixed arrays (no allocation when scheduling).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FuzzyScheduler {
    pub accel_norm: f64,
    pub vel_norm: f64,
    inv_accel_norm: f64,
    inv_vel_norm: f64,
    na: usize,
    nv: usize,
    ca: [f64; MAX_SETS],
    cv: [f64; MAX_SETS],
    /// Kp of each rule (row acceleration, column velocity), already mapped from its label [kg].
    kp: [[f64; MAX_SETS]; MAX_SETS],
    /// Ki of each rule [N·s/m].
    ki: [[f64; MAX_SETS]; MAX_SETS],
}

/// The (at most two) active sets of one input: indices and memberships.
#[inline(always)]
fn memberships(c: &[f64; MAX_SETS], n: usize, u: f64) -> ([usize; 2], [f64; 2]) {
    if u <= c[0] {
        return ([0, 0], [1.0, 0.0]);
    }
    if u >= c[n - 1] {
        return ([n - 1, n - 1], [1.0, 0.0]);
    }
    let mut j = 0;
    while j + 2 < n && u >= c[j + 1] {
        j += 1;
    }
    let f = (u - c[j]) / (c[j + 1] - c[j]);
    ([j, j + 1], [1.0 - f, f])
}

impl FuzzyScheduler {
    /// The scheduler with inputs normalised by `norms` = [A_n, V_n], ascending centres `ca`
    /// (acceleration) and `cv` (velocity), at most [`MAX_SETS`] each, and the rule outputs
    /// `kp[j][k]`, `ki[j][k]` (row acceleration, column velocity).
    pub fn new(
        norms: [f64; 2],
        ca: &[f64],
        cv: &[f64],
        kp: &[[f64; MAX_SETS]; MAX_SETS],
        ki: &[[f64; MAX_SETS]; MAX_SETS],
    ) -> Self {
        let (na, nv) = (ca.len().min(MAX_SETS), cv.len().min(MAX_SETS));
        let mut s = FuzzyScheduler {
            accel_norm: norms[0],
            vel_norm: norms[1],
            inv_accel_norm: 1.0 / norms[0],
            inv_vel_norm: 1.0 / norms[1],
            na,
            nv,
            ca: [0.0; MAX_SETS],
            cv: [0.0; MAX_SETS],
            kp: *kp,
            ki: *ki,
        };
        s.ca[..na].copy_from_slice(&ca[..na]);
        s.cv[..nv].copy_from_slice(&cv[..nv]);
        s
    }

    /// The reciprocals of the input norms, 1/A_n and 1/V_n, that [`FuzzyScheduler::schedule`]
    /// multiplies by.
    pub fn inv_norms(&self) -> [f64; 2] {
        [self.inv_accel_norm, self.inv_vel_norm]
    }

    /// The centres of the acceleration and the velocity sets, [`MAX_SETS`] each: the first
    /// `sets()` entries, then zeros.
    pub fn centres(&self) -> (&[f64; MAX_SETS], &[f64; MAX_SETS]) {
        (&self.ca, &self.cv)
    }

    /// The number of acceleration and velocity sets.
    pub fn sets(&self) -> (usize, usize) {
        (self.na, self.nv)
    }

    /// The rule outputs, Kp and Ki, row acceleration and column velocity.
    pub fn rules(&self) -> (&[[f64; MAX_SETS]; MAX_SETS], &[[f64; MAX_SETS]; MAX_SETS]) {
        (&self.kp, &self.ki)
    }

    /// Membership of every set of the normalised acceleration input at `u` (for plots/tests).
    pub fn accel_membership(&self, u: f64) -> Vec<f64> {
        let (idx, mu) = memberships(&self.ca, self.na, u.clamp(-1.0, 1.0));
        let mut out = vec![0.0; self.na];
        out[idx[0]] += mu[0];
        out[idx[1]] += mu[1];
        out
    }

    /// Scheduled (Kp, Ki) for mount acceleration `acc` [m/s²] and velocity `vel` [m/s].
    #[inline(always)]
    pub fn schedule(&self, acc: f64, vel: f64) -> (f64, f64) {
        let a = (acc * self.inv_accel_norm).clamp(-1.0, 1.0);
        let v = (vel * self.inv_vel_norm).clamp(-1.0, 1.0);
        let (ja, ma) = memberships(&self.ca, self.na, a);
        let (jv, mv) = memberships(&self.cv, self.nv, v);
        let mut kp = 0.0;
        let mut ki = 0.0;
        for p in 0..2 {
            for q in 0..2 {
                let w = ma[p] * mv[q];
                kp += w * self.kp[ja[p]][jv[q]];
                ki += w * self.ki[ja[p]][jv[q]];
            }
        }
        (kp, ki)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The default centres (−1, −0.5, 0, 0.5, 1) on both inputs, with empty rule tables.
    fn five_sets(ca: &[f64]) -> FuzzyScheduler {
        let zero = [[0.0; MAX_SETS]; MAX_SETS];
        FuzzyScheduler::new([5.0, 0.05], ca, &[-1.0, -0.5, 0.0, 0.5, 1.0], &zero, &zero)
    }

    /// Tuning may make two interior breakpoints coincide; the partition must stay finite.
    #[test]
    fn coincident_breakpoints_stay_a_partition_of_unity() {
        let s = five_sets(&[-1.0, 0.2, 0.2, 0.2, 1.0]);
        for k in -100..=100 {
            let u = k as f64 / 100.0;
            let mu = s.accel_membership(u);
            assert!(
                (mu.iter().sum::<f64>() - 1.0).abs() < 1e-12 && mu.iter().all(|m| m.is_finite())
            );
            let (kp, ki) = s.schedule(5.0 * u, 0.01);
            assert!(kp.is_finite() && ki.is_finite());
        }
    }

    #[test]
    fn memberships_are_a_partition_of_unity_and_match_triangles() {
        let s = five_sets(&[-1.0, -0.5, 0.0, 0.5, 1.0]);
        for k in -120..=120 {
            let u = k as f64 / 100.0;
            let mu = s.accel_membership(u);
            assert!((mu.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            let uc = u.clamp(-1.0, 1.0);
            for (j, c) in [-1.0, -0.5, 0.0, 0.5, 1.0].iter().enumerate() {
                let tri = (1.0 - (uc - c).abs() / 0.5).max(0.0);
                assert!((mu[j] - tri).abs() < 1e-12, "u={u} j={j}");
            }
        }
    }
}
