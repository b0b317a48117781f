//! The gain set a run produces (`best.json`): the tuned parameters with everything needed to
//! simulate them again, the objective's verdict, and the comparison `verify` makes.

use serde::{Deserialize, Serialize};

use super::{Evaluator, Family, ObjectiveConfig, ObjectiveError, Score, TuningProblem};
use crate::config::{ControllerConfig, ForceTrackingConfig, RigConfig};
use crate::ga::GaResult;
use crate::sim::report::ScenarioReport;

/// Lower-case hex SHA-256 of a text.
use super::run::*;

/// Format tag of `best.json`.
pub const GAIN_SET_FORMAT: u32 = 1;

/// One named parameter of a gain set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Param {
    pub name: String,
    pub value: f64,
    pub unit: String,
    /// False for frozen parameters.
    pub tuned: bool,
}

/// The objective's verdict on a gain set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectiveValue {
    pub name: String,
    #[serde(with = "crate::sim::report::nan_as_null")]
    pub cost: f64,
    /// `C_p − J` with C_p = 10 (the thesis' positive fitness).
    #[serde(with = "crate::sim::report::nan_as_null")]
    pub fitness: f64,
    pub violation: f64,
    pub feasible: bool,
    /// Per-scenario cost J_s, in scenario order.
    pub scenario_costs: Vec<f64>,
    /// The `[pareto]` terms of a multi-objective run, in the objective file's order.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub objectives: Vec<f64>,
}

/// A tuned gain set with everything needed to re-simulate it (`best.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GainSet {
    pub format: u32,
    pub mrtune_version: String,
    pub controller: Family,
    pub parameters: Vec<Param>,
    pub controller_config: ControllerConfig,
    pub force_tracking: ForceTrackingConfig,
    pub objective: ObjectiveValue,
    pub scenarios: Vec<ScenarioReport>,
    pub seed: u64,
    pub generations: u64,
    pub evaluations: u64,
    pub termination: String,
    pub config_hash: String,
    /// The algorithm that found these gains, with its settings.
    #[serde(default)]
    pub optimizer: crate::ga::Algorithm,
    /// With `[ga.islands]`: the island whose generation found these gains (`None` when the
    /// local phase or the polish did).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub best_island: Option<u32>,
    pub rig: RigConfig,
    pub objective_config: ObjectiveConfig,
}

/// Score of a genome as stored in a gain set.
pub fn objective_value(
    problem: &TuningProblem,
    genome: &[f64],
) -> (ObjectiveValue, Vec<ScenarioReport>) {
    value_of(&problem.evaluator.objective.name, problem.score(genome))
}

/// The objective value and the scenario reports of a score.
pub fn value_of(name: &str, s: Score) -> (ObjectiveValue, Vec<ScenarioReport>) {
    (
        ObjectiveValue {
            name: name.to_string(),
            cost: s.cost,
            fitness: 10.0 - s.cost,
            violation: s.violation,
            feasible: s.violation == 0.0 && s.cost.is_finite(),
            scenario_costs: s.scenario_costs,
            objectives: s.objectives,
        },
        s.reports,
    )
}

impl GainSet {
    /// Parses a `best.json`; concrete for the reason [`ResolvedExternal::from_toml`] gives.
    pub fn from_json(text: &str) -> Result<Self, serde_json::Error> {
        serde_json::from_str(text)
    }

    /// The pretty-printed JSON of a `best.json` (no trailing newline).
    pub fn to_json_pretty(&self) -> String {
        serde_json::to_string_pretty(self).expect("a gain set serialises to JSON")
    }

    /// The rig this gain set's controller was tuned on, at the objective's nominal plant: its
    /// own rig with the objective's simulation, run-up, sensors and current driver, its
    /// controller and force loop, at the objective's grid frequencies. `simulate --gains` and
    /// the exports use it.
    pub fn tuned_rig(&self) -> RigConfig {
        let o = &self.objective_config;
        let mut r = self.rig.clone();
        if let Some(s) = o.simulation {
            r.simulation = s;
        }
        if let Some(ru) = o.run_up {
            r.excitation.run_up = Some(ru);
        }
        if let Some(s) = o.sensors {
            r.sensors = s;
        }
        if let Some(sl) = o.actuator.and_then(|a| a.slew_limit_a_per_s) {
            r.damper.slew_limit_a_per_s = Some(sl);
        }
        r.excitation.frequencies_hz = o.frequencies_hz.clone();
        r.excitation.sweep = None;
        r.controller = self.controller_config.clone();
        r.force_tracking = self.force_tracking;
        r
    }

    /// Builds the gain set of a finished (or stopped) run.
    pub fn from_result(run: &ResolvedRun, problem: &TuningProblem, r: &GaResult) -> Self {
        Self::from_genome(run, problem, &r.best.genes, r)
    }

    /// Builds a gain set for any genome of the problem (e.g. the untuned base).
    pub fn from_genome(
        run: &ResolvedRun,
        problem: &TuningProblem,
        genome: &[f64],
        r: &GaResult,
    ) -> Self {
        let (c, ft) = problem.codec.decode(genome);
        let (objective, scenarios) = objective_value(problem, genome);
        let parameters = problem
            .codec
            .genes
            .genes
            .iter()
            .zip(genome)
            .map(|(g, &v)| Param {
                name: g.name.clone(),
                value: v,
                unit: g.unit.clone(),
                tuned: g.is_free(),
            })
            .collect();
        GainSet {
            format: GAIN_SET_FORMAT,
            mrtune_version: env!("CARGO_PKG_VERSION").into(),
            controller: run.controller,
            parameters,
            controller_config: c,
            force_tracking: ft,
            objective,
            scenarios,
            seed: r.seed,
            generations: r.generations,
            evaluations: r.evaluations,
            termination: r.reason.to_string(),
            config_hash: run.hash(),
            optimizer: run.ga.algorithm,
            best_island: r.best_island,
            rig: run.rig.clone(),
            objective_config: run.objective.clone(),
        }
    }

    /// Checks that the two copies of the gains agree bit for bit: `parameters[]` (what `export`
    /// writes) and `controller_config` with `force_tracking` (what `verify` simulates). The
    /// error names both values.
    pub fn check_consistent(&self) -> Result<(), String> {
        self.controller_config
            .check("controller_config", self.rig.damper.i_max_a)
            .map_err(|e| format!("invalid controller: {e}"))?;
        self.force_tracking
            .validate()
            .map_err(|e| format!("invalid force loop: {e}"))?;
        if !self.controller.holds(&self.controller_config) {
            return Err(format!(
                "`controller` is {:?} but `controller_config` is another controller",
                self.controller
            ));
        }
        if let ControllerConfig::Scheduled(c) = &self.controller_config {
            if c.breakpoints.len() != super::codec::SCHEDULE_GENES {
                return Err(format!(
                    "`controller_config.breakpoints` has {} entries; a tuned scheduled controller has {}",
                    c.breakpoints.len(),
                    super::codec::SCHEDULE_GENES
                ));
            }
        }
        let defs = super::codec::params(self.controller, &self.controller_config);
        let values = super::codec::base_values(
            &self.controller_config,
            &self.force_tracking,
            self.controller,
        );
        let names: Vec<&str> = self.parameters.iter().map(|p| p.name.as_str()).collect();
        let expected: Vec<&str> = defs.iter().map(|d| d.name).collect();
        if names != expected {
            return Err(format!(
                "`parameters` lists {} but a {:?} gain set has {}",
                names.join(", "),
                self.controller,
                expected.join(", ")
            ));
        }
        for (i, (p, v)) in self.parameters.iter().zip(values).enumerate() {
            if p.value.to_bits() != v.to_bits() {
                return Err(format!(
                    "`parameters[{i}]` says {} = {} but `controller_config`/`force_tracking` say {} = {v}; the two copies must agree",
                    p.name, p.value, p.name
                ));
            }
        }
        Ok(())
    }

    /// Re-simulates the gain set with its recorded rig and objective.
    pub fn rescore(&self) -> Result<(ObjectiveValue, Vec<ScenarioReport>), ObjectiveError> {
        let ev = Evaluator::new(&self.rig, &self.objective_config)?;
        let s = ev.score(&self.controller_config, &self.force_tracking);
        Ok(value_of(&self.objective_config.name, s))
    }
}

/// One compared quantity of `verify`.
#[derive(Debug, Clone, PartialEq)]
pub struct Difference {
    pub what: String,
    pub recorded: f64,
    pub now: f64,
    pub rel: f64,
}

/// Relative difference, 0 for two NaNs (both infeasible).
pub fn rel_diff(a: f64, b: f64) -> f64 {
    if a.is_nan() && b.is_nan() || a == b {
        return 0.0;
    }
    if a.is_nan() || b.is_nan() || a.is_infinite() || b.is_infinite() {
        return f64::INFINITY;
    }
    (a - b).abs() / a.abs().max(b.abs()).max(1e-300)
}

/// Every metric of a gain set against a re-simulation, in a fixed order.
pub fn compare(g: &GainSet, now: &(ObjectiveValue, Vec<ScenarioReport>)) -> Vec<Difference> {
    compare_scores(&g.objective, &g.scenarios, now)
}

/// Every metric of one score (value and scenario reports) against another's, in a fixed
/// order.
pub fn compare_scores(
    objective: &ObjectiveValue,
    scenarios: &[ScenarioReport],
    now: &(ObjectiveValue, Vec<ScenarioReport>),
) -> Vec<Difference> {
    let mut out = Vec::new();
    let mut push = |what: String, a: f64, b: f64| {
        out.push(Difference {
            rel: rel_diff(a, b),
            what,
            recorded: a,
            now: b,
        })
    };
    push("objective.cost".into(), objective.cost, now.0.cost);
    push(
        "objective.violation".into(),
        objective.violation,
        now.0.violation,
    );
    for (k, (a, b)) in objective
        .objectives
        .iter()
        .zip(&now.0.objectives)
        .enumerate()
    {
        push(format!("objective.objectives[{k}]"), *a, *b);
    }
    if objective.objectives.len() != now.0.objectives.len() {
        push(
            "objective count".into(),
            objective.objectives.len() as f64,
            now.0.objectives.len() as f64,
        );
    }
    if scenarios.len() != now.1.len() {
        push(
            "scenario count".into(),
            scenarios.len() as f64,
            now.1.len() as f64,
        );
        return out;
    }
    for (a, b) in scenarios.iter().zip(&now.1) {
        let l = &a.label;
        for (name, x, y) in [
            ("rms", a.rms, b.rms),
            ("peak", a.peak, b.peak),
            ("passive_rms", a.passive_rms, b.passive_rms),
            ("passive_peak", a.passive_peak, b.passive_peak),
            (
                "rms_reduction_pct",
                a.rms_reduction_pct,
                b.rms_reduction_pct,
            ),
            (
                "peak_reduction_pct",
                a.peak_reduction_pct,
                b.peak_reduction_pct,
            ),
        ] {
            for (d, dn) in ["bounce", "pitch", "roll"].iter().enumerate() {
                push(format!("{l}.{name}.{dn}"), x.to_array()[d], y.to_array()[d]);
            }
        }
        push(
            format!("{l}.mean_current_a"),
            a.mean_current_a,
            b.mean_current_a,
        );
        push(
            format!("{l}.max_current_a"),
            a.max_current_a,
            b.max_current_a,
        );
        push(
            format!("{l}.force_tracking_rms_n"),
            a.force_tracking_rms_n,
            b.force_tracking_rms_n,
        );
        // recorded by gain sets since the transmitted force exists (NaN in older ones)
        if !a.transmitted_force_rms_n.is_nan() || !a.passive_transmitted_force_rms_n.is_nan() {
            for (name, x, y) in [
                (
                    "transmitted_force_rms_n",
                    a.transmitted_force_rms_n,
                    b.transmitted_force_rms_n,
                ),
                (
                    "transmitted_force_peak_n",
                    a.transmitted_force_peak_n,
                    b.transmitted_force_peak_n,
                ),
                (
                    "passive_transmitted_force_rms_n",
                    a.passive_transmitted_force_rms_n,
                    b.passive_transmitted_force_rms_n,
                ),
            ] {
                push(format!("{l}.{name}"), x, y);
            }
            for (m, n) in a
                .transmitted_force_per_mount
                .iter()
                .zip(&b.transmitted_force_per_mount)
            {
                push(
                    format!("{l}.transmitted_force_rms_n.{}", m.mount),
                    m.rms_n,
                    n.rms_n,
                );
            }
        }
    }
    out
}
