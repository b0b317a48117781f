//! Robustness of a tuned controller where a car takes it: a dense sweep of the band, a
//! run-down, the plant variants (engine mass, damper force, unbalance) and sensor offsets,
//! each scored for the controller and for every constant current of a grid, so that each
//! case says how the controller does against the best constant current *of that case*.
//!
//! A per-speed case (the sweep, the run-down) compares J_s at each speed with the best
//! constant at that speed and reports the worst speed; a whole-objective case (a variant,
//! an offset) compares J. A positive `rel` is a loss: J_tuned / J_constant − 1.

use serde::{Deserialize, Serialize};

use super::{Evaluator, ObjectiveConfig, ObjectiveError, Variant};
use crate::config::{ControllerConfig, ForceTrackingConfig, RigConfig, RunUpConfig};

/// The `[robustness]` table of an objective (every key optional).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobustnessConfig {
    /// Speeds of the dense sweep, log-spaced over the objective's band.
    pub sweep_points: usize,
    /// Start of the run-down \[Hz\] (default: the band's top).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub run_down_from_hz: Option<f64>,
    /// Duration of the run-down's ramp \[s\].
    pub run_down_ramp_s: f64,
    /// The ± fraction of the plant variants (engine mass, damper force, unbalance).
    pub plant_scale: f64,
    /// The velocity sensor offsets tried, ± this [m/s].
    pub velocity_offset_m_s: f64,
    /// The acceleration sensor offsets tried, ± this [m/s²].
    pub acceleration_offset_m_s2: f64,
    /// Constant currents compared: this many levels from 0 to I_max.
    pub constant_levels: usize,
}

impl Default for RobustnessConfig {
    fn default() -> Self {
        RobustnessConfig {
            sweep_points: 28,
            run_down_from_hz: None,
            run_down_ramp_s: 2.0,
            plant_scale: 0.2,
            velocity_offset_m_s: 5e-5,
            acceleration_offset_m_s2: 0.05,
            constant_levels: 7,
        }
    }
}

impl RobustnessConfig {
    pub fn validate(&self, key: &str) -> Result<(), crate::config::ConfigError> {
        use crate::config::ConfigError;
        if !(2..=200).contains(&self.sweep_points) {
            return Err(ConfigError::range(
                format!("{key}.sweep_points"),
                self.sweep_points,
                "must be in [2, 200]",
            ));
        }
        if !(2..=21).contains(&self.constant_levels) {
            return Err(ConfigError::range(
                format!("{key}.constant_levels"),
                self.constant_levels,
                "must be in [2, 21]",
            ));
        }
        let check = |k: &str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && v >= lo && v < hi {
                Ok(())
            } else {
                Err(ConfigError::range(
                    format!("{key}.{k}"),
                    v,
                    format!("must be in [{lo}, {hi})"),
                ))
            }
        };
        if let Some(f) = self.run_down_from_hz {
            check("run_down_from_hz", f, 1e-9, f64::INFINITY)?;
        }
        check("run_down_ramp_s", self.run_down_ramp_s, 1e-9, f64::INFINITY)?;
        check("plant_scale", self.plant_scale, 0.0, 1.0)?;
        check("velocity_offset_m_s", self.velocity_offset_m_s, 0.0, 1.0)?;
        check(
            "acceleration_offset_m_s2",
            self.acceleration_offset_m_s2,
            0.0,
            1e3,
        )
    }
}

/// One case of the robustness table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobustnessRow {
    /// `sweep`, `run-down`, `mass-20%`, `velocity offset +5e-5`, ...
    pub case: String,
    /// Where the worst comparison occurs (a scenario label, or `J`).
    pub worst_at: String,
    /// The controller's value there (J_s or J).
    pub tuned: f64,
    /// The best constant current's value there, and that current \[A\].
    pub best_constant: f64,
    pub best_constant_a: f64,
    /// tuned / best_constant − 1 (> 0: the controller loses).
    pub rel: f64,
}

/// The robustness table of one controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobustnessReport {
    pub rows: Vec<RobustnessRow>,
    /// The per-speed comparison of the sweep and the run-down: (label, tuned J_s, best
    /// constant J_s, its current).
    pub speeds: Vec<(String, f64, f64, f64)>,
}

impl RobustnessReport {
    /// The worst row (the largest loss against the best constant).
    pub fn worst(&self) -> Option<&RobustnessRow> {
        self.rows.iter().max_by(|a, b| a.rel.total_cmp(&b.rel))
    }
}

/// The band of an objective: its lowest and highest frequency.
pub(super) fn band(o: &ObjectiveConfig) -> (f64, f64) {
    let lo = o
        .frequencies_hz
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);
    let hi = o.frequencies_hz.iter().copied().fold(0.0, f64::max);
    (lo, hi)
}

/// `n` log-spaced speeds over [lo, hi], rounded to 1e-3 Hz.
pub(super) fn log_grid(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    (0..n)
        .map(|k| {
            let f = lo * libm::pow(hi / lo, k as f64 / (n - 1).max(1) as f64);
            (f * 1e3).round() / 1e3
        })
        .collect()
}

/// The objective stripped to its grid at constant speed from rest, nominal plant (the
/// robustness cases and the crossing search start from it).
pub(super) fn plain(o: &ObjectiveConfig) -> ObjectiveConfig {
    let mut p = o.clone();
    p.frequency_weights = None;
    p.variants.clear();
    p.ramps.clear();
    p.jitter = None;
    p.crossings = None;
    p.run_up = None;
    p.pareto = None;
    p.robustness = None;
    p
}

/// Scores the controller and each constant level on `o`; returns their per-scenario costs,
/// total costs and the scenario labels.
struct Scored {
    labels: Vec<String>,
    /// [candidate][scenario], candidate 0 the controller, then the constants.
    costs: Vec<Vec<f64>>,
    totals: Vec<f64>,
}

fn score_all(
    rig: &RigConfig,
    o: &ObjectiveConfig,
    candidates: &[(ControllerConfig, ForceTrackingConfig)],
) -> Result<Scored, ObjectiveError> {
    let ev = Evaluator::new(rig, o)?;
    let scores = ev.score_batch(candidates);
    Ok(Scored {
        labels: ev.prepared.iter().map(|p| p.label.clone()).collect(),
        totals: scores.iter().map(|s| s.cost).collect(),
        costs: scores.into_iter().map(|s| s.scenario_costs).collect(),
    })
}

/// Scores `controller` (with `ft`) on every robustness case of `objective` over `rig`.
pub fn robustness(
    rig: &RigConfig,
    objective: &ObjectiveConfig,
    controller: &ControllerConfig,
    ft: &ForceTrackingConfig,
    cfg: &RobustnessConfig,
) -> Result<RobustnessReport, ObjectiveError> {
    // searched once here, not again by each case's evaluator
    let mut objective = objective.clone();
    super::crossings::pin(&mut objective, rig)?;
    let i_max = rig.damper.i_max_a;
    let levels: Vec<f64> = (0..cfg.constant_levels)
        .map(|k| i_max * k as f64 / (cfg.constant_levels - 1) as f64)
        .collect();
    let mut candidates = vec![(controller.clone(), *ft)];
    candidates.extend(
        levels
            .iter()
            .map(|&c| (ControllerConfig::Constant { current_a: c }, *ft)),
    );
    let mut cases = Cases {
        rig,
        objective: &objective,
        candidates,
        levels,
        nominal: None,
        report: RobustnessReport {
            rows: Vec::new(),
            speeds: Vec::new(),
        },
    };

    // per-speed cases: the dense sweep from rest, then a run-down to each of its speeds
    let (lo, hi) = band(&objective);
    let from = cfg.run_down_from_hz.unwrap_or(hi);
    let sweep = log_grid(lo, hi, cfg.sweep_points);
    let mut o = plain(&objective);
    o.frequencies_hz = sweep.clone();
    cases.per_speed("sweep", o)?;
    let mut o = plain(&objective);
    o.frequencies_hz = sweep.into_iter().filter(|&f| f < from).collect();
    if !o.frequencies_hz.is_empty() {
        o.run_up = Some(RunUpConfig {
            from_hz: from,
            ramp_s: cfg.run_down_ramp_s,
        });
        cases.per_speed("run-down", o)?;
    }
    // whole-objective cases: J against the best constant's J
    cases.plant_variants(cfg.plant_scale)?;
    cases.sensor_offsets(cfg)?;
    Ok(cases.report)
}

/// The robustness cases of one controller, scored against the constant levels.
struct Cases<'a> {
    rig: &'a RigConfig,
    objective: &'a ObjectiveConfig,
    /// The controller first, then one constant current per level.
    candidates: Vec<(ControllerConfig, ForceTrackingConfig)>,
    levels: Vec<f64>,
    /// The constants' J on the nominal objective (scored once, for the sensor cases).
    nominal: Option<Vec<f64>>,
    report: RobustnessReport,
}

impl Cases<'_> {
    /// The best constant of `values` (indexed as the candidates, 0 the controller): its index
    /// and value.
    fn best_constant(values: impl Iterator<Item = f64>) -> (usize, f64) {
        values
            .enumerate()
            .skip(1)
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .expect("at least two constant levels (validated)")
    }

    /// A per-speed case: J_s at each speed of `o` against the best constant there; the row
    /// is the worst speed, and every speed goes into the report's `speeds`.
    fn per_speed(&mut self, case: &str, o: ObjectiveConfig) -> Result<(), ObjectiveError> {
        let s = score_all(self.rig, &o, &self.candidates)?;
        let mut worst: Option<RobustnessRow> = None;
        for (j, label) in s.labels.iter().enumerate() {
            let (k, best) = Self::best_constant(s.costs.iter().map(|c| c[j]));
            let tuned = s.costs[0][j];
            let label = format!("{case} {label}");
            let current = self.levels[k - 1];
            self.report
                .speeds
                .push((label.clone(), tuned, best, current));
            let rel = tuned / best - 1.0;
            if worst.as_ref().is_none_or(|w| rel > w.rel || rel.is_nan()) {
                worst = Some(RobustnessRow {
                    case: case.into(),
                    worst_at: label,
                    tuned,
                    best_constant: best,
                    best_constant_a: current,
                    rel,
                });
            }
        }
        self.report.rows.extend(worst);
        Ok(())
    }

    /// A whole-objective case: J on `o` against the best constant's J. A constant current
    /// reads no sensor, so a sensor case (`sensors_only`) scores the controller alone against
    /// the nominal constants.
    fn whole(
        &mut self,
        case: String,
        o: ObjectiveConfig,
        sensors_only: bool,
    ) -> Result<(), ObjectiveError> {
        let totals = if sensors_only {
            if self.nominal.is_none() {
                let mut n = self.objective.clone();
                n.pareto = None;
                self.nominal = Some(score_all(self.rig, &n, &self.candidates)?.totals);
            }
            let mut t = score_all(self.rig, &o, &self.candidates[..1])?.totals;
            t.extend_from_slice(&self.nominal.as_ref().expect("scored above")[1..]);
            t
        } else {
            score_all(self.rig, &o, &self.candidates)?.totals
        };
        let (k, best) = Self::best_constant(totals.iter().copied());
        self.report.rows.push(RobustnessRow {
            case,
            worst_at: "J".into(),
            tuned: totals[0],
            best_constant: best,
            best_constant_a: self.levels[k - 1],
            rel: totals[0] / best - 1.0,
        });
        Ok(())
    }

    /// Engine mass, damper force and unbalance, each ∓`sc`.
    fn plant_variants(&mut self, sc: f64) -> Result<(), ObjectiveError> {
        if sc <= 0.0 {
            return Ok(());
        }
        for what in ["mass", "damper", "unbalance"] {
            for sign in [-1.0, 1.0] {
                let k = 1.0 + sign * sc;
                let mut v = Variant::nominal(&format!("{what}{:+}%", (sign * sc * 100.0).round()));
                match what {
                    "mass" => v.mass_scale = k,
                    "damper" => v.damper_force_scale = k,
                    _ => v.unbalance_scale = k,
                }
                let mut o = self.objective.clone();
                o.pareto = None;
                o.variants = vec![v.clone()];
                self.whole(v.name, o, false)?;
            }
        }
        Ok(())
    }

    /// The velocity and acceleration sensor offsets, each ±.
    fn sensor_offsets(&mut self, cfg: &RobustnessConfig) -> Result<(), ObjectiveError> {
        let base = self.objective.sensors.unwrap_or(self.rig.sensors);
        for (what, off) in [
            ("velocity", cfg.velocity_offset_m_s),
            ("acceleration", cfg.acceleration_offset_m_s2),
        ] {
            if off == 0.0 {
                continue;
            }
            for sign in [1.0, -1.0] {
                let mut s = base;
                match what {
                    "velocity" => s.velocity.bias += sign * off,
                    _ => s.acceleration.bias += sign * off,
                }
                let mut o = self.objective.clone();
                o.pareto = None;
                o.sensors = Some(s);
                self.whole(format!("{what} offset {:+e}", sign * off), o, true)?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sweep_grid_spans_the_band() {
        let g = log_grid(3.0, 30.0, 28);
        assert_eq!(g.len(), 28);
        assert_eq!(g[0], 3.0);
        assert_eq!(g[27], 30.0);
        assert!(g.windows(2).all(|w| w[1] > w[0]));
    }
}
