//! What a run carries and what it gives back: the checkpointed [`GaState`] with its
//! per-algorithm [`AlgoState`], one [`GenerationStats`] row per generation, and the
//! [`GaResult`] with its [`TerminationReason`].

use serde::{Deserialize, Serialize};

use super::core::{Evaluation, Individual};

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
    /// generation) against [`Problem::reference_point`](super::core::Problem::reference_point); NaN for other algorithms.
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
