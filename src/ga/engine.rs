//! The generational GA: state, ask/tell, breeding, termination, stall re-seeding, polish.
//!
//! Determinism: every random draw comes from a ChaCha8 stream keyed by
//! `(seed, generation, index, purpose)`; evaluation is the only parallel part and its results
//! are collected in index order; every reduction (best, mean, median) is serial in index order
//! with ties going to the lower index. So the history and result are bit-identical at any
//! thread count, and a state restored from a checkpoint continues exactly.

use std::collections::{BTreeMap, HashMap, VecDeque};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::genes::{GeneError, GeneSet};
use super::operators::{Crossover, Mutation, Selection};

/// Named metrics a problem attaches to an evaluation; the engine carries them unread.
pub type Report = BTreeMap<String, f64>;

/// The result of evaluating one genome.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// Cost to minimise.
    pub cost: f64,
    /// Objective vector for multi-objective engines (empty for single-objective problems).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub objectives: Vec<f64>,
    /// Constraint violation, 0 = feasible.
    pub violation: f64,
    /// Why the candidate failed (diverged, crashed worker, ...), if it did.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failure: Option<String>,
    /// Metrics for logs and results.
    #[serde(default)]
    pub report: Report,
}

impl Evaluation {
    /// A feasible evaluation with this cost.
    pub fn feasible(cost: f64) -> Self {
        Evaluation {
            cost,
            objectives: Vec::new(),
            violation: 0.0,
            failure: None,
            report: Report::new(),
        }
    }

    /// An infeasible candidate with a reason.
    pub fn failed(violation: f64, reason: impl Into<String>) -> Self {
        Evaluation {
            cost: f64::INFINITY,
            objectives: Vec::new(),
            violation,
            failure: Some(reason.into()),
            report: Report::new(),
        }
    }

    /// Feasible: no violation and a finite cost.
    pub fn is_feasible(&self) -> bool {
        self.violation == 0.0 && self.cost.is_finite()
    }
}

/// An optimisation problem: genes and a deterministic evaluation.
///
/// `evaluate_batch` is the single place where evaluation runs in parallel (rayon, results in
/// input order). Problems that talk to external workers override it.
pub trait Problem: Sync {
    /// The genome layout.
    fn genes(&self) -> &GeneSet;
    /// Evaluates one genome; must be deterministic and must not panic.
    fn evaluate(&self, genome: &[f64]) -> Evaluation;
    /// Evaluates many genomes; the order of the output matches the input.
    fn evaluate_batch(&self, genomes: &[Vec<f64>]) -> Vec<Evaluation> {
        use rayon::prelude::*;
        genomes.par_iter().map(|g| self.evaluate(g)).collect()
    }
    /// Like [`Problem::evaluate_batch`], for a run that can be cancelled. `None` means the batch
    /// was cut short by `cancel` and its results must be thrown away (the engine then keeps
    /// the generation unevaluated, so a resume evaluates it again). The default finishes the
    /// batch: a simulation is short, and its results stay valid.
    fn evaluate_batch_cancellable(
        &self,
        genomes: &[Vec<f64>],
        cancel: &AtomicBool,
    ) -> Option<Vec<Evaluation>> {
        let _ = cancel;
        Some(self.evaluate_batch(genomes))
    }
    /// The reference point for the hypervolume of a multi-objective run (one entry per
    /// objective, each worse than any point worth keeping); `None` for single-objective
    /// problems.
    fn reference_point(&self) -> Option<Vec<f64>> {
        None
    }
    /// Identifies the problem, so a checkpoint is never resumed against another one.
    fn fingerprint(&self) -> String {
        serde_json::to_string(self.genes()).unwrap_or_default()
    }
}

/// Generations served entirely from the cache after which a run without a generation limit
/// counts as stalled.
pub(super) const CACHED_ONLY: usize = 50;

/// Largest population a run may ask for (a bound against typos such as `1e11`).
pub const MAX_POPULATION: usize = 1_000_000;

/// Most independent runs of the global phase (`[ga] restarts.runs`).
pub const MAX_RUNS: u32 = 1_000;

/// How the first population is drawn (seed genomes, if any, come first).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Init {
    Uniform,
    #[default]
    LatinHypercube,
}

/// Constraint handling.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Constraints {
    /// Deb's feasibility rules: feasible beats infeasible; lower violation beats higher.
    #[default]
    DebRules,
    /// Compare `cost + weight·violation`.
    Penalty { weight: f64 },
}

/// Re-seeding after a stall.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StallReseed {
    /// Generations without improvement that trigger a re-seed.
    pub generations: u64,
    /// Fraction of the non-elite population replaced (half around the best, half uniform).
    pub fraction: f64,
    /// Standard deviation of the perturbation around the best, in unit coordinates.
    pub sigma: f64,
    /// Judge the stall by relative improvement: re-seed when the best cost improved by at most
    /// `relative`·|best| over the last `generations` generations (and at least `generations`
    /// generations have passed since the last re-seed). Unset: any improvement larger than
    /// `termination.stall_tolerance` resets the count.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub relative: Option<f64>,
}

/// The local phase after the global search (its budget is reserved out of
/// `termination.max_evaluations`, so a run ended by its budget still gets it).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Polish {
    /// Bounded Nelder–Mead from the best in unit coordinates, once, serially.
    NelderMead {
        max_evaluations: u64,
        /// Initial simplex edge in unit coordinates.
        #[serde(default = "default_step")]
        step: f64,
    },
    /// A local CMA-ES from the best ([`super::local`]): generations of λ = 4 + ⌊3 ln n⌋
    /// candidates evaluated in parallel, restarted from the best with a doubled λ while its
    /// budget remains. It scales with dimension and learns rotated landscapes.
    Cmaes {
        /// Share of `termination.max_evaluations` reserved for it, in (0, 1).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        share: Option<f64>,
        /// Its budget in evaluations (when `share` is unset, or no `max_evaluations` is set).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        max_evaluations: Option<u64>,
        /// Initial step size in unit coordinates.
        #[serde(default = "default_local_sigma")]
        sigma: f64,
    },
}

fn default_local_sigma() -> f64 {
    0.05
}

fn default_step() -> f64 {
    0.05
}

/// When to stop. Unset limits do not apply; at least one of generations / evaluations / time
/// must be set.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Termination {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_generations: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_evaluations: Option<u64>,
    /// Wall-clock budget \[s\] (the only limit that depends on the machine).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_time_s: Option<f64>,
    /// Stop when the best feasible cost is at or below this.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub target_cost: Option<f64>,
    /// Stop after this many generations without an improvement larger than `stall_tolerance`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stall_generations: Option<u64>,
    #[serde(default)]
    pub stall_tolerance: f64,
}

fn default_population() -> usize {
    40
}
fn default_elitism() -> usize {
    2
}
fn default_cache() -> usize {
    100_000
}

/// Every setting of the engine.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GaConfig {
    #[serde(default = "default_population")]
    pub population: usize,
    #[serde(default)]
    pub init: Init,
    #[serde(default)]
    pub selection: Selection,
    #[serde(default)]
    pub crossover: Crossover,
    #[serde(default)]
    pub mutation: Mutation,
    /// Best individuals copied unchanged into the next generation.
    #[serde(default = "default_elitism")]
    pub elitism: usize,
    #[serde(default)]
    pub constraints: Constraints,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stall: Option<StallReseed>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub polish: Option<Polish>,
    pub termination: Termination,
    /// Evaluations remembered (FIFO) so clones and elites are never re-evaluated.
    #[serde(default = "default_cache")]
    pub cache_capacity: usize,
    /// The search algorithm that proposes each generation (default: this GA). The executor
    /// (evaluation, cache, history, termination, polish, checkpoints) is shared by all.
    #[serde(default, skip_serializing_if = "Algorithm::is_ga")]
    pub algorithm: Algorithm,
    /// Independent runs of the global phase, each from a fresh population, sharing the budget;
    /// the best of all is kept and the local phase polishes it ([`super::restarts`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub restarts: Option<super::restarts::Restarts>,
    /// The island model of the GA ([`super::islands`]): sub-populations that breed apart
    /// and exchange migrants; `elitism` then counts per island.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub islands: Option<super::islands::Islands>,
}

/// Which algorithm proposes the genomes of each generation.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Algorithm {
    /// The generational GA configured by the `[ga]` operators.
    #[default]
    Ga,
    /// CMA-ES with IPOP restarts ([`super::cmaes`]); `population` is its first λ.
    Cmaes(super::cmaes::CmaesConfig),
    /// SHADE adaptive differential evolution ([`super::shade`]); `population` is NP.
    Shade(super::shade::ShadeConfig),
    /// NSGA-II on the problem's objective vectors ([`super::nsga2`]); `population` is N.
    Nsga2(super::nsga2::Nsga2Config),
}

impl Algorithm {
    fn is_ga(&self) -> bool {
        matches!(self, Algorithm::Ga)
    }

    /// The algorithm's name for reports.
    pub fn name(&self) -> &'static str {
        match self {
            Algorithm::Ga => "ga",
            Algorithm::Cmaes(_) => "cmaes",
            Algorithm::Shade(_) => "shade",
            Algorithm::Nsga2(_) => "nsga2",
        }
    }
}

/// The state an algorithm other than the GA carries between generations.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub enum AlgoState {
    #[default]
    None,
    Ga(super::genetic::GaAdapt),
    Cmaes(super::cmaes::CmaState),
    Shade(super::shade::ShadeState),
    Nsga2(super::nsga2::Nsga2State),
}

impl Default for GaConfig {
    fn default() -> Self {
        GaConfig {
            population: default_population(),
            init: Init::default(),
            selection: Selection::default(),
            crossover: Crossover::default(),
            mutation: Mutation::default(),
            elitism: default_elitism(),
            constraints: Constraints::default(),
            stall: None,
            polish: None,
            termination: Termination {
                max_generations: Some(100),
                ..Termination::default()
            },
            cache_capacity: default_cache(),
            algorithm: Algorithm::Ga,
            restarts: None,
            islands: None,
        }
    }
}

/// A configuration or setup problem of the engine.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum GaError {
    #[error("ga.{key}: {what}")]
    Config { key: String, what: String },
    #[error(transparent)]
    Genes(#[from] GeneError),
    #[error("seed genome {index}: {what}")]
    Seed { index: usize, what: String },
}

impl GaConfig {
    /// Checks every setting; the error names the key.
    pub fn validate(&self) -> Result<(), GaError> {
        let bad = |key: &str, what: String| {
            Err(GaError::Config {
                key: key.into(),
                what,
            })
        };
        if self.population < 2 {
            return bad("population", format!("{} must be >= 2", self.population));
        }
        if self.population > MAX_POPULATION {
            return bad(
                "population",
                format!("{} must be <= {MAX_POPULATION}", self.population),
            );
        }
        if self.elitism >= self.population {
            return bad(
                "elitism",
                format!(
                    "{} must be < population ({})",
                    self.elitism, self.population
                ),
            );
        }
        let Selection::Tournament { size } = self.selection;
        if size == 0 {
            return bad("selection.size", "must be >= 1".into());
        }
        if let Some(w) = self.crossover.check() {
            return bad("crossover", w);
        }
        if let Some(w) = self.mutation.check() {
            return bad("mutation", w);
        }
        match &self.algorithm {
            Algorithm::Ga => {}
            Algorithm::Cmaes(c) => {
                if let Some(w) = c.check() {
                    return bad("algorithm", w);
                }
            }
            Algorithm::Shade(c) => {
                if let Some(w) = c.check() {
                    return bad("algorithm", w);
                }
                if self.population < 4 {
                    return bad("population", "SHADE needs a population >= 4".into());
                }
            }
            Algorithm::Nsga2(_) => {
                if self.population < 4 {
                    return bad("population", "NSGA-II needs a population >= 4".into());
                }
                if self.polish.is_some() {
                    return bad(
                        "polish",
                        "a polish refines one best point; NSGA-II returns a front (remove it)"
                            .into(),
                    );
                }
                if self.restarts.is_some() {
                    return bad(
                        "restarts",
                        "restarts keep one best point; NSGA-II keeps a front (remove them)".into(),
                    );
                }
            }
        }
        if let Constraints::Penalty { weight } = self.constraints {
            if !(weight.is_finite() && weight >= 0.0) {
                return bad("constraints.weight", format!("{weight} must be >= 0"));
            }
        }
        if let Some(s) = self.stall {
            if s.generations == 0
                || !(0.0..=1.0).contains(&s.fraction)
                || s.sigma.is_nan()
                || s.sigma < 0.0
            {
                return bad(
                    "stall",
                    "needs generations >= 1, fraction in [0, 1], sigma >= 0".into(),
                );
            }
        }
        if let Some(r) = self.stall.and_then(|s| s.relative) {
            if !(r.is_finite() && r >= 0.0) {
                return bad("stall.relative", format!("{r} must be finite and >= 0"));
            }
        }
        if let Some(Polish::Cmaes {
            share,
            max_evaluations,
            sigma,
        }) = self.polish
        {
            if !(sigma.is_finite() && sigma > 0.0 && sigma <= 1.0) {
                return bad("polish.sigma", format!("{sigma} must be in (0, 1]"));
            }
            if let Some(f) = share {
                if !(f > 0.0 && f < 1.0) {
                    return bad("polish.share", format!("{f} must be in (0, 1)"));
                }
            }
            let from_share = share.is_some() && self.termination.max_evaluations.is_some();
            if !from_share && max_evaluations.is_none_or(|m| m == 0) {
                return bad(
                    "polish",
                    "a cmaes polish needs max_evaluations >= 1, or a share together with \
                     termination.max_evaluations"
                        .into(),
                );
            }
        }
        if let Some(isl) = &self.islands {
            if !matches!(self.algorithm, Algorithm::Ga) {
                return bad(
                    "islands",
                    format!(
                        "the island model is the GA's; the {} algorithm does not use it (remove it)",
                        self.algorithm.name()
                    ),
                );
            }
            if let Some((key, what)) = isl.check(self.population, self.elitism) {
                return bad(key, what);
            }
        }
        if let Some(r) = self.restarts {
            if !(1..=MAX_RUNS).contains(&r.runs) {
                return bad(
                    "restarts.runs",
                    format!("{} must be in [1, {MAX_RUNS}]", r.runs),
                );
            }
            if let Some(m) = self.termination.max_evaluations {
                let need = r.runs as u64 * self.population as u64;
                if need > m {
                    return bad(
                        "restarts.runs",
                        format!(
                            "{} runs of a population of {} need at least {need} evaluations, more than termination.max_evaluations = {m}",
                            r.runs, self.population
                        ),
                    );
                }
            }
        }
        let t = &self.termination;
        if t.max_evaluations == Some(0) {
            return bad("termination.max_evaluations", "0 must be >= 1".into());
        }
        if t.max_generations == Some(0) {
            return bad("termination.max_generations", "0 must be >= 1".into());
        }
        if let Some(c) = t.target_cost {
            if !c.is_finite() {
                return bad(
                    "termination.target_cost",
                    format!("{c} must be a finite number"),
                );
            }
        }
        if !(t.stall_tolerance.is_finite() && t.stall_tolerance >= 0.0) {
            return bad(
                "termination.stall_tolerance",
                format!("{} must be finite and >= 0", t.stall_tolerance),
            );
        }
        if t.max_generations.is_none() && t.max_evaluations.is_none() && t.max_time_s.is_none() {
            return bad(
                "termination",
                "set at least one of max_generations, max_evaluations, max_time_s".into(),
            );
        }
        if let Some(s) = t.max_time_s {
            if !(s.is_finite() && s > 0.0) {
                return bad("termination.max_time_s", format!("{s} must be > 0"));
            }
        }
        Ok(())
    }
}

/// Why a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TerminationReason {
    MaxGenerations,
    MaxEvaluations,
    TimeBudget,
    TargetCost,
    Stalled,
    Cancelled,
    ObserverStop,
}

impl std::fmt::Display for TerminationReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let s = match self {
            TerminationReason::MaxGenerations => "maximum generations reached",
            TerminationReason::MaxEvaluations => "evaluation budget spent",
            TerminationReason::TimeBudget => "wall-clock budget spent",
            TerminationReason::TargetCost => "target cost reached",
            TerminationReason::Stalled => "no improvement within the stall window",
            TerminationReason::Cancelled => "cancelled",
            TerminationReason::ObserverStop => "stopped by an observer",
        };
        f.write_str(s)
    }
}

/// A genome with its evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Individual {
    pub genes: Vec<f64>,
    pub eval: Evaluation,
}

/// One row of the history (deterministic: no wall-clock quantities).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GenerationStats {
    pub generation: u64,
    /// Cumulative evaluations actually run.
    pub evaluations: u64,
    /// Cumulative cache hits.
    pub cache_hits: u64,
    /// Best cost so far (feasible or not).
    pub best_cost: f64,
    /// Best, mean, median and worst cost of this generation's feasible individuals (NaN if none).
    pub gen_best: f64,
    pub mean: f64,
    pub median: f64,
    pub worst: f64,
    pub feasible: usize,
    /// Mean over free genes of the population's standard deviation in unit coordinates.
    pub diversity: f64,
    /// Whether this generation's offspring were partly re-seeded after a stall.
    pub reseeded: bool,
    /// NSGA-II: hypervolume of the feasible non-dominated set so far (parents and this
    /// generation) against [`Problem::reference_point`]; NaN for other algorithms.
    #[serde(default = "nan")]
    pub hypervolume: f64,
}

fn nan() -> f64 {
    f64::NAN
}

/// Everything needed to continue a run exactly (what a checkpoint stores).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GaState {
    pub seed: u64,
    pub generation: u64,
    /// Genomes of the current generation.
    pub genomes: Vec<Vec<f64>>,
    /// Their evaluations once told (empty before).
    pub evals: Vec<Evaluation>,
    pub evaluations: u64,
    pub cache_hits: u64,
    pub best: Option<Individual>,
    pub best_generation: u64,
    /// Generations since the best improved (for stall handling and termination).
    pub since_improvement: u64,
    /// Generations since the last re-seed or improvement.
    pub since_reseed: u64,
    pub history: Vec<GenerationStats>,
    /// Cache entries in insertion order.
    pub cache: Vec<(Vec<f64>, Evaluation)>,
    /// Wall time spent before the last resume \[s\].
    pub elapsed_s: f64,
    pub finished: Option<TerminationReason>,
    pub polished: bool,
    /// The current generation was partly re-seeded after a stall.
    pub reseeded: bool,
    /// How many individuals that re-seed replaced.
    #[serde(default)]
    pub reseeded_count: usize,
    /// The state of a non-GA algorithm, or of the GA's self-adaptive steps.
    #[serde(default)]
    pub algo: AlgoState,
    /// The generation the last stall re-seed was born in.
    #[serde(default)]
    pub last_reseed: u64,
    /// The local phase, once it has started.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub local: Option<super::local::LocalPhase>,
    /// With restarts: the current run (0-based), and where it began.
    #[serde(default)]
    pub run: u32,
    #[serde(default)]
    pub run_start_evaluations: u64,
    #[serde(default)]
    pub run_start_generation: u64,
    /// With islands: the island whose generation found the best (see [`GaResult`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub best_island: Option<u32>,
}

/// What happened, for observers.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    Reseeded {
        generation: u64,
        count: usize,
    },
    PolishStarted {
        evaluations: u64,
    },
    /// A new independent run of the global phase began (`run` of `runs`, 1-based).
    Restarted {
        generation: u64,
        run: u32,
        runs: u32,
    },
    /// The local CMA-ES phase began (budget in evaluations).
    LocalStarted {
        evaluations: u64,
    },
    /// The local phase restarted from the best with population `lambda`.
    LocalRestarted {
        generation: u64,
        lambda: usize,
    },
    PolishImproved {
        from: f64,
        to: f64,
    },
}

impl std::fmt::Display for Event {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Event::Reseeded { generation, count } => write!(
                f,
                "generation {generation}: stalled, re-seeded {count} individuals around the best and at random"
            ),
            Event::PolishStarted { evaluations } => {
                write!(f, "polishing the best with Nelder–Mead (up to {evaluations} evaluations)")
            }
            Event::Restarted { generation, run, runs } => write!(
                f,
                "generation {generation}: run {run} of {runs} starts from a fresh population (the best so far is kept)"
            ),
            Event::LocalStarted { evaluations } => {
                write!(f, "local CMA-ES phase from the best (up to {evaluations} evaluations)")
            }
            Event::LocalRestarted { generation, lambda } => {
                write!(f, "generation {generation}: local phase converged, restarted from the best with λ = {lambda}")
            }
            Event::PolishImproved { from, to } => write!(f, "polish improved the best cost from {from:.6} to {to:.6}"),
        }
    }
}

/// Observer verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Control {
    Continue,
    Stop,
}

/// Wall-clock facts handed to observers (never stored in the history).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timing {
    pub elapsed: Duration,
    /// Evaluations per second over the last generation.
    pub evals_per_s: f64,
}

/// Watches a run; any callback may be left out.
pub trait Observer {
    fn on_generation(
        &mut self,
        _stats: &GenerationStats,
        _engine: &Engine,
        _t: &Timing,
    ) -> Control {
        Control::Continue
    }
    fn on_new_best(&mut self, _best: &Individual, _generation: u64) {}
    fn on_event(&mut self, _event: &Event) {}
    fn on_finish(&mut self, _result: &GaResult) {}
}

/// Observer that does nothing.
pub struct Quiet;
impl Observer for Quiet {}

/// The outcome of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GaResult {
    pub best: Individual,
    pub reason: TerminationReason,
    pub generations: u64,
    pub evaluations: u64,
    pub cache_hits: u64,
    pub seed: u64,
    /// With islands: the island whose generation found the best (`None` without islands,
    /// or when the local phase or the polish found it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub best_island: Option<u32>,
}

/// RNG purposes (part of the stream key).
const P_INIT: u64 = 1;
pub(super) const P_BREED: u64 = 2;
pub(super) const P_RESEED: u64 = 3;

/// The random stream for `(seed, generation, index, purpose)`.
pub fn stream(seed: u64, generation: u64, index: u64, purpose: u64) -> ChaCha8Rng {
    let mut key = [0u8; 32];
    key[0..8].copy_from_slice(&seed.to_le_bytes());
    key[8..16].copy_from_slice(&generation.to_le_bytes());
    key[16..24].copy_from_slice(&index.to_le_bytes());
    key[24..32].copy_from_slice(&purpose.to_le_bytes());
    ChaCha8Rng::from_seed(key)
}

pub(super) fn bits(x: &[f64]) -> Vec<u64> {
    x.iter().map(|v| v.to_bits()).collect()
}

/// Total order used everywhere: true when `a` is strictly better than `b`.
pub fn better(c: &Constraints, a: &Evaluation, b: &Evaluation) -> bool {
    let nan_last = |x: f64| if x.is_nan() { f64::INFINITY } else { x };
    match *c {
        Constraints::DebRules => {
            let (fa, fb) = (a.is_feasible(), b.is_feasible());
            match (fa, fb) {
                (true, false) => true,
                (false, true) => false,
                (true, true) => a.cost < b.cost,
                (false, false) => {
                    let (va, vb) = (nan_last(a.violation), nan_last(b.violation));
                    if va != vb {
                        va < vb
                    } else {
                        nan_last(a.cost) < nan_last(b.cost)
                    }
                }
            }
        }
        Constraints::Penalty { weight } => {
            let pa = nan_last(a.cost + weight * nan_last(a.violation));
            let pb = nan_last(b.cost + weight * nan_last(b.violation));
            pa < pb
        }
    }
}

/// The engine: configuration, problem-independent state, and the evaluation cache.
#[derive(Debug, Clone)]
pub struct Engine {
    pub config: GaConfig,
    pub genes: GeneSet,
    pub state: GaState,
    pub(super) free: Vec<usize>,
    pub(super) cache: HashMap<Vec<u64>, Evaluation>,
    pub(super) order: VecDeque<Vec<u64>>,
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
    /// Ranking of the current generation, best first (stable: ties keep index order).
    pub(super) fn ranking(&self) -> Vec<usize> {
        self.ranking_in(0, self.state.evals.len())
    }

    /// The indices `lo..hi`, best first (ties to the lower index).
    pub(super) fn ranking_in(&self, lo: usize, hi: usize) -> Vec<usize> {
        let c = self.config.constraints;
        let ev = &self.state.evals;
        let mut idx: Vec<usize> = (lo..hi).collect();
        idx.sort_by(|&a, &b| {
            if better(&c, &ev[a], &ev[b]) {
                std::cmp::Ordering::Less
            } else if better(&c, &ev[b], &ev[a]) {
                std::cmp::Ordering::Greater
            } else {
                a.cmp(&b)
            }
        });
        idx
    }

    /// A tournament among the members `lo..hi`; returns the winner's index.
    pub(super) fn tournament_in(&self, rng: &mut ChaCha8Rng, lo: usize, hi: usize) -> usize {
        let Selection::Tournament { size } = self.config.selection;
        let n = hi - lo;
        let c = self.config.constraints;
        let mut best = lo + rng.gen_range(0..n);
        for _ in 1..size {
            let k = lo + rng.gen_range(0..n);
            let ev = &self.state.evals;
            if better(&c, &ev[k], &ev[best]) || (!better(&c, &ev[best], &ev[k]) && k < best) {
                best = k;
            }
        }
        best
    }

    pub(super) fn units(&self, g: &[f64]) -> Vec<f64> {
        self.free
            .iter()
            .map(|&j| self.genes.genes[j].to_unit(g[j]))
            .collect()
    }

    pub(super) fn child(&self, parent: &[f64], u: &[f64], touched: &[bool]) -> Vec<f64> {
        let mut g = parent.to_vec();
        for (k, &j) in self.free.iter().enumerate() {
            if touched[k] {
                g[j] = self.genes.genes[j].from_unit(u[k]);
            }
        }
        self.genes.repair(&mut g);
        g
    }

    /// Replaces the evaluated generation by the next one (elites, then offspring).
    ///
    /// # Panics
    /// If the current generation has not been told its evaluations (a driver bug).
    pub fn breed(&mut self) {
        assert!(
            !self.state.evals.is_empty(),
            "breed() needs an evaluated generation"
        );
        if self.state.local.is_some() {
            return self.breed_local();
        }
        match self.config.algorithm {
            Algorithm::Ga => self.breed_ga(),
            Algorithm::Cmaes(c) => self.breed_cmaes(&c),
            Algorithm::Shade(c) => self.breed_shade(&c),
            Algorithm::Nsga2(_) => self.breed_nsga2(),
        }
    }

    /// Maps unit points of the free genes to genomes (repaired) and starts the generation.
    pub(super) fn next_generation(&mut self, units: Vec<Vec<f64>>) {
        let base: Vec<f64> = self.genes.genes.iter().map(|g| g.midpoint()).collect();
        let nf = self.free.len();
        let next = units
            .iter()
            .map(|u| self.child(&base, u, &vec![true; nf]))
            .collect();
        self.state.reseeded = false;
        self.state.genomes = next;
        self.state.evals.clear();
        self.state.generation += 1;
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
