//! What a run optimises ([`Job`]) and how a run file becomes one: resolving the run config
//! with its rig, damper and objective files into one self-contained [`Resolved`] (what
//! `config.resolved.toml` holds), and the first engine of a run.

use std::fs;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use anyhow::{anyhow, Context};

use crate::cli::external::CommandProblem;
use crate::cli::folder::*;
use crate::cli::util::{load_damper, load_rig, read_text};
use crate::cli::{input, Failure};
use mrtune::config::RigConfig;
use mrtune::ga::GaConfig;
use mrtune::ga::{checkpoint, Engine, Problem};
use mrtune::objective::run::{
    ObjectiveRef, OutputConfig, ResolvedExternal, ResolvedRun, RunConfig,
};
use mrtune::objective::{ObjectiveConfig, TuningProblem};

pub(crate) fn relative(base: &Path, p: &str) -> PathBuf {
    let p = Path::new(p);
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        base.join(p)
    }
}

/// What a run optimises: the simulator-based objective or an external command.
pub enum Job {
    Model {
        run: ResolvedRun,
        problem: TuningProblem,
    },
    External {
        ext: ResolvedExternal,
        problem: CommandProblem,
    },
}

impl Job {
    pub fn problem(&self) -> &dyn Problem {
        match self {
            Job::Model { problem, .. } => problem,
            Job::External { problem, .. } => problem,
        }
    }
    pub(crate) fn fingerprint(&self) -> String {
        match self {
            Job::Model { run, .. } => run.hash(),
            Job::External { ext, .. } => ext.hash(),
        }
    }
    pub(crate) fn ga(&self) -> &GaConfig {
        match self {
            Job::Model { run, .. } => &run.ga,
            Job::External { ext, .. } => &ext.ga,
        }
    }
    pub(crate) fn output(&self) -> OutputConfig {
        match self {
            Job::Model { run, .. } => run.output,
            Job::External { ext, .. } => ext.output,
        }
    }
    pub(crate) fn seed(&self) -> u64 {
        match self {
            Job::Model { run, .. } => run.seed,
            Job::External { ext, .. } => ext.seed,
        }
    }
    pub(crate) fn to_toml(&self) -> String {
        match self {
            Job::Model { run, .. } => run.to_toml(),
            Job::External { ext, .. } => ext.to_toml(),
        }
    }
    pub(crate) fn warm_start_genomes(&self) -> Vec<Vec<f64>> {
        match self {
            Job::Model { run, problem } if run.warm_start => vec![problem.codec.base_genome()],
            Job::External { ext, problem } if ext.warm_start => {
                vec![problem.genes().genes.iter().map(|g| g.midpoint()).collect()]
            }
            _ => vec![],
        }
    }
    pub(crate) fn describe(&self) -> String {
        match self {
            Job::Model { run, problem } => format!(
                "tuning {} on {} scenario(s) ({})",
                run.controller.label(),
                problem.evaluator.prepared.len(),
                problem.evaluator.labels().join(", ")
            ),
            Job::External { ext, .. } => {
                format!("external objective `{}`", ext.external.command.join(" "))
            }
        }
    }
}

/// The resolved form of a run config, before the problem is built.
pub enum Resolved {
    Model(ResolvedRun),
    External(ResolvedExternal),
}

impl Resolved {
    pub(crate) fn set_seed(&mut self, seed: u64) {
        match self {
            Resolved::Model(r) => r.seed = seed,
            Resolved::External(e) => e.seed = seed,
        }
    }
    pub(crate) fn set_max_time(&mut self, t: Option<f64>) {
        match self {
            Resolved::Model(r) => r.ga.termination.max_time_s = t,
            Resolved::External(e) => e.ga.termination.max_time_s = t,
        }
    }
    pub(crate) fn validate(&self) -> Result<(), mrtune::config::ConfigError> {
        match self {
            Resolved::Model(r) => r.validate(),
            Resolved::External(e) => e.validate(),
        }
    }
    /// Validation for other commands (eval).
    pub fn validate_pub(&self) -> Result<(), mrtune::config::ConfigError> {
        self.validate()
    }
    pub(crate) fn seed(&self) -> u64 {
        match self {
            Resolved::Model(r) => r.seed,
            Resolved::External(e) => e.seed,
        }
    }

    /// Builds the problem (passive baselines, or the worker processes); `threads` sizes the
    /// default worker count.
    pub fn into_job(self, threads: usize, cancel: Arc<AtomicBool>) -> Result<Job, Failure> {
        match self {
            Resolved::Model(run) => {
                let problem = run
                    .problem()
                    .context("cannot set up the objective")
                    .map_err(input)?;
                Ok(Job::Model { run, problem })
            }
            Resolved::External(ext) => {
                let genes = ext.genes().map_err(input)?;
                let cwd = PathBuf::from(ext.external.cwd.clone().unwrap_or_else(|| ".".into()));
                let workers = ext.external.workers.unwrap_or(threads.max(1));
                let problem = CommandProblem::new(genes, &ext.external, cwd, workers, cancel)
                    .with_context(|| {
                        format!(
                            "cannot start the external objective `{}`",
                            ext.external.command.join(" ")
                        )
                    })
                    .map_err(input)?;
                Ok(Job::External { ext, problem })
            }
        }
    }
}

/// Reads a run config and inlines every file it names.
pub fn resolve(path: &Path) -> Result<Resolved, Failure> {
    let text = read_text(path)?;
    let mut rc = RunConfig::from_toml(&text)
        .with_context(|| format!("invalid run config {}", path.display()))
        .map_err(input)?;
    if let Some(a) = rc.optimizer.take() {
        if rc.ga.algorithm != mrtune::ga::Algorithm::Ga {
            return Err(input(anyhow!(
                "invalid run config {}: the algorithm is set twice (`[optimizer]` and `ga.algorithm`); keep `[optimizer]`",
                path.display()
            )));
        }
        let w = match &a {
            mrtune::ga::Algorithm::Cmaes(c) => c.check(),
            mrtune::ga::Algorithm::Shade(c) => c.check(),
            _ => None,
        };
        if let Some(w) = w {
            return Err(input(anyhow!(
                "invalid run config {}: `optimizer`: {w}",
                path.display()
            )));
        }
        rc.ga.algorithm = a;
    }
    let dir = path.parent().unwrap_or(Path::new("."));
    let objective = match &rc.objective {
        ObjectiveRef::Command(c) => {
            if rc.rig.is_some()
                || rc.damper.is_some()
                || rc.controller.is_some()
                || rc.base.is_some()
            {
                return Err(input(anyhow!(
                    "invalid run config {}: `rig`, `damper`, `controller` and `base` have no meaning with an external objective",
                    path.display()
                )));
            }
            let mut c = c.clone();
            if let Some(p) = c.command.first_mut() {
                if p.contains('/') && !Path::new(p.as_str()).is_absolute() {
                    *p = relative(dir, p).to_string_lossy().into_owned();
                }
            }
            let cwd = c
                .cwd
                .as_deref()
                .map_or(dir.to_path_buf(), |d| relative(dir, d));
            let cwd = if cwd.as_os_str().is_empty() {
                PathBuf::from(".")
            } else {
                cwd
            };
            c.cwd = Some(
                fs::canonicalize(&cwd)
                    .unwrap_or(cwd)
                    .to_string_lossy()
                    .into_owned(),
            );
            return Ok(Resolved::External(ResolvedExternal {
                mrtune_version: env!("CARGO_PKG_VERSION").into(),
                seed: rc.seed,
                warm_start: rc.warm_start,
                genome: rc.genome,
                output: rc.output,
                ga: rc.ga,
                external: c,
            }));
        }
        ObjectiveRef::File(f) => {
            let op = relative(dir, f);
            ObjectiveConfig::from_toml(&read_text(&op)?)
                .with_context(|| format!("invalid objective {}", op.display()))
                .map_err(input)?
        }
    };
    let controller = rc.controller.ok_or_else(|| {
        input(anyhow!(
            "invalid run config {}: `controller` (\"pid\", \"fuzzy-pid\", \"scheduled\" or \"balance\") is needed with an objective file",
            path.display()
        ))
    })?;
    let mut rig = match &rc.rig {
        Some(r) => load_rig(&relative(dir, r))?,
        None => RigConfig::default(),
    };
    if let Some(d) = &rc.damper {
        rig.damper = load_damper(&relative(dir, d))?;
    }
    let base = rc.base.clone().unwrap_or_else(|| rig.controller.clone());
    let mut run = ResolvedRun {
        mrtune_version: env!("CARGO_PKG_VERSION").into(),
        seed: rc.seed,
        controller,
        warm_start: rc.warm_start,
        genome: rc.genome,
        base,
        output: rc.output,
        ga: rc.ga,
        objective,
        rig,
    };
    // `[crossings]`: searched once here (after the checks, it simulates), recorded in
    // config.resolved.toml
    if run.objective.crossings.is_some() {
        run.validate()
            .with_context(|| format!("invalid run config {}", path.display()))
            .map_err(input)?;
        mrtune::objective::crossings::pin(&mut run.objective, &run.rig)
            .with_context(|| format!("invalid run config {}", path.display()))
            .map_err(input)?;
    }
    Ok(Resolved::Model(run))
}

/// A fresh engine for `job` (generation 0); refuses a genome with nothing to tune.
pub(crate) fn new_engine(job: &Job, source: &Path) -> Result<Engine, Failure> {
    if job.problem().genes().free().is_empty() {
        return Err(input(anyhow!(
            "invalid run config {}: `genome` has no free gene to tune (give at least one gene bounds)",
            source.display()
        )));
    }
    Engine::new(
        job.ga().clone(),
        job.problem().genes().clone(),
        job.seed(),
        &job.warm_start_genomes(),
    )
    .with_context(|| format!("invalid GA settings in {}", source.display()))
    .map_err(input)
}

/// Reads a results folder's `config.resolved.toml`.
pub(crate) fn read_resolved(path: &Path) -> Result<Resolved, Failure> {
    parse_resolved(&read_text(path)?, &path.display().to_string())
}

/// Parses the text of a `config.resolved.toml`; `origin` names it in errors.
pub fn parse_resolved(text: &str, origin: &str) -> Result<Resolved, Failure> {
    let v = mrtune::config::parse_toml_value(text)
        .with_context(|| format!("invalid {origin}"))
        .map_err(input)?;
    let r = if v.get("external").is_some() {
        Resolved::External(
            ResolvedExternal::from_toml(text)
                .with_context(|| format!("invalid {origin}"))
                .map_err(input)?,
        )
    } else {
        Resolved::Model(
            ResolvedRun::from_toml(text)
                .with_context(|| format!("invalid {origin}"))
                .map_err(input)?,
        )
    };
    r.validate()
        .with_context(|| format!("invalid {origin}"))
        .map_err(input)?;
    Ok(r)
}

/// Why a checkpoint does not belong to the run beside it, as precisely as the file allows.
pub(crate) fn mismatch_reason(bytes: &[u8], job: &Job) -> String {
    match checkpoint::saved_settings(bytes) {
        Some((seed, _)) if seed != job.seed() => format!(
            "it was saved with seed {seed}, and {RESOLVED} now says seed {}",
            job.seed()
        ),
        Some((_, mut ga)) => {
            ga.termination.max_time_s = job.ga().termination.max_time_s;
            if &ga != job.ga() {
                format!("the GA settings in {RESOLVED} differ from the ones it was saved with")
            } else {
                format!("the genes or the objective in {RESOLVED} differ from the ones it was saved with")
            }
        }
        None => "it cannot be decoded".into(),
    }
}
