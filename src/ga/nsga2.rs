//! NSGA-II (Deb, Pratap, Agarwal & Meyarivan, IEEE TEC 6(2) 2002, doi:10.1109/4235.996017):
//! fast non-dominated sorting, crowding distance, binary tournaments on the crowded
//! comparison, and elitist (μ + λ) survival, with Deb's constrained domination for the hard
//! constraints. Offspring come from the `[ga]` crossover and mutation (SBX and polynomial
//! mutation are the paper's choice) on the free genes in unit coordinates.
//!
//! In the engine's terms a generation is the batch of offspring; the algorithm keeps the
//! parent population with its evaluations, and survival happens when the offspring are told.
//! The objective vectors are [`Evaluation::objectives`] (all minimised). Every sort is stable
//! with ties to the lower index, so a run depends only on its seed.
//!
//! Also here: the exact hypervolume of a front against a reference point (2-D sweep; higher
//! dimensions by slicing objectives, Zitzler's HSO), used for `history.csv`.

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::core::{stream, Evaluation, Generation, Individual};
use super::operators::{Crossover, Mutation};

const P_NSGA: u64 = 0x0005_0A92_0001;

/// Settings of NSGA-II (`[optimizer] kind = "nsga2"`); the variation operators are `[ga]`'s
/// `crossover` and `mutation`, the population `[ga] population`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Nsga2Config {}

/// The NSGA-II state (what a checkpoint stores).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Nsga2State {
    /// Parents in unit coordinates with their evaluations (empty before generation 0 is told).
    pub parents: Vec<Vec<f64>>,
    pub parent_evals: Vec<Evaluation>,
    /// Every feasible non-dominated point evaluated so far (genomes, evaluations),
    /// distinct genomes in the order found: the front `pareto.json` reports. Survival keeps
    /// only N, and its crowding cut can drop members of the front; the archive keeps them.
    #[serde(default)]
    pub archive: Vec<Vec<f64>>,
    #[serde(default)]
    pub archive_evals: Vec<Evaluation>,
}

/// Deb's constrained domination: a feasible point dominates an infeasible one, of two
/// infeasible points the smaller violation dominates, and of two feasible points Pareto
/// dominance on the objectives decides (NaN counts as +∞).
pub fn dominates(a: &Evaluation, b: &Evaluation) -> bool {
    let nan_last = |x: f64| if x.is_nan() { f64::INFINITY } else { x };
    match (a.is_feasible(), b.is_feasible()) {
        (true, false) => true,
        (false, true) => false,
        (false, false) => nan_last(a.violation) < nan_last(b.violation),
        (true, true) => pareto_dominates(&a.objectives, &b.objectives),
    }
}

/// Pareto dominance of objective vectors (minimisation; NaN counts as +∞).
pub fn pareto_dominates(a: &[f64], b: &[f64]) -> bool {
    let nan_last = |x: f64| if x.is_nan() { f64::INFINITY } else { x };
    let mut strictly = false;
    for (&x, &y) in a.iter().zip(b) {
        let (x, y) = (nan_last(x), nan_last(y));
        if x > y {
            return false;
        }
        strictly |= x < y;
    }
    strictly
}

/// Fast non-dominated sorting: the fronts, each in index order.
pub fn fronts(evals: &[Evaluation]) -> Vec<Vec<usize>> {
    let n = evals.len();
    let mut dominated_by = vec![0usize; n];
    let mut dominates_list: Vec<Vec<usize>> = vec![Vec::new(); n];
    for i in 0..n {
        for j in (i + 1)..n {
            if dominates(&evals[i], &evals[j]) {
                dominates_list[i].push(j);
                dominated_by[j] += 1;
            } else if dominates(&evals[j], &evals[i]) {
                dominates_list[j].push(i);
                dominated_by[i] += 1;
            }
        }
    }
    let mut out = Vec::new();
    let mut current: Vec<usize> = (0..n).filter(|&i| dominated_by[i] == 0).collect();
    while !current.is_empty() {
        let mut next = Vec::new();
        for &i in &current {
            for &j in &dominates_list[i] {
                dominated_by[j] -= 1;
                if dominated_by[j] == 0 {
                    next.push(j);
                }
            }
        }
        next.sort_unstable();
        out.push(std::mem::replace(&mut current, next));
    }
    out
}

/// Crowding distance of the members of one front (same order as `front`): the sum over
/// objectives of the normalised gap between each point's neighbours; the extremes get +∞.
/// Infeasible members are crowded by their violation alone.
pub fn crowding(evals: &[Evaluation], front: &[usize]) -> Vec<f64> {
    let n = front.len();
    let mut d = vec![0.0; n];
    if n <= 2 {
        return vec![f64::INFINITY; n];
    }
    let feasible = evals[front[0]].is_feasible();
    let m = if feasible {
        evals[front[0]].objectives.len()
    } else {
        1
    };
    let value = |k: usize, obj: usize| {
        let e = &evals[front[k]];
        let x = if feasible {
            e.objectives[obj]
        } else {
            e.violation
        };
        if x.is_nan() {
            f64::INFINITY
        } else {
            x
        }
    };
    for obj in 0..m {
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&a, &b| value(a, obj).total_cmp(&value(b, obj)).then(a.cmp(&b)));
        let (lo, hi) = (value(order[0], obj), value(order[n - 1], obj));
        d[order[0]] = f64::INFINITY;
        d[order[n - 1]] = f64::INFINITY;
        let span = hi - lo;
        if !(span.is_finite() && span > 0.0) {
            continue;
        }
        for k in 1..n - 1 {
            d[order[k]] += (value(order[k + 1], obj) - value(order[k - 1], obj)) / span;
        }
    }
    d
}

/// Rank (front index) and crowding distance of every member.
fn rank_and_crowding(evals: &[Evaluation]) -> (Vec<usize>, Vec<f64>) {
    let mut rank = vec![0; evals.len()];
    let mut crowd = vec![0.0; evals.len()];
    for (r, f) in fronts(evals).iter().enumerate() {
        for (&i, c) in f.iter().zip(crowding(evals, f)) {
            rank[i] = r;
            crowd[i] = c;
        }
    }
    (rank, crowd)
}

/// The members of `evals` that survive into a population of `n`: whole fronts in order, the
/// last one cut by crowding distance (largest first, ties to the lower index).
pub fn survivors(evals: &[Evaluation], n: usize) -> Vec<usize> {
    let mut out = Vec::with_capacity(n);
    for f in fronts(evals) {
        if out.len() + f.len() <= n {
            out.extend_from_slice(&f);
        } else {
            let c = crowding(evals, &f);
            let mut order: Vec<usize> = (0..f.len()).collect();
            order.sort_by(|&a, &b| c[b].total_cmp(&c[a]).then(a.cmp(&b)));
            out.extend(order.iter().take(n - out.len()).map(|&k| f[k]));
        }
        if out.len() >= n {
            break;
        }
    }
    out
}

impl Nsga2State {
    /// Takes the evaluated batch (the first population, or the last offspring), keeps the
    /// survivors of parents ∪ offspring and returns the next offspring.
    #[allow(clippy::too_many_arguments)]
    pub fn next(
        &mut self,
        ops: (Crossover, Mutation),
        units: Vec<Vec<f64>>,
        evals: &[Evaluation],
        n: usize,
        seed: u64,
        generation: u64,
    ) -> Vec<Vec<f64>> {
        let mut all_u = std::mem::take(&mut self.parents);
        let mut all_e = std::mem::take(&mut self.parent_evals);
        all_u.extend(units);
        all_e.extend_from_slice(evals);
        // duplicates of a genome compete once (the first copy); copies only fill a population
        // that has too few distinct members, so that clones cannot crowd out the front
        let mut unique: Vec<usize> = Vec::with_capacity(all_u.len());
        let mut copies: Vec<usize> = Vec::new();
        for i in 0..all_u.len() {
            if unique.iter().any(|&j| all_u[j] == all_u[i]) {
                copies.push(i);
            } else {
                unique.push(i);
            }
        }
        let distinct: Vec<Evaluation> = unique.iter().map(|&i| all_e[i].clone()).collect();
        let mut keep: Vec<usize> = survivors(&distinct, n)
            .into_iter()
            .map(|k| unique[k])
            .collect();
        keep.extend(copies.iter().take(n.saturating_sub(keep.len())));
        self.parents = keep.iter().map(|&i| all_u[i].clone()).collect();
        self.parent_evals = keep.iter().map(|&i| all_e[i].clone()).collect();
        self.offspring(ops, n, seed, generation)
    }

    /// Adds the feasible members of a told batch (genomes) to the archive and keeps its first
    /// front.
    pub fn update_archive(&mut self, genomes: &[Vec<f64>], evals: &[Evaluation]) {
        let (u, e) = insert_front(
            std::mem::take(&mut self.archive),
            std::mem::take(&mut self.archive_evals),
            genomes.iter().cloned(),
            evals.iter().cloned(),
        );
        self.archive = u;
        self.archive_evals = e;
    }

    fn offspring(
        &self,
        (crossover, mutation): (Crossover, Mutation),
        n: usize,
        seed: u64,
        generation: u64,
    ) -> Vec<Vec<f64>> {
        let np = self.parents.len();
        let (rank, crowd) = rank_and_crowding(&self.parent_evals);
        // binary tournament on the crowded comparison: lower rank, then larger crowding
        // distance, then the lower index
        let pick = |rng: &mut rand_chacha::ChaCha8Rng| {
            let a = rng.gen_range(0..np);
            let b = rng.gen_range(0..np);
            let a_better = match rank[a].cmp(&rank[b]) {
                std::cmp::Ordering::Less => true,
                std::cmp::Ordering::Greater => false,
                std::cmp::Ordering::Equal => match crowd[a].total_cmp(&crowd[b]) {
                    std::cmp::Ordering::Greater => true,
                    std::cmp::Ordering::Less => false,
                    std::cmp::Ordering::Equal => a <= b,
                },
            };
            if a_better {
                a
            } else {
                b
            }
        };
        let nf = self.parents.first().map_or(0, |p| p.len());
        let mut out = Vec::with_capacity(n);
        let mut pair = 0u64;
        while out.len() < n {
            let mut rng = stream(seed, generation, pair, P_NSGA);
            pair += 1;
            let (i, j) = (pick(&mut rng), pick(&mut rng));
            let (mut a, mut b) = (self.parents[i].clone(), self.parents[j].clone());
            let (mut ta, mut tb) = (vec![false; nf], vec![false; nf]);
            crossover.apply(&mut rng, &mut a, &mut b, &mut ta, &mut tb);
            mutation.apply(&mut rng, &mut a, &mut ta);
            mutation.apply(&mut rng, &mut b, &mut tb);
            out.push(a);
            if out.len() < n {
                out.push(b);
            }
        }
        out
    }
}

/// NSGA-II as an algorithm of the executor: survival of parents ∪ the told offspring, then
/// the next offspring, bred with the run's crossover and mutation. Returns the state to keep
/// and the offspring's unit points.
pub fn breed(
    state: Option<Nsga2State>,
    gen: &Generation,
    ops: (Crossover, Mutation),
) -> (Nsga2State, Vec<Vec<f64>>) {
    let mut st = state.unwrap_or_default();
    st.update_archive(gen.genomes, gen.evals);
    let kids = st.next(
        ops,
        gen.all_units(),
        gen.evals,
        gen.population,
        gen.seed,
        gen.next,
    );
    (st, kids)
}

/// The feasible non-dominated individuals among an archive and a told generation, without
/// duplicate genomes, ordered by the first objective (then the next ones).
pub fn front(
    archive: Option<&Nsga2State>,
    genomes: &[Vec<f64>],
    evals: &[Evaluation],
) -> Vec<Individual> {
    let (mut front, mut front_evals) = (Vec::new(), Vec::new());
    if let Some(st) = archive {
        front.clone_from(&st.archive);
        front_evals.clone_from(&st.archive_evals);
    }
    let n = genomes.len().min(evals.len());
    let (g, e) = insert_front(
        front,
        front_evals,
        genomes[..n].iter().cloned(),
        evals[..n].iter().cloned(),
    );
    let mut out: Vec<Individual> = g
        .into_iter()
        .zip(e)
        .map(|(genes, eval)| Individual { genes, eval })
        .collect();
    out.sort_by(|a, b| {
        let (x, y) = (&a.eval.objectives, &b.eval.objectives);
        for (p, q) in x.iter().zip(y) {
            match p.total_cmp(q) {
                std::cmp::Ordering::Equal => continue,
                o => return o,
            }
        }
        std::cmp::Ordering::Equal
    });
    out
}

/// The feasible, non-dominated, distinct members of a set, in their order (a member that a
/// later one dominates leaves; one dominated on arrival never enters). Linear per member.
/// `u`, `e` must already be such a front; the new members are inserted into it.
fn insert_front<T: PartialEq>(
    mut u: Vec<T>,
    mut e: Vec<Evaluation>,
    items: impl Iterator<Item = T>,
    evals: impl Iterator<Item = Evaluation>,
) -> (Vec<T>, Vec<Evaluation>) {
    for (x, ev) in items.zip(evals) {
        if !ev.is_feasible() || u.contains(&x) {
            continue;
        }
        if e.iter()
            .any(|a| pareto_dominates(&a.objectives, &ev.objectives))
        {
            continue;
        }
        let mut k = 0;
        while k < e.len() {
            if pareto_dominates(&ev.objectives, &e[k].objectives) {
                u.remove(k);
                e.remove(k);
            } else {
                k += 1;
            }
        }
        u.push(x);
        e.push(ev);
    }
    (u, e)
}

/// At most `k` members of a front, thinned by crowding: while it is too large, the member with
/// the smallest crowding distance leaves (ties: the later one), so the extremes stay and the
/// rest stays spread. Returns the kept indices in their order.
pub fn thin(evals: &[Evaluation], k: usize) -> Vec<usize> {
    let mut keep: Vec<usize> = (0..evals.len()).collect();
    while keep.len() > k.max(2) {
        let sub: Vec<Evaluation> = keep.iter().map(|&i| evals[i].clone()).collect();
        let idx: Vec<usize> = (0..sub.len()).collect();
        let c = crowding(&sub, &idx);
        let mut worst = 0;
        for j in 1..c.len() {
            if c[j] <= c[worst] {
                worst = j;
            }
        }
        keep.remove(worst);
    }
    keep
}

/// Exact hypervolume dominated by `points` (minimisation) and bounded by `reference`; points
/// not strictly better than the reference in every objective add nothing.
pub fn hypervolume(points: &[Vec<f64>], reference: &[f64]) -> f64 {
    let pts: Vec<Vec<f64>> = points
        .iter()
        .filter(|p| p.len() == reference.len() && p.iter().zip(reference).all(|(x, r)| x < r))
        .cloned()
        .collect();
    hv(pts, reference)
}

fn hv(mut pts: Vec<Vec<f64>>, r: &[f64]) -> f64 {
    let d = r.len();
    if pts.is_empty() || d == 0 {
        return 0.0;
    }
    if d == 1 {
        return r[0] - pts.iter().map(|p| p[0]).fold(f64::INFINITY, f64::min);
    }
    if d == 2 {
        pts.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
        let (mut vol, mut y) = (0.0, r[1]);
        for p in &pts {
            if p[1] < y {
                vol += (r[0] - p[0]) * (y - p[1]);
                y = p[1];
            }
        }
        return vol;
    }
    // slice along the last objective: between consecutive values, the points at or below the
    // slice dominate a (d−1)-dimensional volume
    pts.sort_by(|a, b| a[d - 1].total_cmp(&b[d - 1]));
    let mut vol = 0.0;
    for k in 0..pts.len() {
        let top = if k + 1 < pts.len() {
            pts[k + 1][d - 1]
        } else {
            r[d - 1]
        };
        let depth = top - pts[k][d - 1];
        if depth > 0.0 {
            let slice: Vec<Vec<f64>> = pts[..=k].iter().map(|p| p[..d - 1].to_vec()).collect();
            vol += hv(slice, &r[..d - 1]) * depth;
        }
    }
    vol
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ev(objectives: Vec<f64>, violation: f64) -> Evaluation {
        Evaluation {
            cost: 0.0,
            objectives,
            violation,
            failure: None,
            report: Default::default(),
        }
    }

    #[test]
    fn hypervolume_of_known_fronts() {
        // 2-D staircase: (1,3), (2,2), (3,1) against (4,4): 3 + 2 + 1
        let f = vec![vec![1.0, 3.0], vec![2.0, 2.0], vec![3.0, 1.0]];
        assert_eq!(hypervolume(&f, &[4.0, 4.0]), 6.0);
        // a dominated point and one beyond the reference add nothing
        let mut g = f.clone();
        g.push(vec![3.0, 3.0]);
        g.push(vec![0.5, 5.0]);
        assert_eq!(hypervolume(&g, &[4.0, 4.0]), 6.0);
        // 3-D: one unit cube, and two overlapping boxes by inclusion–exclusion
        assert_eq!(hypervolume(&[vec![1.0, 1.0, 1.0]], &[2.0, 2.0, 2.0]), 1.0);
        let two = [vec![0.0, 1.0, 1.0], vec![1.0, 0.0, 0.0]];
        // boxes 2·1·1 = 2 and 1·2·2 = 4, overlap 1·1·1
        assert_eq!(hypervolume(&two, &[2.0, 2.0, 2.0]), 5.0);
        // 4-D: a single point
        assert_eq!(hypervolume(&[vec![0.5; 4]], &[1.0; 4]), 0.0625);
    }

    #[test]
    fn sorting_fronts_and_constrained_domination() {
        let e = vec![
            ev(vec![1.0, 4.0], 0.0),
            ev(vec![2.0, 2.0], 0.0),
            ev(vec![3.0, 3.0], 0.0),  // dominated by 1
            ev(vec![0.0, 0.0], 0.5),  // infeasible: behind every feasible point
            ev(vec![0.0, 0.0], 0.25), // less violation: dominates 3
            ev(vec![4.0, 1.0], 0.0),
        ];
        assert_eq!(fronts(&e), vec![vec![0, 1, 5], vec![2], vec![4], vec![3]]);
        let c = crowding(&e, &[0, 1, 5]);
        assert!(c[0].is_infinite() && c[2].is_infinite());
        // (4 − 1)/3 + (1 − 4)/−3 … the middle point spans both objectives' full range
        assert_eq!(c[1], 2.0);
        assert_eq!(survivors(&e, 4), vec![0, 1, 5, 2]);
    }
}
