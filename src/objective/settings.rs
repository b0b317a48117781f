//! The objective file (`objectives/*.toml`): scenarios and plant variants, the weights of J,
//! the hard constraints, the aggregation, the step-size check and the Pareto terms, with
//! their checks.

use serde::{Deserialize, Serialize};

use super::*;
use crate::config::{parse_toml, ConfigError, RigConfig, SimulationConfig};
use crate::sim::Metrics;

/// Aggregation over scenarios.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Aggregate {
    /// Σ_s w_s J_s.
    #[default]
    WeightedSum,
    /// max_s J_s.
    WorstCase,
    /// Σ_s w_s J_s / Σ_s w_s (the band objective's 1/|F| Σ_f).
    Mean,
}

/// A plant variant for robust objectives: scale factors on the nominal rig.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Variant {
    pub name: String,
    /// Multiplies every mount stiffness.
    #[serde(default = "unit")]
    pub stiffness_scale: f64,
    /// Multiplies every mount's rubber damping.
    #[serde(default = "unit")]
    pub damping_scale: f64,
    /// Multiplies the engine mass.
    #[serde(default = "unit")]
    pub mass_scale: f64,
    /// Multiplies both inertias.
    #[serde(default = "unit")]
    pub inertia_scale: f64,
    /// Multiplies every excitation frequency (engine speed).
    #[serde(default = "unit")]
    pub speed_scale: f64,
    /// Multiplies every damper force (a weaker or stronger damper of the same shape).
    #[serde(default = "unit", skip_serializing_if = "is_unit")]
    pub damper_force_scale: f64,
    /// Multiplies the unbalance mass (the excitation's amplitude).
    #[serde(default = "unit", skip_serializing_if = "is_unit")]
    pub unbalance_scale: f64,
    /// Weight of this variant's scenarios in a weighted sum.
    #[serde(default = "unit")]
    pub weight: f64,
}

pub(super) fn unit() -> f64 {
    1.0
}

impl Variant {
    /// The nominal rig under a name: every scale 1, weight 1.
    pub fn nominal(name: &str) -> Variant {
        Variant {
            name: name.into(),
            stiffness_scale: 1.0,
            damping_scale: 1.0,
            mass_scale: 1.0,
            inertia_scale: 1.0,
            speed_scale: 1.0,
            damper_force_scale: 1.0,
            unbalance_scale: 1.0,
            weight: 1.0,
        }
    }
}

pub(super) fn is_unit(x: &f64) -> bool {
    *x == 1.0
}

/// Weights of the soft terms.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Weights {
    /// RMS ratios to passive for [bounce, pitch, roll].
    pub rms: [f64; 3],
    /// Peak ratios to passive.
    pub peak: [f64; 3],
    /// Control effort: mean(I)/I_max (spec §4.5: needed, or the GA saturates the current).
    pub current: f64,
    /// Fraction of time with |v| beyond the damper model's validity.
    #[serde(default)]
    pub over_v_lim: f64,
    /// RMS ratio of the total force transmitted to the base (spec §4.6).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub transmitted_rms: f64,
    /// Peak ratio of the total transmitted force.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub transmitted_peak: f64,
}

// absent keys stay absent in resolved configs, so the hashes of older runs do not change
pub(super) fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

/// Hard requirements.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HardConstraints {
    /// Every RMS and peak value at most its passive value.
    #[serde(default)]
    pub no_worse_than_passive: bool,
    /// Force-tracking RMS error bound \[N\].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_force_tracking_rms_n: Option<f64>,
}

/// An objective file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectiveConfig {
    pub name: String,
    #[serde(default)]
    pub description: String,
    /// Excitation frequencies \[Hz\].
    pub frequencies_hz: Vec<f64>,
    /// Weight per frequency (default all 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frequency_weights: Option<Vec<f64>>,
    #[serde(default)]
    pub aggregate: Aggregate,
    /// Overrides the rig's `[simulation]` (dt, duration, window, bounds).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub simulation: Option<SimulationConfig>,
    /// Plant variants (default: the nominal rig only).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub variants: Vec<Variant>,
    /// Run every scenario as an engine run-up: the speed ramps linearly from `from_hz` to the
    /// scenario's frequency over `ramp_s`, then holds (overrides the rig's `excitation.run_up`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub run_up: Option<crate::config::RunUpConfig>,
    /// Speed ramps in either direction, scored beside the grid (`[[ramps]]`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub ramps: Vec<Ramp>,
    /// Frequencies drawn between the grid points (`[jitter]`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub jitter: Option<Jitter>,
    /// Scenarios either side of each speed where the best constant current changes
    /// (`[crossings]`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub crossings: Option<crossings::Crossings>,
    /// The sensors the controllers see through (replaces the rig's `[sensors]`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sensors: Option<crate::config::SensorsConfig>,
    /// The current driver (replaces the damper's slew limit).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub actuator: Option<crate::config::ActuatorConfig>,
    /// The step-size check: the largest relative change of J and of each metric when dt
    /// halves (`verify --dt-check`, the end of `tune`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dt_check: Option<DtCheck>,
    /// The end-of-run robustness table (`[robustness]`, every key optional): present = `tune`
    /// and `report` score it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robustness: Option<robustness::RobustnessConfig>,
    pub weights: Weights,
    #[serde(default)]
    pub constraints: HardConstraints,
    /// Objectives of a multi-objective (NSGA-II) run; J of `weights` stays the single cost.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pareto: Option<ParetoConfig>,
}

/// The `[dt_check]` table.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DtCheck {
    /// Largest relative change of J allowed when dt halves (default 1e-3).
    #[serde(default = "default_dt_tolerance")]
    pub tolerance: f64,
}

fn default_dt_tolerance() -> f64 {
    1e-3
}

impl Default for DtCheck {
    fn default() -> Self {
        DtCheck {
            tolerance: default_dt_tolerance(),
        }
    }
}

/// The `[pareto]` table: two to four terms to minimise, and the hypervolume's reference.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParetoConfig {
    /// Names from [`PARETO_TERMS`], each averaged over the scenarios with their weights.
    pub terms: Vec<String>,
    /// Reference point of the hypervolume, one value per term (default 1 for every term: the
    /// passive mount for a ratio, I_max for the current).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference: Option<Vec<f64>>,
    /// Most members `pareto.json` reports (default 40): a front found by a long run can hold
    /// hundreds of points, and it is thinned by crowding distance (the extremes stay).
    #[serde(default = "default_members")]
    pub members: usize,
}

fn default_members() -> usize {
    40
}

/// The terms a `[pareto]` table may name. `rms_ratio` and `peak_ratio` are the mean over the
/// three DOFs of RMS (peak) / passive; `.bounce`, `.pitch`, `.roll` pick one DOF; `current` is
/// the mean coil current / I_max; `transmitted_rms_ratio` and `transmitted_peak_ratio` are
/// RMS (peak) F_T / passive (spec §4.6).
pub const PARETO_TERMS: [&str; 11] = [
    "rms_ratio",
    "rms_ratio.bounce",
    "rms_ratio.pitch",
    "rms_ratio.roll",
    "peak_ratio",
    "peak_ratio.bounce",
    "peak_ratio.pitch",
    "peak_ratio.roll",
    "current",
    "transmitted_rms_ratio",
    "transmitted_peak_ratio",
];

impl ParetoConfig {
    /// The reference point (configured or default).
    pub fn reference_point(&self) -> Vec<f64> {
        self.reference
            .clone()
            .unwrap_or_else(|| vec![1.0; self.terms.len()])
    }

    /// Checks the terms and the reference; the error names the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.members < 2 {
            return Err(ConfigError::range(
                "pareto.members",
                self.members,
                "must be >= 2",
            ));
        }
        if !(2..=4).contains(&self.terms.len()) {
            return Err(ConfigError::range(
                "pareto.terms",
                format!("{} terms", self.terms.len()),
                "needs two to four terms",
            ));
        }
        for (i, t) in self.terms.iter().enumerate() {
            if !PARETO_TERMS.contains(&t.as_str()) {
                return Err(ConfigError::range(
                    format!("pareto.terms[{i}]"),
                    format!("{t:?}"),
                    format!("is not one of {}", PARETO_TERMS.join(", ")),
                ));
            }
            if self.terms[..i].contains(t) {
                return Err(ConfigError::range(
                    format!("pareto.terms[{i}]"),
                    format!("{t:?}"),
                    "is named twice",
                ));
            }
        }
        if let Some(r) = &self.reference {
            if r.len() != self.terms.len() {
                return Err(ConfigError::range(
                    "pareto.reference",
                    format!("{} values", r.len()),
                    "needs one value per term",
                ));
            }
            for (i, x) in r.iter().enumerate() {
                if !(x.is_finite() && *x > 0.0) {
                    return Err(ConfigError::range(
                        format!("pareto.reference[{i}]"),
                        x,
                        "must be finite and > 0 (every term is >= 0, so a reference at or below 0 dominates nothing and the hypervolume is always 0)",
                    ));
                }
            }
        }
        Ok(())
    }
}

/// One scenario's value of a Pareto term.
pub(super) fn term_value(term: &str, m: &Metrics, passive: &Metrics, i_max: f64) -> f64 {
    let dof = |name: &str| match name {
        "bounce" => Some(0),
        "pitch" => Some(1),
        "roll" => Some(2),
        _ => None,
    };
    let (base, sub) = term.split_once('.').unwrap_or((term, ""));
    match base {
        "rms_ratio" | "peak_ratio" => {
            let (x, p) = if base == "rms_ratio" {
                (m.rms, passive.rms)
            } else {
                (m.peak, passive.peak)
            };
            match dof(sub) {
                Some(d) => ratio(x[d], p[d]),
                None => (ratio(x[0], p[0]) + ratio(x[1], p[1]) + ratio(x[2], p[2])) / 3.0,
            }
        }
        "current" => m.mean_current_a / i_max,
        "transmitted_rms_ratio" => ratio(m.transmitted_rms_n, passive.transmitted_rms_n),
        "transmitted_peak_ratio" => ratio(m.transmitted_peak_n, passive.transmitted_peak_n),
        _ => f64::NAN,
    }
}

impl ObjectiveConfig {
    /// Parses and validates an objective file's text.
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let o: ObjectiveConfig = parse_toml(text)?;
        o.validate()?;
        Ok(o)
    }

    /// Checks ranges; the error names the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let nonneg = |k: String, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(ConfigError::range(k, v, "must be finite and >= 0"))
            }
        };
        let pos = |k: String, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(ConfigError::range(k, v, "must be finite and > 0"))
            }
        };
        if self.frequencies_hz.is_empty() {
            return Err(ConfigError::range(
                "frequencies_hz",
                "[]",
                "needs at least one frequency",
            ));
        }
        for (i, f) in self.frequencies_hz.iter().enumerate() {
            pos(format!("frequencies_hz[{i}]"), *f)?;
        }
        if let Some(w) = &self.frequency_weights {
            if w.len() != self.frequencies_hz.len() {
                return Err(ConfigError::range(
                    "frequency_weights",
                    format!("{} values", w.len()),
                    "needs one weight per frequency",
                ));
            }
            for (i, x) in w.iter().enumerate() {
                nonneg(format!("frequency_weights[{i}]"), *x)?;
            }
            if w.iter().all(|x| *x == 0.0) {
                return Err(ConfigError::range(
                    "frequency_weights",
                    format!("{w:?}"),
                    "at least one weight must be > 0 (with every weight 0, every J is 0 or NaN)",
                ));
            }
        }
        if let Some(s) = &self.simulation {
            s.validate()?;
        }
        for (i, v) in self.variants.iter().enumerate() {
            for (k, x) in [
                ("stiffness_scale", v.stiffness_scale),
                ("mass_scale", v.mass_scale),
                ("inertia_scale", v.inertia_scale),
                ("speed_scale", v.speed_scale),
                ("damper_force_scale", v.damper_force_scale),
                ("unbalance_scale", v.unbalance_scale),
            ] {
                pos(format!("variants[{i}].{k}"), x)?;
            }
            nonneg(format!("variants[{i}].damping_scale"), v.damping_scale)?;
            nonneg(format!("variants[{i}].weight"), v.weight)?;
        }
        if !self.variants.is_empty() && self.variants.iter().all(|v| v.weight == 0.0) {
            return Err(ConfigError::range(
                "variants",
                "every weight 0",
                "at least one variant's weight must be > 0",
            ));
        }
        for d in 0..3 {
            nonneg(format!("weights.rms[{d}]"), self.weights.rms[d])?;
            nonneg(format!("weights.peak[{d}]"), self.weights.peak[d])?;
        }
        nonneg("weights.current".into(), self.weights.current)?;
        nonneg("weights.over_v_lim".into(), self.weights.over_v_lim)?;
        nonneg(
            "weights.transmitted_rms".into(),
            self.weights.transmitted_rms,
        )?;
        nonneg(
            "weights.transmitted_peak".into(),
            self.weights.transmitted_peak,
        )?;
        if let Some(r) = &self.run_up {
            r.validate("run_up")?;
        }
        for (i, r) in self.ramps.iter().enumerate() {
            r.validate(&format!("ramps[{i}]"))?;
        }
        if let Some(c) = &self.crossings {
            c.validate("crossings")?;
        }
        if let Some(j) = &self.jitter {
            j.validate("jitter")?;
        }
        if let Some(s) = &self.sensors {
            s.validate("sensors")?;
        }
        if let Some(a) = &self.actuator {
            a.validate("actuator")?;
        }
        if let Some(d) = &self.dt_check {
            pos("dt_check.tolerance".into(), d.tolerance)?;
        }
        if let Some(r) = &self.robustness {
            r.validate("robustness")?;
        }
        if let Some(b) = self.constraints.max_force_tracking_rms_n {
            pos("constraints.max_force_tracking_rms_n".into(), b)?;
        }
        if let Some(p) = &self.pareto {
            p.validate()?;
        }
        Ok(())
    }

    /// The validated rig of variant `v` with this objective's overrides (simulation, run-up,
    /// sensors, actuator).
    pub fn rig_of(&self, rig: &RigConfig, v: &Variant) -> Result<RigConfig, ConfigError> {
        let mut r = variant_rig(rig, v, self.simulation.as_ref());
        if let Some(ru) = self.run_up {
            r.excitation.run_up = Some(ru);
        }
        if let Some(s) = self.sensors {
            r.sensors = s;
        }
        if let Some(a) = self.actuator {
            if a.slew_limit_a_per_s.is_some() {
                r.damper.slew_limit_a_per_s = a.slew_limit_a_per_s;
            }
        }
        r.validate()?;
        Ok(r)
    }

    /// The variants, or the nominal rig alone.
    pub fn variants_or_nominal(&self) -> Vec<Variant> {
        if self.variants.is_empty() {
            vec![Variant::nominal("nominal")]
        } else {
            self.variants.clone()
        }
    }
}

/// The rig of a variant.
pub fn variant_rig(rig: &RigConfig, v: &Variant, sim: Option<&SimulationConfig>) -> RigConfig {
    let mut r = rig.clone();
    for m in &mut r.plant.mounts {
        m.stiffness_n_per_m *= v.stiffness_scale;
        m.damping_n_s_per_m *= v.damping_scale;
    }
    r.plant.engine_mass_kg *= v.mass_scale;
    r.plant.pitch_inertia_kg_m2 *= v.inertia_scale;
    r.plant.roll_inertia_kg_m2 *= v.inertia_scale;
    if v.damper_force_scale != 1.0 {
        r.damper.model.scale_force(v.damper_force_scale);
    }
    r.plant.unbalance_mass_kg *= v.unbalance_scale;
    if let Some(s) = sim {
        r.simulation = *s;
    }
    r
}
