//! Tuning-run configuration (`configs/*.toml`), its self-contained resolved form
//! (`config.resolved.toml`), and the gain set a run produces (`best.json`).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::{
    Codec, Evaluator, Family, GeneSpec, ObjectiveConfig, ObjectiveError, Score, TuningProblem,
};
use crate::config::{parse_toml, ConfigError, ControllerConfig, ForceTrackingConfig, RigConfig};
use crate::ga::{GaConfig, GaResult};
use crate::sim::report::ScenarioReport;

/// Lower-case hex SHA-256 of a text.
fn sha256_hex(text: &str) -> String {
    Sha256::digest(text.as_bytes())
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// Output settings of a run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputConfig {
    /// Write the checkpoint every this many generations (and on stop).
    #[serde(default = "five")]
    pub checkpoint_every: u64,
    /// Render plots at the end.
    #[serde(default = "yes")]
    pub plots: bool,
    /// The plots' file formats (each plot is written once per format; `report.html` inlines
    /// the SVGs).
    #[serde(default, skip_serializing_if = "PlotFormats::is_default")]
    pub formats: PlotFormats,
}

/// Which files each plot is written as.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "Vec<String>", into = "Vec<String>")]
pub struct PlotFormats {
    pub png: bool,
    pub svg: bool,
}

impl Default for PlotFormats {
    fn default() -> Self {
        PlotFormats {
            png: true,
            svg: true,
        }
    }
}

impl PlotFormats {
    fn is_default(&self) -> bool {
        *self == PlotFormats::default()
    }

    /// The file extensions, in order.
    pub fn extensions(&self) -> Vec<&'static str> {
        let mut v = Vec::new();
        if self.png {
            v.push("png");
        }
        if self.svg {
            v.push("svg");
        }
        v
    }
}

impl TryFrom<Vec<String>> for PlotFormats {
    type Error = String;
    fn try_from(v: Vec<String>) -> Result<Self, String> {
        let mut f = PlotFormats {
            png: false,
            svg: false,
        };
        for x in &v {
            match x.as_str() {
                "png" => f.png = true,
                "svg" => f.svg = true,
                o => {
                    return Err(format!(
                        "unknown plot format `{o}` (use \"png\" and/or \"svg\")"
                    ))
                }
            }
        }
        Ok(f)
    }
}

impl From<PlotFormats> for Vec<String> {
    fn from(f: PlotFormats) -> Self {
        f.extensions().into_iter().map(String::from).collect()
    }
}

fn five() -> u64 {
    5
}
fn yes() -> bool {
    true
}

impl OutputConfig {
    /// Checks the settings; errors name the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.checkpoint_every == 0 {
            return Err(ConfigError::range(
                "output.checkpoint_every",
                0,
                "must be >= 1 (generations between checkpoints)",
            ));
        }
        Ok(())
    }
}

impl Default for OutputConfig {
    fn default() -> Self {
        OutputConfig {
            formats: PlotFormats::default(),
            checkpoint_every: 5,
            plots: true,
        }
    }
}

/// A run config as written by a user. Paths are relative to the config file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    /// Rig description (default: the embedded `configs/rig.toml`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rig: Option<String>,
    /// Damper model file replacing the rig's damper.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub damper: Option<String>,
    /// Objective: a file (`"../objectives/x.toml"`), or an external command
    /// (`{ kind = "command", command = ["python3", "worker.py"], ... }`).
    pub objective: ObjectiveRef,
    /// Controller family to tune (needed with an objective file).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub controller: Option<Family>,
    /// Base controller whose values the frozen genes keep (default: the rig's `[controller]`
    /// if of the same family, else the family's defaults).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub base: Option<ControllerConfig>,
    /// Seed of the GA's random streams.
    #[serde(default)]
    pub seed: u64,
    /// Put the base (untuned) gains into the first population.
    #[serde(default = "yes")]
    pub warm_start: bool,
    /// Which parameters are tuned and within which bounds; the others are frozen.
    #[serde(default)]
    pub genome: BTreeMap<String, GeneSpec>,
    pub ga: GaConfig,
    /// The search algorithm (`[optimizer] kind = "ga" | "cmaes" | "shade"`); the GA's
    /// settings stay in `[ga]`, and `ga.population` is CMA-ES's first λ or SHADE's NP.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub optimizer: Option<crate::ga::Algorithm>,
    #[serde(default)]
    pub output: OutputConfig,
}

impl RunConfig {
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        parse_toml(text)
    }
}

/// Where the cost comes from.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum ObjectiveRef {
    /// An objective file scored by mrtune's simulator.
    File(String),
    /// An external program speaking the `mrtune eval` protocol.
    Command(CommandObjective),
}

impl<'de> Deserialize<'de> for ObjectiveRef {
    /// A string is an objective file; a table is an external objective, whose own errors
    /// (a missing or unknown key, a wrong type) are reported as they are, instead of serde's
    /// "did not match any variant".
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = ObjectiveRef;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("an objective file path (a string) or an external objective table `{ kind = \"command\", command = [...], ... }`")
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<Self::Value, E> {
                Ok(ObjectiveRef::File(v.to_string()))
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(
                self,
                m: A,
            ) -> Result<Self::Value, A::Error> {
                CommandObjective::deserialize(serde::de::value::MapAccessDeserializer::new(m))
                    .map(ObjectiveRef::Command)
            }
        }
        d.deserialize_any(V)
    }
}

/// The only tag of an external objective table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CommandTag {
    Command,
}

fn default_timeout() -> f64 {
    60.0
}
fn one_u32() -> u32 {
    1
}
fn default_answer_cap() -> usize {
    1 << 20
}

/// Most worker processes one run may start.
pub const MAX_WORKERS: usize = 1024;

/// An external objective: `workers` processes of `command`, each reading one JSON request per
/// line on stdin (`{"id", "genes", "params"}`) and answering one JSON line
/// (`{"id", "cost", "violation"?, "feasible"?, "metrics"?, "error"?}`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CommandObjective {
    pub kind: CommandTag,
    /// Program and arguments; a relative program path is relative to the run config.
    pub command: Vec<String>,
    /// Worker processes (default: one per thread).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub workers: Option<usize>,
    /// Per-evaluation timeout \[s\]; a worker that does not answer in time is killed.
    #[serde(default = "default_timeout")]
    pub timeout_s: f64,
    /// Retries of a candidate after its worker crashed or hung.
    #[serde(default = "one_u32")]
    pub retries: u32,
    /// Working directory of the workers (default: the run config's folder).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cwd: Option<String>,
    /// Longest answer line a worker may write \[bytes\]; a longer one counts as a broken worker.
    #[serde(default = "default_answer_cap")]
    pub max_answer_bytes: usize,
    /// Pareto terms for NSGA-II: names of answer `metrics`, minimised.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pareto: Option<ExternalPareto>,
}

/// `objective.pareto` of an external objective: the answer metrics to minimise and the
/// hypervolume's reference point (required: mrtune cannot know the metrics' scale).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExternalPareto {
    pub terms: Vec<String>,
    pub reference: Vec<f64>,
    /// Most members `pareto.json` reports (default 40).
    #[serde(default = "default_pareto_members")]
    pub members: usize,
}

fn default_pareto_members() -> usize {
    40
}

impl CommandObjective {
    /// Checks the settings; errors name the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.command.is_empty() || self.command[0].is_empty() {
            return Err(ConfigError::range(
                "objective.command",
                "[]",
                "needs a program",
            ));
        }
        if !(self.timeout_s.is_finite() && self.timeout_s > 0.0) {
            return Err(ConfigError::range(
                "objective.timeout_s",
                self.timeout_s,
                "must be > 0",
            ));
        }
        if self.workers == Some(0) {
            return Err(ConfigError::range("objective.workers", 0, "must be >= 1"));
        }
        if let Some(w) = self.workers.filter(|&w| w > MAX_WORKERS) {
            return Err(ConfigError::range(
                "objective.workers",
                w,
                format!("must be <= {MAX_WORKERS}"),
            ));
        }
        if let Some(p) = &self.pareto {
            if !(2..=4).contains(&p.terms.len()) {
                return Err(ConfigError::range(
                    "objective.pareto.terms",
                    format!("{} terms", p.terms.len()),
                    "needs two to four metric names",
                ));
            }
            if p.reference.len() != p.terms.len() || p.reference.iter().any(|x| !x.is_finite()) {
                return Err(ConfigError::range(
                    "objective.pareto.reference",
                    format!("{:?}", p.reference),
                    "needs one finite value per term",
                ));
            }
            if p.members < 2 {
                return Err(ConfigError::range(
                    "objective.pareto.members",
                    p.members,
                    "must be >= 2",
                ));
            }
        }
        if !(64..=1 << 30).contains(&self.max_answer_bytes) {
            return Err(ConfigError::range(
                "objective.max_answer_bytes",
                self.max_answer_bytes,
                "must be in [64, 2^30]",
            ));
        }
        Ok(())
    }
}

/// A run whose cost comes from an external command: written as `config.resolved.toml`
/// (recognised by its `[external]` table). Genes come from `[genome]` (sorted by name; every
/// entry needs bounds or a value).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResolvedExternal {
    pub mrtune_version: String,
    pub seed: u64,
    pub warm_start: bool,
    pub genome: BTreeMap<String, GeneSpec>,
    pub output: OutputConfig,
    pub ga: GaConfig,
    pub external: CommandObjective,
}

impl ResolvedExternal {
    /// Parses the text of a `config.resolved.toml` with an `[external]` table. Concrete, so
    /// that the TOML deserializer for this tree is compiled once, here, and not in every
    /// caller (see docs/benchmarks.md, "CI and build times").
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        parse_toml(text)
    }

    /// The genes: one per `[genome]` entry, in name order.
    pub fn genes(&self) -> Result<crate::ga::GeneSet, ConfigError> {
        use crate::ga::{Gene, GeneKind};
        if self.genome.is_empty() {
            return Err(ConfigError::range(
                "genome",
                "{}",
                "an external objective needs its genes in [genome]",
            ));
        }
        let mut genes = Vec::new();
        for (name, spec) in &self.genome {
            let kind = match *spec {
                GeneSpec::Free { lo, hi, scale } => GeneKind::Real { lo, hi, scale },
                GeneSpec::Frozen { value } => GeneKind::Frozen { value },
            };
            genes.push(Gene {
                name: name.clone(),
                unit: "-".into(),
                kind,
            });
        }
        let set = crate::ga::GeneSet {
            genes,
            ordered: vec![],
        };
        set.validate()
            .map_err(|e| ConfigError::range("genome", "", e.to_string()))?;
        Ok(set)
    }

    pub fn validate(&self) -> Result<(), ConfigError> {
        if matches!(self.ga.algorithm, crate::ga::Algorithm::Nsga2(_))
            && self.external.pareto.is_none()
        {
            return Err(ConfigError::Invalid {
                key: "optimizer".into(),
                what: "NSGA-II on an external objective needs objective.pareto = { terms = [metric names], reference = [...] }".into(),
            });
        }
        self.external.validate()?;
        self.output.validate()?;
        self.ga.validate().map_err(|e| ConfigError::Invalid {
            key: "ga".into(),
            what: e.to_string(),
        })?;
        self.genes().map(|_| ())
    }

    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("resolved run serialises to TOML")
    }

    /// SHA-256 (hex) without the wall-clock budget.
    pub fn hash(&self) -> String {
        let mut c = self.clone();
        c.ga.termination.max_time_s = None;
        sha256_hex(&c.to_toml())
    }
}

/// Everything a run depends on, with files inlined: written as `config.resolved.toml`, read
/// back by `--resume`, and hashed into `best.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResolvedRun {
    pub mrtune_version: String,
    pub seed: u64,
    pub controller: Family,
    pub warm_start: bool,
    #[serde(default)]
    pub genome: BTreeMap<String, GeneSpec>,
    pub base: ControllerConfig,
    pub output: OutputConfig,
    pub ga: GaConfig,
    pub objective: ObjectiveConfig,
    pub rig: RigConfig,
}

impl ResolvedRun {
    /// Parses the text of a `config.resolved.toml`; concrete for the reason
    /// [`ResolvedExternal::from_toml`] gives.
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        parse_toml(text)
    }

    /// Validates every part; errors name the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.rig.validate()?;
        self.objective.validate()?;
        if matches!(self.ga.algorithm, crate::ga::Algorithm::Nsga2(_))
            && self.objective.pareto.is_none()
        {
            return Err(ConfigError::Invalid {
                key: "optimizer".into(),
                what: format!(
                    "NSGA-II minimises the terms of the objective's [pareto] table, and objective `{}` has none (see objectives/pareto_rms_current.toml)",
                    self.objective.name
                ),
            });
        }
        self.output.validate()?;
        self.ga.validate().map_err(|e| ConfigError::Invalid {
            key: "ga".into(),
            what: e.to_string(),
        })?;
        self.base.check("base", self.rig.damper.i_max_a)?;
        Codec::new(
            self.controller,
            &self.genome,
            &self.base,
            &self.rig.force_tracking,
        )?
        .check_ranges(self.rig.damper.i_max_a)?;
        Ok(())
    }

    /// TOML text of this resolved run.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("resolved run serialises to TOML")
    }

    /// SHA-256 (hex) of the resolved config with the wall-clock budget removed, so that
    /// extending `--max-time` on resume keeps the identity of the run.
    pub fn hash(&self) -> String {
        let mut c = self.clone();
        c.ga.termination.max_time_s = None;
        sha256_hex(&c.to_toml())
    }

    /// The tuning problem (runs the passive baselines).
    pub fn problem(&self) -> Result<TuningProblem, ObjectiveError> {
        let codec = Codec::new(
            self.controller,
            &self.genome,
            &self.base,
            &self.rig.force_tracking,
        )?;
        let evaluator = Evaluator::new(&self.rig, &self.objective)?;
        Ok(TuningProblem {
            codec,
            evaluator,
            fingerprint: self.hash(),
        })
    }
}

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

impl ParetoSet<serde_json::Value> {
    /// Parses the `pareto.json` of an external objective.
    pub fn from_json(text: &str) -> Result<Self, serde_json::Error> {
        serde_json::from_str(text)
    }

    /// The pretty-printed JSON of an external objective's `pareto.json`.
    pub fn to_json_pretty(&self) -> String {
        serde_json::to_string_pretty(self).expect("a front serialises to JSON")
    }
}

/// Format tag of `best.json`.
pub const GAIN_SET_FORMAT: u32 = 1;

/// Format tag of `pareto.json`.
pub const PARETO_FORMAT: u32 = 1;

/// The front of a multi-objective run (`pareto.json`): every feasible non-dominated gain set,
/// each a complete gain set that verifies and exports like `best.json`. Over an external
/// objective the members are that run's own `best.json` documents (`M` = a JSON value, kind
/// `"pareto-external"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParetoSet<M = GainSet> {
    pub format: u32,
    /// `"pareto"`, or `"pareto-external"` (tells the file from a `best.json`).
    pub kind: String,
    /// The objective file's `[pareto]` terms; member k's values are
    /// `members[k].objective.objectives`.
    pub terms: Vec<String>,
    /// The hypervolume's reference point and the front's hypervolume against it.
    pub reference: Vec<f64>,
    pub hypervolume: f64,
    /// Index of the knee point ([`knee`]).
    pub knee: usize,
    /// Size of the whole front found; `members` holds at most `[pareto] members` of it,
    /// thinned by crowding distance ([`crate::ga::nsga2::thin`]).
    pub front_size: usize,
    /// Ordered by the first term (then the next ones).
    pub members: Vec<M>,
}

impl<M> ParetoSet<M> {
    /// The front's own shape, whatever its members: members present, a knee among them, one
    /// finite reference value per term, a finite hypervolume, a front at least as large as
    /// the members kept. The message names the key.
    pub fn check_shape(&self) -> Result<(), String> {
        if self.members.is_empty() {
            return Err("the front has no members".into());
        }
        if self.knee >= self.members.len() {
            return Err(format!(
                "`knee` = {} but the front keeps {} members (0 to {})",
                self.knee,
                self.members.len(),
                self.members.len() - 1
            ));
        }
        if self.terms.len() < 2 {
            return Err(format!(
                "`terms` has {} entries; a front has at least 2",
                self.terms.len()
            ));
        }
        if self.reference.len() != self.terms.len() {
            return Err(format!(
                "`reference` has {} values for {} terms",
                self.reference.len(),
                self.terms.len()
            ));
        }
        if let Some(r) = self.reference.iter().find(|r| !r.is_finite()) {
            return Err(format!("`reference` holds {r}; it must be finite"));
        }
        if !(self.hypervolume.is_finite() && self.hypervolume >= 0.0) {
            return Err(format!(
                "`hypervolume` = {}: must be finite and >= 0",
                self.hypervolume
            ));
        }
        if self.front_size < self.members.len() {
            return Err(format!(
                "`front_size` = {} is smaller than the {} members kept",
                self.front_size,
                self.members.len()
            ));
        }
        Ok(())
    }
}

impl ParetoSet<GainSet> {
    /// Parses a `pareto.json`; concrete for the reason [`ResolvedExternal::from_toml`] gives.
    pub fn from_json(text: &str) -> Result<Self, serde_json::Error> {
        serde_json::from_str(text)
    }

    /// The pretty-printed JSON of a `pareto.json` (no trailing newline).
    pub fn to_json_pretty(&self) -> String {
        serde_json::to_string_pretty(self).expect("a front serialises to JSON")
    }

    /// A simulator front: its shape, terms the objective knows, and each member's objective
    /// vector one value per term, and its gains valid ([`GainSet::check_consistent`]).
    pub fn check(&self) -> Result<(), String> {
        self.check_shape()?;
        for t in &self.terms {
            if !super::PARETO_TERMS.contains(&t.as_str()) {
                return Err(format!(
                    "`terms` holds `{t}`; known terms: {}",
                    super::PARETO_TERMS.join(", ")
                ));
            }
        }
        for (k, m) in self.members.iter().enumerate() {
            if m.objective.objectives.len() != self.terms.len() {
                return Err(format!(
                    "member {k}: {} objective values for {} terms",
                    m.objective.objectives.len(),
                    self.terms.len()
                ));
            }
            m.check_consistent()
                .map_err(|e| format!("member {k}: {e}"))?;
        }
        Ok(())
    }
}

/// The knee of a front: objectives normalised to [0, 1] over the front (a constant objective
/// counts 0), then the member closest (Euclidean) to the ideal point, the origin; ties go to
/// the lower index. It is the balanced compromise when every term matters equally per unit of
/// its range on the front.
pub fn knee(objectives: &[Vec<f64>]) -> usize {
    let m = objectives.first().map_or(0, |o| o.len());
    let (mut lo, mut hi) = (vec![f64::INFINITY; m], vec![f64::NEG_INFINITY; m]);
    for o in objectives {
        for j in 0..m {
            lo[j] = lo[j].min(o[j]);
            hi[j] = hi[j].max(o[j]);
        }
    }
    let mut best = (0, f64::INFINITY);
    for (k, o) in objectives.iter().enumerate() {
        let d: f64 = (0..m)
            .map(|j| {
                let span = hi[j] - lo[j];
                let x = if span > 0.0 {
                    (o[j] - lo[j]) / span
                } else {
                    0.0
                };
                x * x
            })
            .sum();
        if d < best.1 {
            best = (k, d);
        }
    }
    best.0
}

/// The members a `pareto.json` keeps of `front`: at most `cap`, thinned by crowding
/// distance ([`crate::ga::nsga2::thin`]), with their hypervolume against `reference` and the
/// index of their [`knee`]. Shared by the simulator and the external-objective fronts.
pub fn select_front(
    front: &[crate::ga::Individual],
    cap: usize,
    reference: &[f64],
) -> (Vec<usize>, f64, usize) {
    let evals: Vec<crate::ga::Evaluation> = front.iter().map(|i| i.eval.clone()).collect();
    let keep = crate::ga::nsga2::thin(&evals, cap);
    let objs: Vec<Vec<f64>> = keep.iter().map(|&k| evals[k].objectives.clone()).collect();
    (
        keep,
        crate::ga::nsga2::hypervolume(&objs, reference),
        knee(&objs),
    )
}

impl<M> ParetoSet<M> {
    /// The members `member` renders of the front `front`, thinned to `cap` by crowding, with
    /// the hypervolume against `reference` and the knee.
    pub fn from_front(
        kind: &str,
        terms: Vec<String>,
        reference: Vec<f64>,
        cap: usize,
        front: &[crate::ga::Individual],
        member: impl Fn(&crate::ga::Individual) -> M,
    ) -> Self {
        let (keep, hypervolume, knee) = select_front(front, cap, &reference);
        ParetoSet {
            format: PARETO_FORMAT,
            kind: kind.into(),
            terms,
            reference,
            hypervolume,
            knee,
            front_size: front.len(),
            members: keep.iter().map(|&k| member(&front[k])).collect(),
        }
    }
}

impl ParetoSet {
    /// The gain sets of the front `front` (thinned to `[pareto] members`), with their
    /// hypervolume and knee.
    pub fn new(
        run: &ResolvedRun,
        problem: &TuningProblem,
        front: &[crate::ga::Individual],
        r: &GaResult,
    ) -> Self {
        let pc = run.objective.pareto.clone();
        let reference = pc.as_ref().map_or(Vec::new(), |p| p.reference_point());
        let cap = pc.as_ref().map_or(40, |p| p.members);
        ParetoSet::from_front(
            "pareto",
            pc.map_or(Vec::new(), |p| p.terms),
            reference,
            cap,
            front,
            |ind| GainSet::from_genome(run, problem, &ind.genes, r),
        )
    }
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
