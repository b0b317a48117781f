//! Converged numbers: the step-size check. A result that changes when dt halves is not a
//! result. [`dt_check`] scores a controller at the objective's step and at half of it (the
//! controller's sample period kept: `control_every_steps` doubles, `control_rate_hz` stays)
//! and reports the largest relative change of J, of each scenario's cost and of every metric.

use serde::{Deserialize, Serialize};

use super::run::{compare_scores, rel_diff, value_of};
use super::{Evaluator, ObjectiveConfig, ObjectiveError};
use crate::config::{ControllerConfig, ForceTrackingConfig, RigConfig};

/// The outcome of a step-size check, as `verify --dt-check`, `summary.md` and `report.html`
/// show it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DtCheckReport {
    /// The objective's step \[s\].
    pub dt_s: f64,
    pub cost: f64,
    pub cost_half_dt: f64,
    /// |ΔJ| / |J| between dt and dt/2.
    pub cost_rel_change: f64,
    /// The scenario whose cost moves most, and by how much (relative).
    pub worst_scenario: String,
    pub worst_scenario_rel_change: f64,
    /// The metric that moves most, and by how much (relative).
    pub worst_metric: String,
    pub worst_metric_rel_change: f64,
    /// The tolerance on `cost_rel_change` (the objective's `[dt_check] tolerance`).
    pub tolerance: f64,
    pub passed: bool,
}

/// The objective with its step halved and the controller's period kept.
pub fn halved(rig: &RigConfig, objective: &ObjectiveConfig) -> ObjectiveConfig {
    let mut o = objective.clone();
    let mut s = objective.simulation.unwrap_or(rig.simulation);
    s.dt_s *= 0.5;
    if s.control_rate_hz.is_none() {
        s.control_every_steps = s.control_every_steps.saturating_mul(2);
    }
    o.simulation = Some(s);
    o
}

/// Scores `controller` at the objective's dt and at dt/2.
pub fn dt_check(
    rig: &RigConfig,
    objective: &ObjectiveConfig,
    controller: &ControllerConfig,
    ft: &ForceTrackingConfig,
    tolerance: Option<f64>,
) -> Result<DtCheckReport, ObjectiveError> {
    let tolerance = tolerance
        .or(objective.dt_check.map(|d| d.tolerance))
        .unwrap_or(super::DtCheck::default().tolerance);
    let at = |o: &ObjectiveConfig| -> Result<_, ObjectiveError> {
        let ev = Evaluator::new(rig, o)?;
        Ok(value_of(&o.name, ev.score(controller, ft)))
    };
    // the crossing speeds are searched once, at dt, so that dt/2 scores the same scenarios
    let mut objective = objective.clone();
    super::crossings::pin(&mut objective, rig)?;
    let objective = &objective;
    let full = at(objective)?;
    let half = at(&halved(rig, objective))?;
    let cost_rel_change = rel_diff(full.0.cost, half.0.cost);
    let mut worst_scenario = (String::new(), 0.0);
    let costs = full.0.scenario_costs.iter().zip(&half.0.scenario_costs);
    for ((a, b), sc) in costs.zip(&full.1) {
        let r = rel_diff(*a, *b);
        if r > worst_scenario.1 || worst_scenario.0.is_empty() {
            worst_scenario = (sc.label.clone(), r);
        }
    }
    let mut worst_metric = (String::new(), 0.0);
    // the percentages are derived from the ratios (and a reduction near 0 % moves by any
    // relative amount), so the metrics compared are the physical ones
    for d in compare_scores(&full.0, &full.1, &half) {
        if d.what.ends_with("_pct") || d.what.contains("_pct.") {
            continue;
        }
        if d.rel > worst_metric.1 || worst_metric.0.is_empty() {
            worst_metric = (d.what, d.rel);
        }
    }
    Ok(DtCheckReport {
        dt_s: objective.simulation.unwrap_or(rig.simulation).dt_s,
        cost: full.0.cost,
        cost_half_dt: half.0.cost,
        cost_rel_change,
        worst_scenario: worst_scenario.0,
        worst_scenario_rel_change: worst_scenario.1,
        worst_metric: worst_metric.0,
        worst_metric_rel_change: worst_metric.1,
        tolerance,
        passed: cost_rel_change <= tolerance,
    })
}
