//! The fuzzy PID's rule lookup packed across the lanes of a batch.
//!
//! [`FuzzyScheduler::schedule`] finds, for each input, the pair of sets the input falls
//! between by a search that stops at the first centre above it, and then reads four rules.
//! Lane by lane, that search and those reads ran one candidate at a time (the fuzzy PID cost
//! 1.7× the PID in lanes). Here the centres and rule outputs of every lane are held as
//! structure of arrays; the search is a running comparison over the interior centres (a
//! lane's index advances while every centre so far is at or below its input, exactly the
//! scalar loop's condition), the centres and rules are then read per lane by index, and
//! every arithmetic operation is the scalar scheduler's, in its order: so each lane gets
//! [`FuzzyScheduler::schedule`]'s bits (the lane test in `tests/it/batch.rs` checks it).
//!
//! Those per-lane reads (gathers) were 30 % of the fuzzy PID's step, yet a lane reads other
//! values only when one of its inputs crosses a breakpoint, which a mount's signals do a
//! few times per period of the excitation. So [`SchedCache`] keeps what each lane read,
//! keyed by its active pairs, and the reads run again only when some lane's key changes
//! (docs/benchmarks.md: 1.52 → 1.08 ms per candidate-scenario).

use super::batch::clamp;
use crate::control::fuzzy::MAX_SETS;
use crate::control::FuzzyScheduler;
use crate::model::indices::upto;

/// Every lane's scheduler as structure of arrays (rules indexed `j·n_v + k`).
#[derive(Clone, Copy)]
pub(super) struct SchedLanes<const L: usize> {
    /// 1/A_n and 1/V_n per lane.
    inv: [[f64; L]; 2],
    /// Sets of the acceleration and the velocity input (the same in every lane).
    n: [usize; 2],
    /// Centres per input, set and lane.
    c: [[[f64; L]; MAX_SETS]; 2],
    kp: [[f64; L]; MAX_SETS * MAX_SETS],
    ki: [[f64; L]; MAX_SETS * MAX_SETS],
}

impl<const L: usize> SchedLanes<L> {
    /// The lanes' schedulers packed; `None` when their set counts differ or an input has
    /// fewer than two sets (those lanes look their rules up one at a time).
    pub(super) fn of(s: &[FuzzyScheduler; L]) -> Option<Self> {
        let (na, nv) = s[0].sets();
        if s.iter().any(|x| x.sets() != (na, nv)) || na < 2 || nv < 2 {
            return None;
        }
        let mut t = SchedLanes {
            inv: [[0.0; L]; 2],
            n: [na, nv],
            c: [[[0.0; L]; MAX_SETS]; 2],
            kp: [[0.0; L]; MAX_SETS * MAX_SETS],
            ki: [[0.0; L]; MAX_SETS * MAX_SETS],
        };
        for (l, x) in s.iter().enumerate() {
            let [ia, iv] = x.inv_norms();
            (t.inv[0][l], t.inv[1][l]) = (ia, iv);
            let (ca, cv) = x.centres();
            for k in 0..MAX_SETS {
                (t.c[0][k][l], t.c[1][k][l]) = (ca[k], cv[k]);
            }
            let (kp, ki) = x.rules();
            for j in 0..na {
                for k in 0..nv {
                    t.kp[j * nv + k][l] = kp[j][k];
                    t.ki[j * nv + k][l] = ki[j][k];
                }
            }
        }
        Some(t)
    }

    /// The active pair of input `input` in every lane, as the scalar `memberships` finds it:
    /// `j` (the interior pair j, j+1, clamped for reading) and the pair's key, `idx₀·16 +
    /// idx₁` (the edge sets as (0, 0) and (n−1, n−1)), which fixes every centre and rule the
    /// lane reads.
    #[inline(always)]
    fn pair(&self, input: usize, u: &[f64; L]) -> ([usize; L], [u64; L]) {
        let n = self.n[input].clamp(2, MAX_SETS);
        let c = &self.c[input];
        // j = how many of the interior centres c[1..n−1], in order, lie at or below u
        let mut j = [0usize; L];
        let mut alive = [1usize; L];
        for k in 1..n - 1 {
            for l in upto(L) {
                alive[l] &= (u[l] >= c[k][l]) as usize;
                j[l] += alive[l];
            }
        }
        let mut key = [0u64; L];
        for l in upto(L) {
            j[l] = j[l].min(MAX_SETS - 2);
            let lo = u[l] <= c[0][l];
            let hi = u[l] >= c[n - 1][l];
            let edge = if lo { 0 } else { n as u64 - 1 };
            let (i0, i1) = if lo || hi {
                (edge, edge)
            } else {
                (j[l] as u64, j[l] as u64 + 1)
            };
            key[l] = i0 * 16 + i1;
        }
        (j, key)
    }

    /// The memberships of input `input` at `u` from its cached pair: the operations of the
    /// scalar `memberships`, its early returns as selects.
    #[inline(always)]
    fn memberships(&self, input: usize, u: &[f64; L], cache: &SchedCache<L>) -> [[f64; L]; 2] {
        let n = self.n[input].clamp(2, MAX_SETS);
        let c = &self.c[input];
        let [c0, c1] = &cache.c[input];
        // the fractions in a loop of their own, and the edge test without short-circuit:
        // with `||` and the division beside the selects, this loop compiled to scalar code
        // with branches on AVX2 (objdump -l); 2.06 → 1.88 ms there, and 130–136 → 123 ms per
        // population on AVX-512 (docs/benchmarks.md)
        let mut f = [0.0; L];
        for l in upto(L) {
            f[l] = (u[l] - c0[l]) / (c1[l] - c0[l]);
        }
        let mut mu = [[0.0; L]; 2];
        for l in upto(L) {
            let edge = (u[l] <= c[0][l]) | (u[l] >= c[n - 1][l]);
            mu[0][l] = if edge { 1.0 } else { 1.0 - f[l] };
            mu[1][l] = if edge { 0.0 } else { f[l] };
        }
        mu
    }

    /// Reads the centres and rules of every lane's pairs into `cache` (per lane, by index).
    #[inline(never)]
    fn refill(&self, cache: &mut SchedCache<L>, j: [[usize; L]; 2], key: [[u64; L]; 2]) {
        let nv = self.n[1].min(MAX_SETS);
        for input in 0..2 {
            let c = &self.c[input];
            for l in upto(L) {
                let jj = j[input][l];
                cache.c[input][0][l] = c[jj][l];
                cache.c[input][1][l] = c[jj + 1][l];
            }
        }
        let idx =
            |k: u64, p: usize| ((if p == 0 { k / 16 } else { k % 16 }) as usize).min(MAX_SETS - 1);
        for p in 0..2 {
            for q in 0..2 {
                for l in upto(L) {
                    let r = idx(key[0][l], p) * nv + idx(key[1][l], q);
                    cache.kp[2 * p + q][l] = self.kp[r][l];
                    cache.ki[2 * p + q][l] = self.ki[r][l];
                }
            }
        }
        cache.key = key;
    }

    /// [`FuzzyScheduler::schedule`] in every lane: (Kp, Ki) for accelerations `acc` and
    /// velocities `vel`. The centres and rules a lane reads change only when one of its
    /// inputs crosses a breakpoint, so they are kept in `cache` and read again only when
    /// some lane's pair has changed: the same values, so the same bits.
    #[inline(always)]
    pub(super) fn schedule(
        &self,
        cache: &mut SchedCache<L>,
        acc: &[f64; L],
        vel: &[f64; L],
    ) -> ([f64; L], [f64; L]) {
        let mut a = [0.0; L];
        let mut v = [0.0; L];
        for l in upto(L) {
            a[l] = clamp(acc[l] * self.inv[0][l], -1.0, 1.0);
            v[l] = clamp(vel[l] * self.inv[1][l], -1.0, 1.0);
        }
        let (ja, ka) = self.pair(0, &a);
        let (jv, kv) = self.pair(1, &v);
        let mut same = true;
        for l in upto(L) {
            same &= (ka[l] == cache.key[0][l]) & (kv[l] == cache.key[1][l]);
        }
        if !same {
            self.refill(cache, [ja, jv], [ka, kv]);
        }
        let ma = self.memberships(0, &a, cache);
        let mv = self.memberships(1, &v, cache);
        let mut kp = [0.0; L];
        let mut ki = [0.0; L];
        for p in 0..2 {
            for q in 0..2 {
                for l in upto(L) {
                    let w = ma[p][l] * mv[q][l];
                    kp[l] += w * cache.kp[2 * p + q][l];
                    ki[l] += w * cache.ki[2 * p + q][l];
                }
            }
        }
        (kp, ki)
    }
}

/// The centres and rules each lane's active pairs read, keyed by the pairs
/// ([`SchedLanes::schedule`]); a new cache matches no pair.
#[derive(Clone, Copy)]
pub(super) struct SchedCache<const L: usize> {
    key: [[u64; L]; 2],
    /// c_j and c_{j+1} per input.
    c: [[[f64; L]; 2]; 2],
    /// The four rules in the scalar sum's order, (0, 0), (0, 1), (1, 0), (1, 1).
    kp: [[f64; L]; 4],
    ki: [[f64; L]; 4],
}

impl<const L: usize> Default for SchedCache<L> {
    fn default() -> Self {
        SchedCache {
            key: [[u64::MAX; L]; 2],
            c: [[[0.0; L]; 2]; 2],
            kp: [[0.0; L]; 4],
            ki: [[0.0; L]; 4],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Ascending centres in [−1, 1], the outer ones at ±1, some of them coincident.
    fn centres(rng: &mut ChaCha8Rng, n: usize) -> Vec<f64> {
        let mut c: Vec<f64> = (0..n)
            .map(|k| match k {
                0 => -1.0,
                _ if k == n - 1 => 1.0,
                _ => rng.gen_range(-1.0..1.0),
            })
            .collect();
        if n > 3 && rng.gen_bool(0.3) {
            c[2] = c[1];
        }
        c.sort_by(f64::total_cmp);
        c
    }

    /// An input that lands on centres, beyond ±1, near 0, or is NaN, now and then.
    fn input(rng: &mut ChaCha8Rng, c: &[f64], norm: f64) -> f64 {
        norm * match rng.gen_range(0..8) {
            0 => c[rng.gen_range(0..c.len())],
            1 => rng.gen_range(-3.0..3.0),
            2 => 0.0,
            3 if rng.gen_bool(0.1) => f64::NAN,
            _ => rng.gen_range(-1.0..1.0),
        }
    }

    /// The packed lookup gives [`FuzzyScheduler::schedule`]'s bits in every lane, over set
    /// counts 2–9, random and coincident centres, zero rule outputs and edge inputs, with its
    /// pairs read anew and taken from its cache (inputs that move a little); lanes
    /// with differing set counts are refused (they take the scalar lookup).
    #[test]
    fn the_packed_lookup_has_the_scalar_bits() {
        const L: usize = 16;
        let mut rng = ChaCha8Rng::seed_from_u64(25);
        for round in 0..400 {
            let (na, nv) = (rng.gen_range(2..=MAX_SETS), rng.gen_range(2..=MAX_SETS));
            let scheds: [FuzzyScheduler; L] = std::array::from_fn(|_| {
                let mut kp = [[0.0; MAX_SETS]; MAX_SETS];
                let mut ki = [[0.0; MAX_SETS]; MAX_SETS];
                for row in kp.iter_mut().chain(ki.iter_mut()) {
                    for r in row.iter_mut() {
                        *r = if rng.gen_bool(0.2) {
                            0.0
                        } else {
                            rng.gen_range(0.0..5000.0)
                        };
                    }
                }
                let norms = [rng.gen_range(0.1..20.0), rng.gen_range(0.001..0.2)];
                FuzzyScheduler::new(
                    norms,
                    &centres(&mut rng, na),
                    &centres(&mut rng, nv),
                    &kp,
                    &ki,
                )
            });
            let packed = SchedLanes::of(&scheds).expect("one shape in every lane");
            let mut cache = SchedCache::default();
            let (mut hits, mut calls) = (0, 0);
            for _ in 0..10 {
                let mut acc: [f64; L] = std::array::from_fn(|l| {
                    let (ca, _) = scheds[l].centres();
                    input(&mut rng, &ca[..na], scheds[l].accel_norm)
                });
                let mut vel: [f64; L] = std::array::from_fn(|l| {
                    let (_, cv) = scheds[l].centres();
                    input(&mut rng, &cv[..nv], scheds[l].vel_norm)
                });
                // then the same inputs moved a little, as a mount's signals move from one
                // sample to the next: mostly the cached pairs, now and then a crossing
                for step in 0..6 {
                    if step > 0 {
                        for l in 0..L {
                            acc[l] *= 1.0 + rng.gen_range(-1e-3..1e-3);
                            vel[l] *= 1.0 + rng.gen_range(-1e-3..1e-3);
                        }
                    }
                    let before = cache.key;
                    let (kp, ki) = packed.schedule(&mut cache, &acc, &vel);
                    hits += (cache.key == before) as usize;
                    calls += 1;
                    for l in 0..L {
                        let (p, i) = scheds[l].schedule(acc[l], vel[l]);
                        assert_eq!(
                            (kp[l].to_bits(), ki[l].to_bits()),
                            (p.to_bits(), i.to_bits()),
                            "round {round}, step {step}, lane {l}: ({}, {}) with {na}×{nv} sets",
                            acc[l],
                            vel[l]
                        );
                    }
                }
            }
            // both paths ran: pairs read anew and pairs from the cache
            assert!(hits > 0 && hits < calls, "{hits} hits in {calls} calls");
            // one lane of another shape: refused
            let mut mixed = scheds;
            let other = if na == 2 { 3 } else { na - 1 };
            mixed[L - 1] = FuzzyScheduler::new(
                [1.0, 1.0],
                &centres(&mut rng, other),
                &centres(&mut rng, nv),
                &[[1.0; MAX_SETS]; MAX_SETS],
                &[[1.0; MAX_SETS]; MAX_SETS],
            );
            assert!(SchedLanes::of(&mixed).is_none());
        }
    }
}
