//! The executor: one run's state, the evaluation cache, ask/tell, the generation's statistics,
//! termination and the driving loop with its observers. It knows the algorithms only through
//! the one dispatch in `breed.rs` (each algorithm breeds from a read-only
//! [`Generation`]); the local phase, restarts and islands are compositions on top of it.
//!
//! Determinism: every random draw comes from a ChaCha8 stream keyed by
//! `(seed, generation, index, purpose)`; evaluation is the only parallel part and its results
//! are collected in index order; every reduction (best, mean, median) is serial in index order
//! with ties going to the lower index. So the history and result are bit-identical at any
//! thread count, and a state restored from a checkpoint continues exactly.

use std::collections::{HashMap, VecDeque};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::core::*;
use super::genes::GeneSet;
use super::observer::{Control, Event, Observer, Timing};
use super::settings::*;
use super::state::*;

/// The engine: configuration, problem-independent state, and the evaluation cache.
#[derive(Debug, Clone)]
pub struct Engine {
    pub config: GaConfig,
    pub genes: GeneSet,
    pub state: GaState,
    pub(super) free: Vec<usize>,
    pub(super) cache: HashMap<Vec<u64>, Evaluation>,
    pub(super) order: VecDeque<Vec<u64>>,
    /// Insertions into the cache so far (evicted ones included): the cache log's clock
    /// (`checkpoint::save`).
    pub(super) inserted: u64,
    started: Instant,
    /// The reference point of the hypervolume in `history` (from the problem, set by
    /// [`Engine::run`] or [`Engine::set_reference`]).
    pub(super) reference: Option<Vec<f64>>,
}

impl Engine {
    /// A new run: draws the first population (seed genomes first, repaired into bounds).
    pub fn new(
        config: GaConfig,
        genes: GeneSet,
        seed: u64,
        seeds: &[Vec<f64>],
    ) -> Result<Self, GaError> {
        config.validate()?;
        genes.validate()?;
        let free = genes.free();
        let n = config.population;
        let mut genomes: Vec<Vec<f64>> = Vec::with_capacity(n);
        for (i, s) in seeds.iter().take(n).enumerate() {
            genes.check_len(s).map_err(|e| GaError::Seed {
                index: i,
                what: e.to_string(),
            })?;
            let mut g = s.clone();
            genes.repair(&mut g);
            genomes.push(g);
        }
        let rest = n - genomes.len();
        let mut rng = stream(seed, 0, 0, P_INIT);
        genomes.extend(draw_population(&genes, &free, config.init, rest, &mut rng));
        Ok(Engine {
            config,
            genes,
            free,
            cache: HashMap::new(),
            order: VecDeque::new(),
            inserted: 0,
            started: Instant::now(),
            reference: None,
            state: GaState {
                seed,
                generation: 0,
                genomes,
                evals: Vec::new(),
                evaluations: 0,
                cache_hits: 0,
                best: None,
                best_generation: 0,
                since_improvement: 0,
                since_reseed: 0,
                history: Vec::new(),
                cache: Vec::new(),
                elapsed_s: 0.0,
                finished: None,
                polished: false,
                reseeded: false,
                reseeded_count: 0,
                algo: AlgoState::None,
                last_reseed: 0,
                local: None,
                run: 0,
                run_start_evaluations: 0,
                run_start_generation: 0,
                best_island: None,
            },
        })
    }

    /// Rebuilds an engine from a saved state (see `checkpoint`).
    pub fn from_state(
        config: GaConfig,
        genes: GeneSet,
        mut state: GaState,
    ) -> Result<Self, GaError> {
        config.validate()?;
        genes.validate()?;
        let mut e = Engine {
            free: genes.free(),
            config,
            genes,
            cache: HashMap::new(),
            order: VecDeque::new(),
            inserted: 0,
            started: Instant::now(),
            reference: None,
            state: GaState {
                cache: Vec::new(),
                ..state.clone()
            },
        };
        for (g, ev) in std::mem::take(&mut state.cache) {
            e.remember(&g, ev);
        }
        Ok(e)
    }

    /// The state with the cache inlined, ready to serialise.
    pub fn snapshot(&self) -> GaState {
        let mut s = self.state.clone();
        s.elapsed_s = self.elapsed().as_secs_f64();
        s.cache = self
            .order
            .iter()
            .map(|k| {
                (
                    k.iter().map(|b| f64::from_bits(*b)).collect(),
                    self.cache[k].clone(),
                )
            })
            .collect();
        s
    }

    /// The state without its cache and history (which the cache log holds,
    /// `checkpoint::save`).
    pub(super) fn bare_snapshot(&self) -> GaState {
        let mut s = self.state.clone();
        s.elapsed_s = self.elapsed().as_secs_f64();
        s.cache = Vec::new();
        s.history = Vec::new();
        s
    }

    /// Empties the cache (a reset record of the cache log being replayed).
    pub(super) fn clear_cache(&mut self) {
        self.cache.clear();
        self.order.clear();
    }

    /// Wall time of the run including time before a resume.
    pub fn elapsed(&self) -> Duration {
        Duration::from_secs_f64(self.state.elapsed_s) + self.started.elapsed()
    }

    pub(super) fn remember(&mut self, g: &[f64], ev: Evaluation) {
        if self.config.cache_capacity == 0 {
            return;
        }
        let k = bits(g);
        if self.cache.contains_key(&k) {
            return;
        }
        if self.order.len() >= self.config.cache_capacity {
            if let Some(old) = self.order.pop_front() {
                self.cache.remove(&old);
            }
        }
        self.order.push_back(k.clone());
        self.cache.insert(k, ev);
        self.inserted += 1;
    }

    /// The genomes of the current generation that still need an evaluation (cache misses,
    /// first occurrence only), in index order. Empty once told.
    pub fn ask(&self) -> Vec<Vec<f64>> {
        if !self.state.evals.is_empty() {
            return Vec::new();
        }
        let mut seen = std::collections::HashSet::new();
        let mut out = Vec::new();
        for g in &self.state.genomes {
            let k = bits(g);
            if !self.cache.contains_key(&k) && seen.insert(k) {
                out.push(g.clone());
            }
        }
        out
    }

    /// Hands back the evaluations of `ask()`'s genomes (same order) and completes the
    /// generation: statistics, best, stall bookkeeping. Returns the new history row and whether
    /// the best improved.
    ///
    /// # Panics
    /// If `evals` and `asked` differ in length (a driver bug, not bad data).
    pub fn tell(&mut self, asked: &[Vec<f64>], evals: Vec<Evaluation>) -> (GenerationStats, bool) {
        assert_eq!(
            asked.len(),
            evals.len(),
            "tell() needs one evaluation per asked genome"
        );
        let mut fresh: HashMap<Vec<u64>, Evaluation> = HashMap::new();
        for (g, e) in asked.iter().zip(evals) {
            self.state.evaluations += 1;
            fresh.insert(bits(g), e);
        }
        let mut out = Vec::with_capacity(self.state.genomes.len());
        let mut used = std::collections::HashSet::new();
        for g in &self.state.genomes {
            let k = bits(g);
            let e = if let Some(e) = fresh.get(&k) {
                if !used.insert(k.clone()) {
                    self.state.cache_hits += 1;
                }
                e.clone()
            } else if let Some(e) = self.cache.get(&k) {
                self.state.cache_hits += 1;
                e.clone()
            } else {
                // beyond the evaluation budget (see `budget_left`): never evaluated, never cached
                Evaluation::failed(
                    f64::INFINITY,
                    "not evaluated: the evaluation budget was spent",
                )
            };
            out.push(e);
        }
        for (g, e) in asked
            .iter()
            .zip(asked.iter().map(|g| fresh[&bits(g)].clone()))
        {
            self.remember(g, e);
        }
        self.state.evals = out;
        self.complete_generation()
    }

    fn complete_generation(&mut self) -> (GenerationStats, bool) {
        let c = self.config.constraints;
        let (islands, local) = (self.config.islands, self.state.local.is_some());
        let st = &mut self.state;
        // best of generation: serial scan, ties to the lower index
        let mut bi = 0;
        for i in 1..st.evals.len() {
            if better(&c, &st.evals[i], &st.evals[bi]) {
                bi = i;
            }
        }
        let cand = Individual {
            genes: st.genomes[bi].clone(),
            eval: st.evals[bi].clone(),
        };
        let improved = match &st.best {
            None => true,
            Some(b) => better(&c, &cand.eval, &b.eval),
        };
        let significant = match &st.best {
            None => true,
            Some(b) => {
                improved
                    && (!b.eval.is_feasible()
                        || b.eval.cost - cand.eval.cost > self.config.termination.stall_tolerance)
            }
        };
        if improved {
            st.best = Some(cand);
            st.best_generation = st.generation;
            st.best_island = match islands {
                Some(isl) if !local => Some(isl.island_of(st.genomes.len(), bi) as u32),
                _ => None,
            };
        }
        if significant {
            st.since_improvement = 0;
            st.since_reseed = 0;
        } else {
            st.since_improvement += 1;
            st.since_reseed += 1;
        }
        let mut costs: Vec<f64> = st
            .evals
            .iter()
            .filter(|e| e.is_feasible())
            .map(|e| e.cost)
            .collect();
        let feasible = costs.len();
        costs.sort_by(|a, b| a.total_cmp(b));
        let (gb, mean, median, worst) = if costs.is_empty() {
            (f64::NAN, f64::NAN, f64::NAN, f64::NAN)
        } else {
            let mut s = 0.0;
            for &x in &costs {
                s += x;
            }
            let n = costs.len();
            let med = if n % 2 == 1 {
                costs[n / 2]
            } else {
                0.5 * (costs[n / 2 - 1] + costs[n / 2])
            };
            (costs[0], s / n as f64, med, costs[n - 1])
        };
        let reseeded = st.reseeded;
        let stats = GenerationStats {
            generation: st.generation,
            evaluations: st.evaluations,
            cache_hits: st.cache_hits,
            best_cost: st.best.as_ref().map_or(f64::NAN, |b| b.eval.cost),
            gen_best: gb,
            mean,
            median,
            worst,
            feasible,
            diversity: diversity(&self.genes, &self.free, &st.genomes),
            reseeded,
            hypervolume: f64::NAN,
        };
        let mut stats = stats;
        if let (Algorithm::Nsga2(_), Some(r)) = (&self.config.algorithm, &self.reference) {
            let front: Vec<Vec<f64>> = self
                .pareto_front()
                .into_iter()
                .map(|i| i.eval.objectives)
                .collect();
            stats.hypervolume = super::nsga2::hypervolume(&front, r);
        }
        let st = &mut self.state;
        st.history.push(stats);
        (stats, improved)
    }
}

impl Engine {
    /// The current generation as the algorithms see it (evaluated once told).
    pub fn view(&self) -> Generation<'_> {
        Generation {
            seed: self.state.seed,
            next: self.state.generation + 1,
            genomes: &self.state.genomes,
            evals: &self.state.evals,
            genes: &self.genes,
            free: &self.free,
            constraints: self.config.constraints,
            population: self.config.population,
        }
    }

    /// Ranking of the current generation, best first (stable: ties keep index order).
    pub(super) fn ranking(&self) -> Vec<usize> {
        self.view().ranking()
    }

    /// The free genes of `g` in unit coordinates.
    pub(super) fn units(&self, g: &[f64]) -> Vec<f64> {
        self.view().units(g)
    }

    /// `parent` with the touched free genes set from `u`, repaired.
    pub(super) fn child(&self, parent: &[f64], u: &[f64], touched: &[bool]) -> Vec<f64> {
        self.view().child(parent, u, touched)
    }

    /// The feasible non-dominated individuals among everything NSGA-II evaluated (its archive
    /// and the current evaluated generation), ordered by the first objective (then the next
    /// ones). Empty for other algorithms.
    pub fn pareto_front(&self) -> Vec<Individual> {
        let archive = match &self.state.algo {
            AlgoState::Nsga2(st) => Some(st),
            _ if !matches!(self.config.algorithm, Algorithm::Nsga2(_)) => return Vec::new(),
            _ => None,
        };
        let told = self.state.evals.len() == self.state.genomes.len();
        let n = if told { self.state.genomes.len() } else { 0 };
        super::nsga2::front(archive, &self.state.genomes[..n], &self.state.evals[..n])
    }

    /// The deterministic termination tests (everything but time, cancel and observers).
    pub fn check_termination(&self) -> Option<TerminationReason> {
        let t = &self.config.termination;
        let st = &self.state;
        if let (Some(target), Some(b)) = (t.target_cost, &st.best) {
            if b.eval.is_feasible() && b.eval.cost <= target {
                return Some(TerminationReason::TargetCost);
            }
        }
        // the local phase has its own budget: the global phase's generation limit and stall
        // rule no longer apply
        if let Some(lp) = &st.local {
            return self.check_local_termination(lp);
        }
        if let Some(m) = t.max_generations {
            // with restarts, each run has its own generation limit
            if st.generation - st.run_start_generation + 1 >= m {
                return Some(TerminationReason::MaxGenerations);
            }
        }
        if let Some(m) = t.max_evaluations {
            // the polish's budget is reserved out of the evaluation budget, so that a run
            // ended by its budget still gets its local phase
            let reserve = match self.config.polish {
                Some(Polish::NelderMead {
                    max_evaluations, ..
                }) if !st.polished && !self.free.is_empty() => max_evaluations.min(m / 2),
                Some(Polish::Cmaes { .. }) if !st.polished && !self.free.is_empty() => {
                    self.local_budget()
                }
                _ => 0,
            };
            if st.evaluations + reserve >= m {
                return Some(TerminationReason::MaxEvaluations);
            }
            // with restarts, every run but the last stops at its share of the global budget
            if let Some(r) = self.config.restarts {
                let share = m.saturating_sub(reserve) / r.runs.max(1) as u64;
                if st.run + 1 < r.runs && st.evaluations - st.run_start_evaluations >= share {
                    return Some(TerminationReason::MaxEvaluations);
                }
            }
        }
        if let Some(w) = t.stall_generations {
            if st.since_improvement >= w {
                return Some(TerminationReason::Stalled);
            }
        }
        // without a generation limit, a search that only revisits cached genomes would never
        // reach an evaluation budget: stop after CACHED_ONLY generations without a new one
        if t.max_generations.is_none() && st.history.len() > CACHED_ONLY {
            let h = &st.history;
            if h[h.len() - 1].evaluations == h[h.len() - 1 - CACHED_ONLY].evaluations {
                return Some(TerminationReason::Stalled);
            }
        }
        None
    }

    /// Evaluations the next generation may still spend before the budget: a generation is
    /// cut there (the global phase may spend into the polish's reserve, as it always has; the
    /// local phase then gets what is left). `None` without an evaluation budget.
    fn budget_left(&self) -> Option<usize> {
        let m = self.config.termination.max_evaluations?;
        // a generation always evaluates something, so that a run moves on to its end
        Some(m.saturating_sub(self.state.evaluations).max(1) as usize)
    }

    /// Sets the reference point of the hypervolume recorded in `history` (what
    /// [`Engine::run`] takes from [`Problem::reference_point`]), for callers of `tell`.
    pub fn set_reference(&mut self, reference: Option<Vec<f64>>) {
        self.reference = reference;
    }

    /// The best individual so far.
    pub fn best(&self) -> Option<&Individual> {
        self.state.best.as_ref()
    }

    /// Runs to termination: evaluate, tell, observe, test, breed. `cancel` stops after the
    /// current generation (state stays resumable). The optional polish runs at the end.
    pub fn run<P: Problem + ?Sized>(
        &mut self,
        problem: &P,
        observer: &mut dyn Observer,
        cancel: Option<&AtomicBool>,
    ) -> GaResult {
        if let Some(reason) = self.state.finished {
            return self.result(reason);
        }
        self.reference = problem.reference_point();
        let reason = loop {
            let t0 = Instant::now();
            if self.state.evals.is_empty() {
                let mut asked = self.ask();
                // never past the budget: the genomes beyond it are left unevaluated (they
                // fail as "not evaluated"), and the run ends with this generation
                if let Some(cap) = self.budget_left() {
                    asked.truncate(cap);
                }
                let evals = if asked.is_empty() {
                    Vec::new()
                } else if let Some(c) = cancel {
                    match problem.evaluate_batch_cancellable(&asked, c) {
                        Some(e) => e,
                        // nothing told: the checkpoint holds this generation unevaluated
                        None => return self.result(TerminationReason::Cancelled),
                    }
                } else {
                    problem.evaluate_batch(&asked)
                };
                let before = self.state.evaluations;
                let (stats, improved) = self.tell(&asked, evals);
                if improved {
                    if let Some(b) = &self.state.best {
                        observer.on_new_best(b, stats.generation);
                    }
                }
                let dt = t0.elapsed().as_secs_f64();
                let timing = Timing {
                    elapsed: self.elapsed(),
                    evals_per_s: if dt > 0.0 {
                        (self.state.evaluations - before) as f64 / dt
                    } else {
                        0.0
                    },
                };
                if stats.reseeded {
                    observer.on_event(&if self.state.local.is_some() {
                        Event::LocalRestarted {
                            generation: stats.generation,
                            lambda: self.state.reseeded_count,
                        }
                    } else {
                        Event::Reseeded {
                            generation: stats.generation,
                            count: self.state.reseeded_count,
                        }
                    });
                }
                if observer.on_generation(&stats, self, &timing) == Control::Stop {
                    break TerminationReason::ObserverStop;
                }
            }
            if let Some(r) = self.check_termination() {
                if self.state.local.is_some() {
                    self.state.polished = true;
                } else if self.restart_run(r, observer) || self.start_local(r, observer) {
                    continue;
                }
                break r;
            }
            if let Some(limit) = self.config.termination.max_time_s {
                if self.elapsed().as_secs_f64() >= limit {
                    break TerminationReason::TimeBudget;
                }
            }
            if cancel.is_some_and(|c| c.load(Ordering::SeqCst)) {
                // breed first, so a resume continues with the next generation
                self.breed();
                return self.result(TerminationReason::Cancelled);
            }
            self.breed();
        };
        if !matches!(reason, TerminationReason::ObserverStop)
            && !self.polish(problem, observer, cancel)
        {
            // cancelled during the polish: the state is as before it, and a resume redoes it
            return self.result(TerminationReason::Cancelled);
        }
        self.state.finished = Some(reason);
        let r = self.result(reason);
        observer.on_finish(&r);
        r
    }

    pub(super) fn result(&self, reason: TerminationReason) -> GaResult {
        GaResult {
            best: self.state.best.clone().unwrap_or(Individual {
                genes: self.state.genomes.first().cloned().unwrap_or_default(),
                eval: Evaluation::failed(f64::INFINITY, "no evaluation"),
            }),
            reason,
            generations: self.state.generation + 1,
            evaluations: self.state.evaluations,
            cache_hits: self.state.cache_hits,
            seed: self.state.seed,
            best_island: self.state.best_island,
        }
    }
}

/// `n` genomes drawn uniformly or by Latin hypercube over the free genes (the others at their
/// midpoints), repaired.
pub(super) fn draw_population(
    genes: &GeneSet,
    free: &[usize],
    init: Init,
    n: usize,
    rng: &mut ChaCha8Rng,
) -> Vec<Vec<f64>> {
    let mut units = vec![vec![0.0; free.len()]; n];
    match init {
        Init::Uniform => {
            for u in units.iter_mut() {
                for v in u.iter_mut() {
                    *v = rng.gen();
                }
            }
        }
        Init::LatinHypercube => {
            for j in 0..free.len() {
                let mut perm: Vec<usize> = (0..n).collect();
                // Fisher–Yates with the engine's stream
                for i in (1..n).rev() {
                    let k = rng.gen_range(0..=i);
                    perm.swap(i, k);
                }
                for (i, u) in units.iter_mut().enumerate() {
                    u[j] = (perm[i] as f64 + rng.gen::<f64>()) / n as f64;
                }
            }
        }
    }
    units
        .into_iter()
        .map(|u| {
            let mut g: Vec<f64> = genes.genes.iter().map(|g| g.midpoint()).collect();
            for (j, &gi) in free.iter().enumerate() {
                g[gi] = genes.genes[gi].from_unit(u[j]);
            }
            genes.repair(&mut g);
            g
        })
        .collect()
}

fn diversity(genes: &GeneSet, free: &[usize], pop: &[Vec<f64>]) -> f64 {
    if free.is_empty() || pop.len() < 2 {
        return 0.0;
    }
    let n = pop.len() as f64;
    let mut total = 0.0;
    for &j in free {
        let g = &genes.genes[j];
        let mut s = 0.0;
        for x in pop {
            s += g.to_unit(x[j]);
        }
        let m = s / n;
        let mut v = 0.0;
        for x in pop {
            let d = g.to_unit(x[j]) - m;
            v += d * d;
        }
        total += (v / n).sqrt();
    }
    total / free.len() as f64
}
