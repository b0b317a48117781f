//! The island model of the GA: `count` sub-populations (islands) that select and breed only
//! among their own members, and every `migration_every` generations send copies of their
//! `migrants` best members to the next island of a ring, where they replace the worst.
//!
//! Islands keep several basins alive at once: a single population converges on the first good
//! basin it finds, while islands that exchange only a few members now and then explore
//! separately for longer (E. Cantú-Paz, "Efficient and Accurate Parallel Genetic Algorithms",
//! Kluwer 2000, ch. 2 and 6).
//!
//! Every island draws its own streams (`stream(seed, generation, island << 40 | i, ...)`), and
//! all islands' genomes are evaluated together as one batch of the executor. A result therefore
//! depends on the seed and the settings only, never on how islands map to threads or MPI ranks.
//! Island 0 draws the streams of the single-population GA, so `count = 1` is that GA, bit for
//! bit.

use serde::{Deserialize, Serialize};

use super::engine::Engine;

/// How migrants travel between islands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Topology {
    /// Island `i` sends to island `(i + 1) mod count`.
    #[default]
    Ring,
}

/// `[ga.islands]`: the island model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Islands {
    /// Number of islands; the population is split among them as evenly as possible (the first
    /// `population mod count` islands get one member more).
    pub count: usize,
    /// Generations between migrations (0 = never: isolated islands).
    #[serde(default = "default_every")]
    pub migration_every: u64,
    /// Members each island sends per migration.
    #[serde(default = "default_migrants")]
    pub migrants: usize,
    #[serde(default)]
    pub topology: Topology,
}

fn default_every() -> u64 {
    10
}

fn default_migrants() -> usize {
    2
}

impl Islands {
    /// The slots `[lo, hi)` of each island in a population of `n`.
    pub fn bounds(&self, n: usize) -> Vec<(usize, usize)> {
        let c = self.count.max(1);
        let (q, r) = (n / c, n % c);
        let mut lo = 0;
        (0..c)
            .map(|i| {
                let hi = lo + q + usize::from(i < r);
                let b = (lo, hi);
                lo = hi;
                b
            })
            .collect()
    }

    /// Which island slot `index` of a population of `n` belongs to.
    pub fn island_of(&self, n: usize, index: usize) -> usize {
        self.bounds(n)
            .iter()
            .position(|&(lo, hi)| (lo..hi).contains(&index))
            .unwrap_or(0)
    }

    /// What is wrong with these settings for a population of `population` with `elitism`
    /// elites per island, as (key, reason).
    pub(super) fn check(
        &self,
        population: usize,
        elitism: usize,
    ) -> Option<(&'static str, String)> {
        if self.count == 0 {
            return Some(("islands.count", "must be >= 1".into()));
        }
        let smallest = population / self.count;
        if smallest < 2 || smallest <= elitism {
            return Some((
                "islands.count",
                format!(
                    "{} islands leave {smallest} members per island of a population of \
                     {population}; each island needs at least 2 and more than ga.elitism ({elitism})",
                    self.count
                ),
            ));
        }
        if self.count > 1
            && self.migration_every > 0
            && (self.migrants == 0 || self.migrants >= smallest)
        {
            return Some((
                "islands.migrants",
                format!(
                    "{} must be between 1 and {} (the smallest island's size - 1)",
                    self.migrants,
                    smallest - 1
                ),
            ));
        }
        None
    }
}

impl Engine {
    /// The breeding units of the GA: one range of slots per island, or the whole population.
    pub(super) fn demes(&self) -> Vec<(usize, usize)> {
        let n = self.state.genomes.len();
        self.config
            .islands
            .map_or_else(|| vec![(0, n)], |isl| isl.bounds(n))
    }

    /// The migration due after the current (evaluated) generation, if any: every island's
    /// `migrants` best members, chosen before anything moves, replace the worst members of the
    /// next island on the ring, with their evaluations and (self-adaptive mutation) steps in
    /// `sigmas`, the parents' steps that breeding reads.
    pub(super) fn migrate(&mut self, isl: &Islands, sigmas: &mut [f64]) {
        let g = self.state.generation + 1;
        if isl.count < 2 || isl.migration_every == 0 || !g.is_multiple_of(isl.migration_every) {
            return;
        }
        let demes = self.demes();
        let ranks: Vec<Vec<usize>> = demes
            .iter()
            .map(|&(lo, hi)| self.view().ranking_in(lo, hi))
            .collect();
        let moves: Vec<(usize, usize)> = (0..demes.len())
            .flat_map(|from| {
                let to = match isl.topology {
                    Topology::Ring => (from + 1) % demes.len(),
                };
                let best = ranks[from].iter().take(isl.migrants).copied();
                let worst = ranks[to].iter().rev().take(isl.migrants).copied();
                best.zip(worst).collect::<Vec<_>>()
            })
            .collect();
        let genomes: Vec<Vec<f64>> = moves
            .iter()
            .map(|&(s, _)| self.state.genomes[s].clone())
            .collect();
        let evals: Vec<_> = moves
            .iter()
            .map(|&(s, _)| self.state.evals[s].clone())
            .collect();
        let steps: Vec<f64> = moves
            .iter()
            .map(|&(s, _)| sigmas.get(s).copied().unwrap_or(f64::NAN))
            .collect();
        for (k, &(_, d)) in moves.iter().enumerate() {
            self.state.genomes[d] = genomes[k].clone();
            self.state.evals[d] = evals[k].clone();
            if d < sigmas.len() {
                sigmas[d] = steps[k];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounds_cover_the_population_in_order() {
        let isl = Islands {
            count: 3,
            migration_every: 5,
            migrants: 1,
            topology: Topology::Ring,
        };
        assert_eq!(isl.bounds(10), vec![(0, 4), (4, 7), (7, 10)]);
        assert_eq!(isl.island_of(10, 3), 0);
        assert_eq!(isl.island_of(10, 4), 1);
        assert_eq!(isl.island_of(10, 9), 2);
        assert!(isl.check(10, 2).is_none());
        assert_eq!(isl.check(10, 3).unwrap().0, "islands.count");
        let many = Islands { migrants: 3, ..isl };
        assert_eq!(many.check(10, 1).unwrap().0, "islands.migrants");
    }
}
