//! Tuning-run configuration (`configs/*.toml`), its self-contained resolved form
//! (`config.resolved.toml`), and the gain set a run produces (`best.json`).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::{Codec, Evaluator, Family, GeneSpec, ObjectiveConfig, ObjectiveError, TuningProblem};
use crate::config::{parse_toml, ConfigError, ControllerConfig, RigConfig};
use crate::ga::GaConfig;

/// Lower-case hex SHA-256 of a text.
pub(super) fn sha256_hex(text: &str) -> String {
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

pub use super::gain_set::*;
pub use super::pareto_set::*;
