//! The local phase after the global search: a serial bounded Nelder–Mead (the original
//! polish), or a restarted local CMA-ES that runs as ordinary generations.
//!
//! The CMA-ES local phase starts from the best individual with a small step (`sigma`) and
//! Hansen's default population; each time its distribution converges (the restart tests of
//! [`CmaState::update`]) it starts again from the best so far with a doubled population, until
//! its budget is spent. Its generations go through the same ask/tell, cache, history,
//! observers and checkpoints as the global phase, so a run killed in the local phase resumes
//! in it, bit for bit, and its candidates are evaluated in parallel. Nelder–Mead, by contrast,
//! evaluates one point at a time and its simplex degenerates beyond about five dimensions.

use std::sync::atomic::{AtomicBool, Ordering};

use serde::{Deserialize, Serialize};

use super::cmaes::{default_lambda, CmaOptions, CmaState};
use super::core::{better, bits, Evaluation, Individual, Problem};
use super::engine::Engine;
use super::observer::{Event, Observer};
use super::settings::Polish;
use super::state::TerminationReason;

/// The state of a running local CMA-ES phase (stored in checkpoints).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LocalPhase {
    /// Evaluations done when the phase began.
    pub start_evaluations: u64,
    /// Its budget in evaluations.
    pub budget: u64,
    /// Why the global phase ended (the run's reason once the local phase is done).
    pub reason: TerminationReason,
    pub cma: CmaState,
}

/// A vertex of the Nelder–Mead simplex: unit coordinates and their evaluation.
type Vertex = (Vec<f64>, Evaluation);

/// The executor's order on vertices (ties equal, so a stable sort keeps their order).
fn vertex_order(c: &super::core::Constraints, a: &Vertex, b: &Vertex) -> std::cmp::Ordering {
    if better(c, &a.1, &b.1) {
        std::cmp::Ordering::Less
    } else if better(c, &b.1, &a.1) {
        std::cmp::Ordering::Greater
    } else {
        std::cmp::Ordering::Equal
    }
}

/// The simplex's largest coordinate distance from its first vertex.
fn spread(simplex: &[Vertex]) -> f64 {
    simplex
        .iter()
        .map(|(u, _)| {
            u.iter()
                .zip(&simplex[0].0)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max)
        })
        .fold(0.0, f64::max)
}

/// One polish: where it starts, its budget and its cancel flag.
struct NelderMead<'a> {
    /// The best genome, whose fixed genes every vertex keeps.
    genes: &'a [f64],
    /// The number of free genes (the simplex's dimension).
    nf: usize,
    /// The run's evaluation count when the polish began.
    start: u64,
    budget: u64,
    cancel: Option<&'a AtomicBool>,
}

impl NelderMead<'_> {
    fn spent(&self, e: &Engine) -> bool {
        e.state.evaluations - self.start >= self.budget
    }

    fn cancelled(&self) -> bool {
        self.cancel.is_some_and(|c| c.load(Ordering::SeqCst))
    }

    /// The genome of unit point `u`.
    fn genome(&self, e: &Engine, u: &[f64]) -> Vec<f64> {
        e.child(self.genes, u, &vec![true; self.nf])
    }
}

impl Engine {
    /// The local CMA-ES phase's budget in evaluations (0 without one).
    pub fn local_budget(&self) -> u64 {
        let Some(Polish::Cmaes {
            share,
            max_evaluations,
            ..
        }) = self.config.polish
        else {
            return 0;
        };
        match (share, self.config.termination.max_evaluations) {
            (Some(f), Some(m)) => ((m as f64) * f).floor() as u64,
            _ => max_evaluations.unwrap_or(0),
        }
    }

    /// Evaluations the local phase may still spend (its own budget and the run's).
    fn local_remaining(&self, lp: &LocalPhase) -> u64 {
        let used = self.state.evaluations - lp.start_evaluations;
        let own = lp.budget.saturating_sub(used);
        match self.config.termination.max_evaluations {
            Some(m) => own.min(m.saturating_sub(self.state.evaluations)),
            None => own,
        }
    }

    /// Starts the local CMA-ES phase after the global phase ended for `reason`. Returns false
    /// (and changes nothing) when there is none to run: no such polish, already done, a target
    /// reached, no best yet, no free gene, or no budget left.
    pub(super) fn start_local(
        &mut self,
        reason: TerminationReason,
        observer: &mut dyn Observer,
    ) -> bool {
        let Some(Polish::Cmaes { sigma, .. }) = self.config.polish else {
            return false;
        };
        if self.state.polished
            || self.state.local.is_some()
            || self.free.is_empty()
            || reason == TerminationReason::TargetCost
        {
            return false;
        }
        let Some(best) = self.state.best.as_ref() else {
            return false;
        };
        let mean = self.units(&best.genes);
        let mut cma = CmaState::start(
            mean,
            default_lambda(self.free.len()),
            sigma,
            super::cmaes::integer_floor(&self.view()),
            0,
            CmaOptions::PASSIVE,
        );
        if let Some((s, c)) = self.elite_spread() {
            cma.sigma = s;
            cma.set_covariance(c);
        }
        let lp = LocalPhase {
            start_evaluations: self.state.evaluations,
            budget: self.local_budget(),
            reason,
            cma,
        };
        if self.local_remaining(&lp) == 0 {
            self.state.polished = true;
            return false;
        }
        observer.on_event(&Event::LocalStarted {
            evaluations: self.local_remaining(&lp),
        });
        self.state.local = Some(lp);
        self.sample_local();
        true
    }

    /// The spread of the better half of the last generation, as a start for the local phase's
    /// distribution: σ² = tr(C)/n and the shape C/σ² blended with 10 % of the identity (the
    /// global phase has already mapped the basin; learning that shape from an isotropic start
    /// costs CMA-ES O(n²) evaluations). `None` when the elites coincide or are too few.
    fn elite_spread(&self) -> Option<(f64, Vec<f64>)> {
        let rank = self.ranking();
        let feasible: Vec<usize> = rank
            .into_iter()
            .filter(|&i| self.state.evals[i].is_feasible())
            .collect();
        let k = feasible.len() / 2;
        let n = self.free.len();
        if k < 2 || n == 0 {
            return None;
        }
        let us: Vec<Vec<f64>> = feasible[..k]
            .iter()
            .map(|&i| self.units(&self.state.genomes[i]))
            .collect();
        let mut m = vec![0.0; n];
        for u in &us {
            for j in 0..n {
                m[j] += u[j] / k as f64;
            }
        }
        let mut c = vec![0.0; n * n];
        for u in &us {
            for i in 0..n {
                for j in 0..n {
                    c[i * n + j] += (u[i] - m[i]) * (u[j] - m[j]) / (k - 1) as f64;
                }
            }
        }
        let trace: f64 = (0..n).map(|i| c[i * n + i]).sum();
        let s2 = trace / n as f64;
        if !(s2.is_finite() && s2 > 1e-24) {
            return None;
        }
        for i in 0..n {
            for j in 0..n {
                c[i * n + j] = 0.9 * c[i * n + j] / s2 + if i == j { 0.1 } else { 0.0 };
            }
        }
        Some((s2.sqrt().min(0.3), c))
    }

    /// Samples the local phase's next generation (cut to the budget left) and starts it.
    fn sample_local(&mut self) {
        let seed = self.state.seed;
        let gen_next = self.state.generation + 1;
        let Some(mut lp) = self.state.local.take() else {
            return;
        };
        let mut units = lp.cma.sample(seed, gen_next);
        let room = self.local_remaining(&lp).max(1) as usize;
        units.truncate(room);
        lp.cma.pending.truncate(room);
        self.state.local = Some(lp);
        self.next_generation(units);
    }

    /// The local phase's breeding step: update the distribution, restart from the best with a
    /// doubled population when it has converged, sample the next generation.
    pub(super) fn breed_local(&mut self) {
        let c = self.config.constraints;
        let Some(mut lp) = self.state.local.take() else {
            return;
        };
        // the flag marks the generation a restart starts; a previous one's must not linger
        self.state.reseeded = false;
        let sigma = match self.config.polish {
            Some(Polish::Cmaes { sigma, .. }) => sigma,
            _ => lp.cma.sigma,
        };
        if lp.cma.update(&self.state.evals, &c) {
            let mean = match &self.state.best {
                Some(b) => self.units(&b.genes),
                None => lp.cma.mean.clone(),
            };
            let lambda = lp.cma.lambda * 2;
            lp.cma = CmaState::start(
                mean,
                lambda,
                sigma,
                lp.cma.floor.clone(),
                lp.cma.restarts + 1,
                lp.cma.options,
            );
            self.state.reseeded = true;
            self.state.reseeded_count = lambda;
        }
        self.state.local = Some(lp);
        let restarted = self.state.reseeded;
        let count = self.state.reseeded_count;
        self.sample_local();
        // next_generation clears the flag; keep it so the history marks the restart
        self.state.reseeded = restarted;
        self.state.reseeded_count = count;
    }

    /// Termination while the local phase runs: a spent budget ends it with the global phase's
    /// reason (or the run's evaluation budget); so does a phase served only from the cache.
    pub(super) fn check_local_termination(&self, lp: &LocalPhase) -> Option<TerminationReason> {
        if self.local_remaining(lp) == 0 {
            let used = self.state.evaluations - lp.start_evaluations;
            return Some(if used >= lp.budget {
                lp.reason
            } else {
                TerminationReason::MaxEvaluations
            });
        }
        let h = &self.state.history;
        if h.len() > super::settings::CACHED_ONLY
            && h[h.len() - 1].evaluations
                == h[h.len() - 1 - super::settings::CACHED_ONLY].evaluations
        {
            return Some(lp.reason);
        }
        None
    }

    fn eval_one<P: Problem + ?Sized>(&mut self, problem: &P, g: &[f64]) -> Evaluation {
        let k = bits(g);
        if let Some(e) = self.cache.get(&k) {
            self.state.cache_hits += 1;
            return e.clone();
        }
        self.state.evaluations += 1;
        let e = problem.evaluate(g);
        self.remember(g, e.clone());
        e
    }

    /// Bounded Nelder–Mead from the best in unit coordinates; keeps the result only if better.
    /// Returns false if `cancel` stopped it; every counter and the cache are then rolled back,
    /// so a resumed run polishes exactly as an uninterrupted one.
    pub(super) fn polish<P: Problem + ?Sized>(
        &mut self,
        problem: &P,
        observer: &mut dyn Observer,
        cancel: Option<&AtomicBool>,
    ) -> bool {
        let Some(Polish::NelderMead {
            max_evaluations,
            step,
        }) = self.config.polish
        else {
            return true;
        };
        if self.state.polished || self.free.is_empty() {
            return true;
        }
        let Some(best) = self.state.best.clone() else {
            return true;
        };
        let saved = (
            self.state.evaluations,
            self.state.cache_hits,
            self.cache.clone(),
            self.order.clone(),
            self.inserted,
        );
        let budget_left = self
            .config
            .termination
            .max_evaluations
            .map_or(u64::MAX, |m| m.saturating_sub(self.state.evaluations));
        let budget = max_evaluations.min(budget_left);
        observer.on_event(&Event::PolishStarted {
            evaluations: budget,
        });
        let nm = NelderMead {
            genes: &best.genes,
            nf: self.free.len(),
            start: self.state.evaluations,
            budget,
            cancel,
        };
        let mut simplex = self.nm_simplex(problem, &nm, &best.eval, step);
        while simplex.len() == nm.nf + 1 && !nm.spent(self) && !nm.cancelled() {
            if !self.nm_step(problem, &nm, &mut simplex) {
                break;
            }
        }
        if nm.cancelled() {
            (
                self.state.evaluations,
                self.state.cache_hits,
                self.cache,
                self.order,
                self.inserted,
            ) = saved;
            return false;
        }
        let c = self.config.constraints;
        simplex.sort_by(|a, b| vertex_order(&c, a, b));
        if let Some((u, e)) = simplex.into_iter().next() {
            if better(&c, &e, &best.eval) {
                let g = nm.genome(self, &u);
                self.adopt_polished(observer, best.eval.cost, Individual { genes: g, eval: e });
            }
        }
        self.state.polished = true;
        true
    }

    /// The polish's first simplex: the best, then one step along each free gene (inwards
    /// at the upper bound), as far as the budget allows.
    fn nm_simplex<P: Problem + ?Sized>(
        &mut self,
        problem: &P,
        nm: &NelderMead,
        best: &Evaluation,
        step: f64,
    ) -> Vec<Vertex> {
        let u0 = self.units(nm.genes);
        let mut simplex: Vec<Vertex> = vec![(u0.clone(), best.clone())];
        for j in 0..nm.nf {
            let mut u = u0.clone();
            u[j] = if u[j] + step <= 1.0 {
                u[j] + step
            } else {
                u[j] - step
            };
            if nm.spent(self) || nm.cancelled() {
                break;
            }
            let e = self.eval_one(problem, &nm.genome(self, &u));
            simplex.push((u, e));
        }
        simplex
    }

    /// One Nelder–Mead iteration (reflect, expand, contract or shrink, in unit coordinates
    /// clamped to the box). Returns false when the polish ends here: the budget ran out
    /// mid-step, or the simplex collapsed.
    fn nm_step<P: Problem + ?Sized>(
        &mut self,
        problem: &P,
        nm: &NelderMead,
        simplex: &mut [Vertex],
    ) -> bool {
        let c = self.config.constraints;
        let nf = nm.nf;
        simplex.sort_by(|a, b| vertex_order(&c, a, b));
        let worst = simplex[nf].clone();
        let mut centroid = vec![0.0; nf];
        for (u, _) in &simplex[..nf] {
            for j in 0..nf {
                centroid[j] += u[j] / nf as f64;
            }
        }
        let point = |t: f64| -> Vec<f64> {
            (0..nf)
                .map(|j| (centroid[j] + t * (worst.0[j] - centroid[j])).clamp(0.0, 1.0))
                .collect()
        };
        let ur = point(-1.0);
        let er = self.eval_one(problem, &nm.genome(self, &ur));
        if better(&c, &er, &simplex[0].1) {
            let ue = point(-2.0);
            if nm.spent(self) {
                simplex[nf] = (ur, er);
                return false;
            }
            let ee = self.eval_one(problem, &nm.genome(self, &ue));
            simplex[nf] = if better(&c, &ee, &er) {
                (ue, ee)
            } else {
                (ur, er)
            };
        } else if better(&c, &er, &simplex[nf - 1].1) {
            simplex[nf] = (ur, er);
        } else {
            if nm.spent(self) {
                return false;
            }
            let uc = point(0.5);
            let ec = self.eval_one(problem, &nm.genome(self, &uc));
            if better(&c, &ec, &worst.1) {
                simplex[nf] = (uc, ec);
            } else {
                // shrink towards the best
                let b0 = simplex[0].0.clone();
                for k in 1..=nf {
                    if nm.spent(self) {
                        break;
                    }
                    let u: Vec<f64> = (0..nf)
                        .map(|j| b0[j] + 0.5 * (simplex[k].0[j] - b0[j]))
                        .collect();
                    let e = self.eval_one(problem, &nm.genome(self, &u));
                    simplex[k] = (u, e);
                }
            }
        }
        // a collapsed simplex cannot improve further
        spread(simplex) >= 1e-12
    }

    /// The polish's better point becomes the run's best.
    fn adopt_polished(&mut self, observer: &mut dyn Observer, from: f64, ind: Individual) {
        observer.on_event(&Event::PolishImproved {
            from,
            to: ind.eval.cost,
        });
        observer.on_new_best(&ind, self.state.generation);
        self.state.best = Some(ind);
        self.state.best_island = None;
    }
}
