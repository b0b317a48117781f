//! Every setting of a run (`[ga]` in a run file): the population, the operators, the
//! constraint rule, stall re-seeding, the local phase, termination, restarts, islands, and
//! which algorithm proposes the genomes, with their checks.

use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::core::Constraints;
use super::genes::GeneError;
pub use super::genetic::StallReseed;
use super::operators::{Crossover, Mutation, Selection};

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
    /// CMA-ES with active updates and BIPOP or IPOP restarts ([`super::cmaes`]); `population` is its first λ.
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

/// The error of one key.
fn bad(key: &str, what: String) -> Result<(), GaError> {
    Err(GaError::Config {
        key: key.into(),
        what,
    })
}

impl GaConfig {
    /// Checks every setting; the error names the key.
    pub fn validate(&self) -> Result<(), GaError> {
        self.check_population()?;
        self.check_algorithm()?;
        self.check_constraints_stall_polish()?;
        self.check_islands_restarts()?;
        self.check_termination()
    }

    /// Checks the population, elitism and the GA's operators.
    fn check_population(&self) -> Result<(), GaError> {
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
        Ok(())
    }

    /// Checks the algorithm's own settings, and what it cannot be combined with.
    fn check_algorithm(&self) -> Result<(), GaError> {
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
        Ok(())
    }

    /// Checks the constraint rule, stall re-seeding and the local phase.
    fn check_constraints_stall_polish(&self) -> Result<(), GaError> {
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
        Ok(())
    }

    /// Checks islands and restarts against the population and the budget.
    fn check_islands_restarts(&self) -> Result<(), GaError> {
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
        Ok(())
    }

    /// Checks the termination limits (at least one of them).
    fn check_termination(&self) -> Result<(), GaError> {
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
