//! The one bridge between physics and optimiser: objectives (`objectives/*.toml`), the codec
//! from genes to controller parameters, and the tuning [`Problem`].
//!
//! A candidate is scored on every scenario (frequency × plant variant) against the passive rig
//! of that scenario, computed once at construction:
//!
//! ```text
//! J_s = Σ_d w_rms,d · RMS_d/RMS_d,passive + Σ_d w_pk,d · Peak_d/Peak_d,passive
//!       + w_I · mean(I)/I_max + w_v · (fraction of time with |v| > v_lim)
//!       + w_FT · RMS(F_T)/RMS(F_T)_passive + w_FT,pk · Peak(F_T)/Peak(F_T)_passive
//! J   = Σ_s w_s J_s (weighted-sum),  max_s J_s (worst-case),  Σ_s w_s J_s / Σ_s w_s (mean)
//! ```
//! Hard requirements are constraints (Deb's rules in the GA), not terms of J: a metric worse
//! than passive (`no_worse_than_passive`), a force-tracking RMS error above a bound, and a
//! diverged run (violation ≥ 1000, earlier divergence worse).

pub mod codec;
pub mod convergence;
pub mod crossings;
pub mod robustness;
pub mod run;
pub mod scenarios;
pub mod sensitivity;

use serde::{Deserialize, Serialize};

use crate::config::{
    parse_toml, ConfigError, ControllerConfig, ForceTrackingConfig, RigConfig, SimulationConfig,
};
use crate::control::ForcePi;
use crate::ga::{Evaluation, GeneSet, Problem, Report};
use crate::sim::report::ScenarioReport;
use crate::sim::{batch_width, LaneParams, Metrics, RunResult, Scenario, Simulator};
pub use codec::{Codec, Family, GeneSpec};
pub use scenarios::{Jitter, Ramp};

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

fn unit() -> f64 {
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

fn is_unit(x: &f64) -> bool {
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
fn is_zero(x: &f64) -> bool {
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
fn term_value(term: &str, m: &Metrics, passive: &Metrics, i_max: f64) -> f64 {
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

/// One scenario ready to score: the variant's simulator, excitation, passive metrics, weight.
#[derive(Debug, Clone)]
pub struct Prepared {
    /// `5Hz` for the nominal rig, `stiff+20%@5Hz` for a variant.
    pub label: String,
    pub frequency_hz: f64,
    pub weight: f64,
    pub sim: Simulator,
    pub scenario: Scenario,
    pub passive: Metrics,
}

/// A candidate's full score.
#[derive(Debug, Clone, PartialEq)]
pub struct Score {
    pub cost: f64,
    pub violation: f64,
    pub failure: Option<String>,
    /// Per-scenario cost J_s.
    pub scenario_costs: Vec<f64>,
    /// The `[pareto]` terms (scenario-weighted means; +∞ for a diverged candidate), empty
    /// without a `[pareto]` table.
    pub objectives: Vec<f64>,
    pub reports: Vec<ScenarioReport>,
}

/// Scores controllers of one family on one rig against one objective.
#[derive(Debug, Clone)]
pub struct Evaluator {
    pub objective: ObjectiveConfig,
    pub prepared: Vec<Prepared>,
    pub i_max: f64,
}

/// The objective cannot be set up (the passive rig itself diverges, or a variant is invalid).
#[derive(Debug, thiserror::Error)]
pub enum ObjectiveError {
    #[error("scenario {label}: the passive rig diverges ({why}); check the plant and excitation")]
    PassiveDiverged { label: String, why: String },
    #[error(transparent)]
    Config(#[from] ConfigError),
}

impl Evaluator {
    /// Prepares every scenario (runs the passive baselines once).
    pub fn new(rig: &RigConfig, objective: &ObjectiveConfig) -> Result<Self, ObjectiveError> {
        objective.validate()?;
        let mut prepared = Vec::new();
        let variants = objective.variants_or_nominal();
        let nominal_only = objective.variants.is_empty();
        let crossing_hz = match &objective.crossings {
            Some(c) => match &c.at_hz {
                Some(at) => at.clone(),
                None => crossings::find(rig, objective)?,
            },
            None => Vec::new(),
        };
        let points = scenarios::points(
            &objective.frequencies_hz,
            objective.frequency_weights.as_deref(),
            objective.jitter.as_ref(),
            &objective.ramps,
            objective
                .crossings
                .as_ref()
                .map(|c| (c, crossing_hz.as_slice())),
        );
        for v in &variants {
            let r = objective.rig_of(rig, v)?;
            let sim = Simulator::from(&r);
            let passive = sim.passive();
            // the grid comes first, in order, so a grid point's index is its position
            for (i, pt) in points.iter().enumerate() {
                let f = pt.frequency_hz * v.speed_scale;
                let key = if pt.kind.is_empty() {
                    format!("frequencies_hz[{i}]")
                } else {
                    format!("{} frequency {f} Hz", pt.kind)
                };
                crate::config::check_sampling(
                    &format!("{key} (variant {})", v.name),
                    f,
                    r.simulation.dt_s,
                )?;
                let what = if pt.kind.is_empty() {
                    format!("{}Hz", fmt_num(f))
                } else {
                    format!("{}@{}Hz", pt.kind, fmt_num(f))
                };
                let label = match (nominal_only, pt.kind.is_empty()) {
                    (true, _) => what,
                    (false, true) => format!("{}@{what}", v.name),
                    (false, false) => format!("{}:{what}", v.name),
                };
                let mut sc = sim.scenario(f);
                if let Some((from, ramp)) = pt.ramp {
                    let from = from * v.speed_scale;
                    crate::config::check_sampling(
                        &format!("{} from_hz (variant {})", pt.kind, v.name),
                        from,
                        r.simulation.dt_s,
                    )?;
                    let mut ex = sc.excitation;
                    ex.omega0 = 2.0 * std::f64::consts::PI * from;
                    ex.ramp_s = ramp;
                    sc = sc.with_excitation(ex, r.sensors.seed);
                }
                let p = passive.run(&sc, &mut passive.workspace()).map_err(|d| {
                    ObjectiveError::PassiveDiverged {
                        label: label.clone(),
                        why: d.to_string(),
                    }
                })?;
                prepared.push(Prepared {
                    label,
                    frequency_hz: f,
                    weight: pt.weight * v.weight,
                    sim: sim.clone(),
                    scenario: sc,
                    passive: p,
                });
            }
        }
        Ok(Evaluator {
            objective: objective.clone(),
            prepared,
            i_max: rig.damper.i_max_a,
        })
    }

    /// The control law and force loop of one candidate on scenario `p`'s rig.
    fn lane(p: &Prepared, controller: &ControllerConfig, ft: &ForceTrackingConfig) -> LaneParams {
        LaneParams {
            outer: controller.outer(p.sim.i_max),
            force_pi: ForcePi {
                kp: ft.kp_a_per_n,
                ki: ft.ki_a_per_n_s,
                i_max: p.sim.i_max,
            },
        }
    }

    /// Scores one controller (with its force-loop gains) on every scenario.
    pub fn score(&self, controller: &ControllerConfig, ft: &ForceTrackingConfig) -> Score {
        let runs: Vec<RunResult> = self
            .prepared
            .iter()
            .map(|p| {
                let sim = p.sim.with_lane(&Self::lane(p, controller, ft));
                sim.run(&p.scenario, &mut sim.workspace())
            })
            .collect();
        self.score_runs(controller, &runs)
    }

    /// Scores many candidates, bit for bit as [`Evaluator::score`] on each: every scenario's
    /// candidates run in lane batches of [`batch_width`] ([`Simulator::run_batch`]), and the
    /// batches of all scenarios are spread over rayon's threads. The output order matches the
    /// input.
    pub fn score_batch(
        &self,
        candidates: &[(ControllerConfig, ForceTrackingConfig)],
    ) -> Vec<Score> {
        self.score_batch_cancellable(candidates, None)
            .expect("a batch without a cancel flag runs to its end")
    }

    /// [`Evaluator::score_batch`], given up (`None`) once `cancel` is set: lane batches not
    /// yet started are skipped, so a signal ends a generation within one lane batch.
    pub fn score_batch_cancellable(
        &self,
        candidates: &[(ControllerConfig, ForceTrackingConfig)],
        cancel: Option<&std::sync::atomic::AtomicBool>,
    ) -> Option<Vec<Score>> {
        use rayon::prelude::*;
        use std::sync::atomic::Ordering;
        let cancelled = || cancel.is_some_and(|c| c.load(Ordering::SeqCst));
        let n = candidates.len();
        let width = batch_width();
        let jobs: Vec<(usize, usize)> = (0..self.prepared.len())
            .flat_map(|s| (0..n).step_by(width).map(move |start| (s, start)))
            .collect();
        let done: Vec<Vec<RunResult>> = jobs
            .par_iter()
            .map(|&(s, start)| {
                if cancelled() {
                    return Vec::new();
                }
                let p = &self.prepared[s];
                let lanes: Vec<LaneParams> = candidates[start..(start + width).min(n)]
                    .iter()
                    .map(|(c, ft)| Self::lane(p, c, ft))
                    .collect();
                p.sim.run_batch(&p.scenario, &lanes)
            })
            .collect();
        // regroup per candidate, scenarios in order
        let mut runs: Vec<Vec<RunResult>> = (0..n)
            .map(|_| Vec::with_capacity(self.prepared.len()))
            .collect();
        for (&(_, start), batch) in jobs.iter().zip(done) {
            for (k, r) in batch.into_iter().enumerate() {
                runs[start + k].push(r);
            }
        }
        if cancelled() {
            return None;
        }
        Some(
            candidates
                .par_iter()
                .zip(runs)
                .map(|((c, _), r)| self.score_runs(c, &r))
                .collect(),
        )
    }

    /// The score of one controller from its run on each scenario, in order.
    fn score_runs(&self, controller: &ControllerConfig, runs: &[RunResult]) -> Score {
        let w = &self.objective.weights;
        let hc = &self.objective.constraints;
        let mut costs = Vec::with_capacity(self.prepared.len());
        let mut reports = Vec::with_capacity(self.prepared.len());
        let mut violation = 0.0;
        let mut failure = None;
        for (p, out) in self.prepared.iter().zip(runs) {
            let mut r = ScenarioReport::new(
                p.frequency_hz,
                controller.name(),
                out,
                &p.passive,
                &p.sim.mount_names(),
            );
            r.label = p.label.clone();
            match out {
                Ok(m) => {
                    let mut j = 0.0;
                    for d in 0..3 {
                        let rr = ratio(m.rms[d], p.passive.rms[d]);
                        let pr = ratio(m.peak[d], p.passive.peak[d]);
                        j += w.rms[d] * rr + w.peak[d] * pr;
                        if hc.no_worse_than_passive {
                            violation += (rr - 1.0).max(0.0) + (pr - 1.0).max(0.0);
                        }
                    }
                    j += w.current * m.mean_current_a / self.i_max;
                    if w.transmitted_rms != 0.0 {
                        j += w.transmitted_rms
                            * ratio(m.transmitted_rms_n, p.passive.transmitted_rms_n);
                    }
                    if w.transmitted_peak != 0.0 {
                        j += w.transmitted_peak
                            * ratio(m.transmitted_peak_n, p.passive.transmitted_peak_n);
                    }
                    j += w.over_v_lim * m.over_v_lim_fraction;
                    if let Some(b) = hc.max_force_tracking_rms_n {
                        violation += ((m.force_tracking_rms_n - b) / b).max(0.0);
                    }
                    costs.push(j);
                }
                Err(d) => {
                    let t_end = p.sim.sim.duration_s;
                    violation += 1000.0 * (2.0 - d.t / t_end);
                    failure.get_or_insert_with(|| format!("{}: {}", p.label, d));
                    costs.push(f64::INFINITY);
                }
            }
            reports.push(r);
        }
        let cost = if failure.is_some() {
            f64::INFINITY
        } else {
            self.aggregate(&costs)
        };
        let objectives = match &self.objective.pareto {
            None => Vec::new(),
            Some(_) if failure.is_some() => vec![f64::INFINITY; self.pareto_terms().len()],
            Some(pc) => pc
                .terms
                .iter()
                .map(|t| {
                    let (mut num, mut den) = (0.0, 0.0);
                    for (p, out) in self.prepared.iter().zip(runs) {
                        if let Ok(m) = out {
                            num += p.weight * term_value(t, m, &p.passive, self.i_max);
                            den += p.weight;
                        }
                    }
                    num / den
                })
                .collect(),
        };
        Score {
            cost,
            violation,
            failure,
            scenario_costs: costs,
            objectives,
            reports,
        }
    }

    /// J from the per-scenario costs J_s, by the objective's aggregate (in scenario order).
    pub fn aggregate(&self, costs: &[f64]) -> f64 {
        match self.objective.aggregate {
            Aggregate::WeightedSum => costs
                .iter()
                .zip(&self.prepared)
                .map(|(c, p)| c * p.weight)
                .sum(),
            Aggregate::WorstCase => costs.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            Aggregate::Mean => {
                let (mut num, mut den) = (0.0, 0.0);
                for (c, p) in costs.iter().zip(&self.prepared) {
                    num += c * p.weight;
                    den += p.weight;
                }
                num / den
            }
        }
    }

    /// The `[pareto]` terms (empty without the table).
    pub fn pareto_terms(&self) -> &[String] {
        self.objective.pareto.as_ref().map_or(&[], |p| &p.terms)
    }

    /// Labels of the scenarios, in order.
    pub fn labels(&self) -> Vec<String> {
        self.prepared.iter().map(|p| p.label.clone()).collect()
    }
}

/// The best constant coil current on this objective: a 17-point grid over [0, I_max], then a
/// golden-section search between the best point's neighbours (J of a constant current is
/// smooth in I). Deterministic; about 40 evaluations. Returns the current and its score.
pub fn best_constant_current(ev: &Evaluator, ft: &ForceTrackingConfig) -> (f64, Score) {
    let i_max = ev.i_max;
    let score = |i: f64| ev.score(&ControllerConfig::Constant { current_a: i }, ft);
    let better = |a: &Score, b: &Score| {
        (a.violation, a.cost)
            .partial_cmp(&(b.violation, b.cost))
            .is_some_and(|o| o.is_lt())
    };
    let n = 16;
    let grid: Vec<f64> = (0..=n).map(|k| i_max * k as f64 / n as f64).collect();
    let mut best = (grid[0], score(grid[0]));
    let mut bk = 0;
    for (k, &i) in grid.iter().enumerate().skip(1) {
        let s = score(i);
        if better(&s, &best.1) {
            best = (i, s);
            bk = k;
        }
    }
    let (mut lo, mut hi) = (grid[bk.saturating_sub(1)], grid[(bk + 1).min(n)]);
    let g = (5f64.sqrt() - 1.0) / 2.0;
    let (mut a, mut b) = (hi - g * (hi - lo), lo + g * (hi - lo));
    let (mut sa, mut sb) = (score(a), score(b));
    for _ in 0..20 {
        if better(&sa, &sb) {
            hi = b;
            (b, sb) = (a, sa);
            a = hi - g * (hi - lo);
            sa = score(a);
        } else {
            lo = a;
            (a, sa) = (b, sb);
            b = lo + g * (hi - lo);
            sb = score(b);
        }
    }
    for (i, s) in [(a, sa), (b, sb)] {
        if better(&s, &best.1) {
            best = (i, s);
        }
    }
    best
}

/// The "oracle schedule" of spec §4.6: in each scenario the better of 0 A and I_max, chosen
/// with hindsight, aggregated as the objective does. A causal controller can approach it
/// but has to find out where it is in the band; it is a reference, not a hard bound.
pub fn oracle_schedule(ev: &Evaluator, ft: &ForceTrackingConfig) -> f64 {
    let off = ev.score(&ControllerConfig::PassiveOff, ft);
    let on = ev.score(&ControllerConfig::PassiveOn, ft);
    let best: Vec<f64> = off
        .scenario_costs
        .iter()
        .zip(&on.scenario_costs)
        .map(|(a, b)| a.min(*b))
        .collect();
    ev.aggregate(&best)
}

fn ratio(x: f64, passive: f64) -> f64 {
    if passive > 0.0 {
        x / passive
    } else {
        1.0
    }
}

fn fmt_num(f: f64) -> String {
    if f.fract() == 0.0 {
        format!("{f:.0}")
    } else {
        format!("{f}")
    }
}

/// The tuning problem: genes from the codec, cost from the evaluator.
#[derive(Debug, Clone)]
pub struct TuningProblem {
    pub codec: Codec,
    pub evaluator: Evaluator,
    /// Identifies rig + objective + genome for checkpoints.
    pub fingerprint: String,
}

impl TuningProblem {
    /// Scores a genome with full per-scenario reports.
    pub fn score(&self, genome: &[f64]) -> Score {
        let (c, ft) = self.codec.decode(genome);
        self.evaluator.score(&c, &ft)
    }
}

/// Flattens a score into the engine's report map: per scenario RMS/peak reductions and current,
/// plus the mean RMS reduction per DOF over scenarios (for progress lines).
pub fn report_of(score: &Score, labels: &[String]) -> Report {
    let mut r = Report::new();
    let mut mean = [0.0; 3];
    for (s, label) in score.reports.iter().zip(labels) {
        let red = s.rms_reduction_pct.to_array();
        for (d, name) in ["bounce", "pitch", "roll"].iter().enumerate() {
            r.insert(format!("{label}.rms_reduction_pct.{name}"), red[d]);
            r.insert(
                format!("{label}.peak_reduction_pct.{name}"),
                s.peak_reduction_pct.to_array()[d],
            );
            mean[d] += red[d] / score.reports.len() as f64;
        }
        r.insert(format!("{label}.mean_current_a"), s.mean_current_a);
    }
    for (d, name) in ["bounce", "pitch", "roll"].iter().enumerate() {
        r.insert(format!("mean.rms_reduction_pct.{name}"), mean[d]);
    }
    r
}

fn evaluation_of(s: Score, labels: &[String]) -> Evaluation {
    let report = report_of(&s, labels);
    Evaluation {
        cost: s.cost,
        objectives: s.objectives,
        violation: s.violation,
        report,
        failure: s.failure,
    }
}

impl Problem for TuningProblem {
    fn genes(&self) -> &GeneSet {
        &self.codec.genes
    }

    fn evaluate(&self, genome: &[f64]) -> Evaluation {
        evaluation_of(self.score(genome), &self.evaluator.labels())
    }

    /// The generation in lane batches per scenario ([`Evaluator::score_batch`]): the same
    /// evaluations, bit for bit, as [`Problem::evaluate`] on each genome.
    fn evaluate_batch(&self, genomes: &[Vec<f64>]) -> Vec<Evaluation> {
        let candidates: Vec<_> = genomes.iter().map(|g| self.codec.decode(g)).collect();
        let labels = self.evaluator.labels();
        self.evaluator
            .score_batch(&candidates)
            .into_iter()
            .map(|s| evaluation_of(s, &labels))
            .collect()
    }

    /// As [`TuningProblem::evaluate_batch`], given up when `cancel` is set (a signal): the
    /// engine then keeps the generation unevaluated, and a resume evaluates it again.
    fn evaluate_batch_cancellable(
        &self,
        genomes: &[Vec<f64>],
        cancel: &std::sync::atomic::AtomicBool,
    ) -> Option<Vec<Evaluation>> {
        let candidates: Vec<_> = genomes.iter().map(|g| self.codec.decode(g)).collect();
        let labels = self.evaluator.labels();
        Some(
            self.evaluator
                .score_batch_cancellable(&candidates, Some(cancel))?
                .into_iter()
                .map(|s| evaluation_of(s, &labels))
                .collect(),
        )
    }

    fn reference_point(&self) -> Option<Vec<f64>> {
        self.evaluator
            .objective
            .pareto
            .as_ref()
            .map(ParetoConfig::reference_point)
    }

    fn fingerprint(&self) -> String {
        self.fingerprint.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ROBUST: &str = include_str!("../../objectives/robust_variants.toml");
    const THESIS: &str = include_str!("../../objectives/thesis_rms_peak.toml");

    /// The robust objective: 7 variants × 2 frequencies, scored by the worst scenario.
    #[test]
    fn robust_objective_is_the_worst_case_over_variants() {
        let o = ObjectiveConfig::from_toml(ROBUST).unwrap();
        let ev = Evaluator::new(&RigConfig::default(), &o).unwrap();
        assert_eq!(ev.prepared.len(), 14);
        assert!(ev.labels().contains(&"stiff+20%@5Hz".to_string()));
        assert!(ev.labels().contains(&"fast+10%@11Hz".to_string()));
        let c = RigConfig::default().controller;
        let s = ev.score(&c, &RigConfig::default().force_tracking);
        let worst = s
            .scenario_costs
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        assert_eq!(s.cost, worst);
        // the nominal scenarios score like the thesis objective's
        let t = Evaluator::new(
            &RigConfig::default(),
            &ObjectiveConfig::from_toml(THESIS).unwrap(),
        )
        .unwrap();
        let st = t.score(&c, &RigConfig::default().force_tracking);
        assert_eq!(st.scenario_costs[..], s.scenario_costs[..2]);
        assert_eq!(st.cost, st.scenario_costs[0] + st.scenario_costs[1]);
    }

    /// Without the effort term, constant full current beats the default PID (spec §4.5); with
    /// the thesis weights the current term is what the PID saves.
    #[test]
    fn effort_term_changes_the_ranking_of_passive_on() {
        let mut o = ObjectiveConfig::from_toml(THESIS).unwrap();
        let rig = RigConfig::default();
        let ft = rig.force_tracking;
        o.weights.current = 0.0;
        let ev = Evaluator::new(&rig, &o).unwrap();
        let on = ev.score(&ControllerConfig::PassiveOn, &ft).cost;
        let pid = ev.score(&rig.controller, &ft).cost;
        assert!(on < pid, "passive-on {on} vs pid {pid}");
        o.weights.current = 5.0;
        let ev = Evaluator::new(&rig, &o).unwrap();
        assert!(
            ev.score(&ControllerConfig::PassiveOn, &ft).cost > ev.score(&rig.controller, &ft).cost
        );
    }

    /// A diverging candidate is infeasible with a reason, never a panic; a diverging passive
    /// baseline is a setup error naming the scenario.
    #[test]
    fn diverging_candidate_is_infeasible() {
        let mut rig = RigConfig::default();
        rig.simulation.max_displacement_m = 1e-4;
        let mut o = ObjectiveConfig::from_toml(THESIS).unwrap();
        let e = Evaluator::new(&rig, &o).unwrap_err().to_string();
        assert!(e.contains("5Hz") && e.contains("passive"), "{e}");
        // the stiff Bouc–Wen model overflows at a 5 ms step while the linear passive rig does not
        rig.simulation.max_displacement_m = 0.05;
        rig.damper.model = crate::config::DamperModelConfig::BoucWen(Default::default());
        o.simulation = Some(SimulationConfig {
            dt_s: 5e-3,
            ..SimulationConfig::default()
        });
        let ev = Evaluator::new(&rig, &o).unwrap();
        let s = ev.score(&ControllerConfig::PassiveOn, &rig.force_tracking);
        assert!(s.violation >= 1000.0 && s.cost.is_infinite(), "{s:?}");
        assert!(
            s.failure.as_deref().unwrap().contains("5Hz"),
            "{:?}",
            s.failure
        );
        assert!(!s.reports[0].feasible);
    }
}
