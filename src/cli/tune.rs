//! `mrtune tune`: an overnight GA tuning run with progress, checkpoints, resume, signals, and a
//! results folder (config, history, evaluations, checkpoint, best gain set, summary, plots).

use std::fs;
use std::io::{BufRead, BufWriter, IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{anyhow, Context};
use indicatif::{ProgressBar, ProgressStyle};

use super::cluster::Cluster;
use super::external::CommandProblem;
use super::folder::{self, FolderLock};
use super::util::{load_damper, load_rig, read_text, write_atomic};
use super::{input, io, CliResult, Failure};
use mrtune::config::RigConfig;
use mrtune::ga::GaConfig;
use mrtune::ga::{
    checkpoint, Control, Engine, GaResult, GenerationStats, Observer, Problem, Timing,
};
use mrtune::objective::run::{
    GainSet, ObjectiveRef, OutputConfig, ResolvedExternal, ResolvedRun, RunConfig,
};
use mrtune::objective::{ObjectiveConfig, TuningProblem};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Run config (TOML), e.g. configs/quick.toml.
    #[arg(required_unless_present = "resume")]
    config: Option<PathBuf>,
    /// Seed of the GA (overrides the config's).
    #[arg(long)]
    seed: Option<u64>,
    /// Worker threads (default: all cores). Changes speed only, never results.
    #[arg(long)]
    threads: Option<usize>,
    /// Results folder (default: results/<config>-s<seed>-<UTC time>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Continue the run in this folder from its checkpoint.
    #[arg(long, conflicts_with_all = ["config", "seed", "out", "force"])]
    resume: Option<PathBuf>,
    /// Wall-clock budget, e.g. `90s`, `20min`, `8h`.
    #[arg(long, allow_hyphen_values = true)]
    max_time: Option<String>,
    /// Write into an existing non-empty results folder.
    #[arg(long)]
    force: bool,
}

/// Writes a line to stderr, ignoring failures: a closed terminal or pipe must not end a run
/// (SIGPIPE stays ignored in `tune`, and `eprintln!` would panic on EPIPE).
macro_rules! say {
    ($($arg:tt)*) => {{
        let _ = writeln!(std::io::stderr(), $($arg)*);
    }};
}

/// File names inside a results folder.
pub const RESOLVED: &str = "config.resolved.toml";
pub const CHECKPOINT: &str = "checkpoint.bin";
pub const HISTORY: &str = "history.csv";
pub const EVALUATIONS: &str = "evaluations.jsonl";
pub const BEST: &str = "best.json";
pub const SUMMARY: &str = "summary.md";
/// Wall-clock facts of the run (start, end, wall time, status): the one file that depends on
/// the clock, kept out of the reproducible files.
pub const RUN: &str = "run.json";

/// Writes `run.json` (ignoring a failure: it is information, not a result).
fn write_run_info(
    dir: &Path,
    status: &str,
    termination: Option<&str>,
    wall_s: f64,
    threads: usize,
    ranks: usize,
) {
    let v = serde_json::json!({
        "status": status,
        "termination": termination,
        "wall_time_s": wall_s,
        "updated": humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string(),
        "mrtune_version": env!("CARGO_PKG_VERSION"),
        "threads": threads,
        "ranks": ranks,
        "pid": std::process::id(),
    });
    let _ = write_atomic(&dir.join(RUN), format!("{v:#}\n").as_bytes());
}

/// Points `results/latest` at a new default results folder (Unix; atomic via rename).
fn link_latest(dir: &Path) {
    #[cfg(unix)]
    if let (Some(parent), Some(name)) = (dir.parent(), dir.file_name()) {
        let tmp = parent.join(format!(".latest.tmp{}", std::process::id()));
        let _ = fs::remove_file(&tmp);
        if std::os::unix::fs::symlink(name, &tmp).is_ok()
            && fs::rename(&tmp, parent.join("latest")).is_err()
        {
            let _ = fs::remove_file(&tmp);
        }
    }
}

fn parse_budget(s: &str) -> Result<f64, Failure> {
    let d = humantime::parse_duration(s)
        .map_err(|e| input(anyhow!("--max-time {s:?}: {e} (examples: 90s, 20min, 8h)")))?;
    if d.is_zero() {
        return Err(input(anyhow!("--max-time {s:?}: must be longer than zero")));
    }
    Ok(d.as_secs_f64())
}

fn relative(base: &Path, p: &str) -> PathBuf {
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
    fn fingerprint(&self) -> String {
        match self {
            Job::Model { run, .. } => run.hash(),
            Job::External { ext, .. } => ext.hash(),
        }
    }
    fn ga(&self) -> &GaConfig {
        match self {
            Job::Model { run, .. } => &run.ga,
            Job::External { ext, .. } => &ext.ga,
        }
    }
    fn output(&self) -> OutputConfig {
        match self {
            Job::Model { run, .. } => run.output,
            Job::External { ext, .. } => ext.output,
        }
    }
    fn seed(&self) -> u64 {
        match self {
            Job::Model { run, .. } => run.seed,
            Job::External { ext, .. } => ext.seed,
        }
    }
    fn to_toml(&self) -> String {
        match self {
            Job::Model { run, .. } => run.to_toml(),
            Job::External { ext, .. } => ext.to_toml(),
        }
    }
    fn warm_start_genomes(&self) -> Vec<Vec<f64>> {
        match self {
            Job::Model { run, problem } if run.warm_start => vec![problem.codec.base_genome()],
            Job::External { ext, problem } if ext.warm_start => {
                vec![problem.genes().genes.iter().map(|g| g.midpoint()).collect()]
            }
            _ => vec![],
        }
    }
    fn describe(&self) -> String {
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
    fn set_seed(&mut self, seed: u64) {
        match self {
            Resolved::Model(r) => r.seed = seed,
            Resolved::External(e) => e.seed = seed,
        }
    }
    fn set_max_time(&mut self, t: Option<f64>) {
        match self {
            Resolved::Model(r) => r.ga.termination.max_time_s = t,
            Resolved::External(e) => e.ga.termination.max_time_s = t,
        }
    }
    fn validate(&self) -> Result<(), mrtune::config::ConfigError> {
        match self {
            Resolved::Model(r) => r.validate(),
            Resolved::External(e) => e.validate(),
        }
    }
    /// Validation for other commands (eval).
    pub fn validate_pub(&self) -> Result<(), mrtune::config::ConfigError> {
        self.validate()
    }
    fn seed(&self) -> u64 {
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
fn new_engine(job: &Job, source: &Path) -> Result<Engine, Failure> {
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

/// Removes what this run wrote into a folder it created, and the folder, when the run ends
/// before it computed anything worth keeping.
fn abandon_new_folder(dir: &Path, created: bool) {
    if created {
        let _ = folder::clear_run_files(dir);
        let _ = fs::remove_file(dir.join(folder::LOCK));
        let _ = fs::remove_dir(dir);
    }
}

/// Reads a results folder's `config.resolved.toml`.
fn read_resolved(path: &Path) -> Result<Resolved, Failure> {
    parse_resolved(&read_text(path)?, &path.display().to_string())
}

/// Parses the text of a `config.resolved.toml`; `origin` names it in errors.
pub(super) fn parse_resolved(text: &str, origin: &str) -> Result<Resolved, Failure> {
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

fn utc_stamp() -> String {
    let t = humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string();
    t.replace(['-', ':'], "")
        .replace('T', "-")
        .trim_end_matches('Z')
        .to_string()
}

fn history_csv(stats: &[GenerationStats]) -> String {
    // a multi-objective run adds the hypervolume of its front (NaN for the other algorithms)
    let hv = stats.iter().any(|h| !h.hypervolume.is_nan());
    let mut s = String::from(
        "generation,evaluations,cache_hits,best_cost,gen_best,mean,median,worst,feasible,diversity,reseeded",
    );
    s.push_str(if hv { ",hypervolume\n" } else { "\n" });
    for h in stats {
        s.push_str(&format!(
            "{},{},{},{:e},{:e},{:e},{:e},{:e},{},{:e},{}",
            h.generation,
            h.evaluations,
            h.cache_hits,
            h.best_cost,
            h.gen_best,
            h.mean,
            h.median,
            h.worst,
            h.feasible,
            h.diversity,
            h.reseeded
        ));
        if hv {
            s.push_str(&format!(",{:e}", h.hypervolume));
        }
        s.push('\n');
    }
    s
}

/// Keeps only the lines of generations ≤ `last` (after a resume).
fn truncate_evaluations(path: &Path, last: Option<u64>) -> Result<(), Failure> {
    if !path.exists() {
        return Ok(());
    }
    let f = fs::File::open(path)
        .with_context(|| format!("cannot read {}", path.display()))
        .map_err(input)?;
    let mut keep = String::new();
    for line in std::io::BufReader::new(f).lines() {
        let line = line.map_err(io)?;
        let g = serde_json::from_str::<serde_json::Value>(&line)
            .ok()
            .and_then(|v| v["generation"].as_u64());
        if let (Some(g), Some(l)) = (g, last) {
            if g <= l {
                keep.push_str(&line);
                keep.push('\n');
            }
        }
    }
    write_atomic(path, keep.as_bytes())
}

struct RunObserver<'a> {
    dir: &'a Path,
    fingerprint: String,
    every: u64,
    names: Vec<String>,
    units: Vec<String>,
    free: Vec<bool>,
    bar: Option<ProgressBar>,
    /// The bar counts evaluations (a run bounded by evaluations only), not generations.
    bar_in_evaluations: bool,
    last_log: Instant,
    evals: BufWriter<fs::File>,
    error: Option<Failure>,
}

impl RunObserver<'_> {
    fn save(&mut self, engine: &Engine) -> Result<(), Failure> {
        self.evals.flush().map_err(io)?;
        write_atomic(
            &self.dir.join(HISTORY),
            history_csv(&engine.state.history).as_bytes(),
        )?;
        write_atomic(
            &self.dir.join(CHECKPOINT),
            &checkpoint::to_bytes(engine, &self.fingerprint),
        )
    }

    fn line(&self, s: &GenerationStats, engine: &Engine, t: &Timing) -> String {
        let best = engine.best();
        let red = best
            .map(|b| {
                let r = &b.eval.report;
                let g = |k: &str| r.get(&format!("mean.rms_reduction_pct.{k}")).copied();
                match (g("bounce"), g("pitch"), g("roll")) {
                    (Some(z), Some(p), Some(q)) => format!("RMS↓ {z:.1}/{p:.1}/{q:.1} %"),
                    // an external objective: its own metrics, the first few by name
                    _ => r
                        .iter()
                        .take(3)
                        .map(|(k, v)| format!("{k} {v:.5}"))
                        .collect::<Vec<_>>()
                        .join(", "),
                }
            })
            .unwrap_or_default();
        // a long genome would fill the terminal: the first few genes, then a count
        const SHOWN: usize = 6;
        let genes = best
            .map(|b| {
                let all: Vec<String> = self
                    .names
                    .iter()
                    .zip(&self.units)
                    .zip(&b.genes)
                    .zip(&self.free)
                    .filter(|(_, free)| **free)
                    .map(|(((n, u), v), _)| format!("{n} = {v:.5} {u}"))
                    .collect();
                let more = all.len().saturating_sub(SHOWN);
                let mut text = all.into_iter().take(SHOWN).collect::<Vec<_>>().join(", ");
                if more > 0 {
                    text.push_str(&format!(", … {more} more in evaluations.jsonl"));
                }
                text
            })
            .unwrap_or_default();
        format!(
            "gen {} evals {} ({:.0}/s, cache {}) best J = {}{} {red} [{genes}]",
            s.generation,
            s.evaluations,
            t.evals_per_s,
            s.cache_hits,
            super::util::num(s.best_cost, 5),
            match (
                best.is_some_and(|b| !b.eval.is_feasible()),
                engine.state.best_island
            ) {
                (true, _) => " (infeasible)".to_string(),
                (false, Some(k)) => format!(" (island {k})"),
                (false, None) => String::new(),
            },
        )
    }
}

impl Observer for RunObserver<'_> {
    fn on_generation(&mut self, s: &GenerationStats, engine: &Engine, t: &Timing) -> Control {
        let g = s.generation;
        let mut write = || -> std::io::Result<()> {
            for (i, (x, e)) in engine
                .state
                .genomes
                .iter()
                .zip(&engine.state.evals)
                .enumerate()
            {
                let genes: serde_json::Map<String, serde_json::Value> = self
                    .names
                    .iter()
                    .cloned()
                    .zip(x.iter().map(|v| serde_json::json!(v)))
                    .collect();
                let row = serde_json::json!({
                    "generation": g, "index": i, "genes": genes, "cost": e.cost,
                    "violation": e.violation, "feasible": e.is_feasible(),
                    "failure": e.failure, "metrics": e.report,
                });
                writeln!(self.evals, "{row}")?;
            }
            Ok(())
        };
        if let Err(e) = write() {
            self.error = Some(io(
                anyhow::Error::new(e).context(format!("writing {EVALUATIONS}"))
            ));
            return Control::Stop;
        }
        if (g + 1).is_multiple_of(self.every.max(1)) {
            if let Err(e) = self.save(engine) {
                self.error = Some(e);
                return Control::Stop;
            }
        }
        let line = self.line(s, engine, t);
        match &self.bar {
            Some(b) => {
                b.set_position(if self.bar_in_evaluations {
                    engine.state.evaluations
                } else {
                    g + 1
                });
                b.set_message(line);
            }
            None => {
                if self.last_log.elapsed() >= Duration::from_secs(2) || g == 0 {
                    say!("[{:>8.1}s] {line}", t.elapsed.as_secs_f64());
                    self.last_log = Instant::now();
                }
            }
        }
        Control::Continue
    }

    fn on_event(&mut self, e: &mrtune::ga::Event) {
        let msg = e.to_string();
        match &self.bar {
            Some(b) => b.println(msg),
            None => say!("{msg}"),
        }
    }
}

/// Largest `--threads` accepted: more threads than this only cost start-up time.
pub const MAX_THREADS: usize = 256;

/// Checks `--threads`; `None` means all cores.
pub fn check_threads(t: Option<usize>) -> Result<usize, Failure> {
    match t {
        Some(n) if n == 0 || n > MAX_THREADS => Err(input(anyhow!(
            "--threads {n}: must be between 1 and {MAX_THREADS}"
        ))),
        Some(n) => Ok(n),
        None => Ok(std::thread::available_parallelism().map_or(1, |n| n.get())),
    }
}

/// Why a checkpoint does not belong to the run beside it, as precisely as the file allows.
fn mismatch_reason(bytes: &[u8], job: &Job) -> String {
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

/// `mrtune tune`; with a `cluster`, this process is its rank 0 and the other ranks evaluate.
pub fn run(a: Args, cluster: Option<&dyn Cluster>) -> CliResult {
    let max_time = a.max_time.as_deref().map(parse_budget).transpose()?;
    let resuming = a.resume.is_some();
    let threads = match (a.threads, cluster) {
        (None, Some(c)) => c.default_threads(),
        (t, _) => check_threads(t)?,
    };
    // set by SIGINT/SIGTERM, and by an external objective that can never answer
    let cancel = Arc::new(AtomicBool::new(false));
    let (job, dir, mut engine, _lock, created) = if let Some(dir) = &a.resume {
        if !dir.is_dir() {
            return Err(input(anyhow!(
                "--resume {}: not a results folder",
                dir.display()
            )));
        }
        let lock = FolderLock::acquire(dir)?;
        let rp = dir.join(RESOLVED);
        let mut resolved = read_resolved(&rp)?;
        if max_time.is_some() {
            resolved.set_max_time(max_time);
        }
        let job = resolved.into_job(threads, Arc::clone(&cancel))?;
        let cp = dir.join(CHECKPOINT);
        let engine = if cp.exists() {
            let bytes = fs::read(&cp)
                .with_context(|| format!("cannot read {}", cp.display()))
                .map_err(input)?;
            let mut engine = match checkpoint::from_bytes(&bytes, &job.fingerprint()) {
                Ok(e) => e,
                Err(checkpoint::CheckpointError::ProblemMismatch) => {
                    return Err(input(anyhow!(
                        "cannot resume from {}: {}",
                        cp.display(),
                        mismatch_reason(&bytes, &job)
                    )))
                }
                Err(e) => {
                    return Err(input(
                        anyhow::Error::new(e)
                            .context(format!("cannot resume from {}", cp.display())),
                    ))
                }
            };
            engine.config.termination.max_time_s = job.ga().termination.max_time_s;
            // a run stopped by its wall-clock budget continues when given a new budget
            if engine.state.finished == Some(mrtune::ga::TerminationReason::TimeBudget) {
                if max_time.is_some() {
                    engine.state.finished = None;
                } else {
                    say!(
                        "note: this run was stopped by its wall-clock budget; pass --max-time to continue it"
                    );
                }
            } else if let Some(reason) = engine.state.finished {
                say!(
                    "note: this run already finished ({reason}); --resume only continues an interrupted or time-limited run, so the results are rewritten unchanged. To search longer, start a new run with a larger limit under [ga.termination]."
                );
            }
            engine
        } else {
            // killed before its first checkpoint: config.resolved.toml is all it takes to start
            // again from generation 0, which is exactly where the run began
            say!(
                "note: {} has no checkpoint yet; starting the run again from generation 0",
                dir.display()
            );
            new_engine(&job, &rp)?
        };
        (job, dir.clone(), engine, lock, false)
    } else {
        let path = a
            .config
            .as_ref()
            .expect("clap requires CONFIG without --resume");
        let mut resolved = resolve(path)?;
        if let Some(s) = a.seed {
            resolved.set_seed(s);
        }
        if max_time.is_some() {
            resolved.set_max_time(max_time);
        }
        resolved
            .validate()
            .with_context(|| format!("invalid run config {}", path.display()))
            .map_err(input)?;
        let dir = a.out.clone().unwrap_or_else(|| {
            let stem = path
                .file_stem()
                .map_or("run".into(), |s| s.to_string_lossy().into_owned());
            PathBuf::from("results").join(format!("{stem}-s{}-{}", resolved.seed(), utc_stamp()))
        });
        if dir.exists() && !dir.is_dir() {
            return Err(input(anyhow!(
                "{} is a file, not a results folder",
                dir.display()
            )));
        }
        let job = resolved
            .into_job(threads, Arc::clone(&cancel))
            .map_err(|f| match f {
                Failure::Input(e) => input(e.context(format!("run config {}", path.display()))),
                other => other,
            })?;
        let engine = new_engine(&job, path)?;
        let created = !dir.exists();
        fs::create_dir_all(&dir)
            .with_context(|| format!("cannot create {}", dir.display()))
            .map_err(io)?;
        let lock = FolderLock::acquire(&dir)?;
        let old = folder::entries(&dir)?;
        if !old.is_empty() {
            if !a.force {
                let why = if dir.join(RESOLVED).exists() && !dir.join(CHECKPOINT).exists() {
                    format!(
                        "holds a run that stopped before its first checkpoint; continue it with `mrtune tune --resume {}`, or pass --force to start over",
                        dir.display()
                    )
                } else {
                    "is not empty; refusing to overwrite a previous run (pass --force, or --resume it)".into()
                };
                return Err(input(anyhow!("{} {why}", dir.display())));
            }
            let n = folder::clear_run_files(&dir)?;
            say!(
                "--force: removed {n} file(s) of the previous run in {}",
                dir.display()
            );
        }
        write_atomic(&dir.join(RESOLVED), job.to_toml().as_bytes())?;
        if a.out.is_none() {
            link_latest(&dir);
        }
        (job, dir, engine, lock, created)
    };
    let problem = job.problem();
    write_run_info(
        &dir,
        "running",
        None,
        engine.elapsed().as_secs_f64(),
        threads,
        cluster.map_or(1, |c| c.ranks()),
    );

    // evaluations.jsonl continues where the checkpoint stands
    let last = engine.state.history.last().map(|h| h.generation);
    if resuming {
        truncate_evaluations(&dir.join(EVALUATIONS), last)?;
    }
    let evals = fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(dir.join(EVALUATIONS))
        .with_context(|| format!("cannot open {}", dir.join(EVALUATIONS).display()))
        .map_err(io)?;

    let term = Arc::new(AtomicBool::new(false));
    for (sig, code) in [
        (signal_hook::consts::SIGINT, 130),
        (signal_hook::consts::SIGTERM, 143),
    ] {
        // a second signal while saving ends the process at once
        signal_hook::flag::register_conditional_shutdown(sig, code, Arc::clone(&cancel))
            .map_err(io)?;
        signal_hook::flag::register(sig, Arc::clone(&cancel)).map_err(io)?;
    }
    signal_hook::flag::register(signal_hook::consts::SIGTERM, Arc::clone(&term)).map_err(io)?;

    let tty = std::io::stderr().is_terminal();
    let bar = tty.then(|| {
        // counted in generations, or in evaluations when only an evaluation budget is set
        let term = &job.ga().termination;
        let (b, unit, pos) = match (term.max_generations, term.max_evaluations) {
            (Some(n), _) => (ProgressBar::new(n), "gen", engine.state.generation),
            (None, Some(e)) => (ProgressBar::new(e), "evals", engine.state.evaluations),
            (None, None) => (ProgressBar::new_spinner(), "gen", engine.state.generation),
        };
        b.set_style(
            ProgressStyle::with_template(&format!(
                "{{elapsed_precise}} [{{bar:28}}] {{pos}}/{{len}} {unit}, ETA {{eta}}  {{msg}}"
            ))
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        b.set_position(pos);
        b
    });
    say!(
        "mrtune {}: {}, {}, seed {}, population {}, {} free gene(s); results in {}",
        env!("CARGO_PKG_VERSION"),
        job.describe(),
        job.ga().algorithm.name(),
        job.seed(),
        job.ga().population,
        problem.genes().free().len(),
        dir.display()
    );
    let mut obs = RunObserver {
        dir: &dir,
        fingerprint: job.fingerprint(),
        every: job.output().checkpoint_every,
        names: problem
            .genes()
            .genes
            .iter()
            .map(|g| g.name.clone())
            .collect(),
        units: problem
            .genes()
            .genes
            .iter()
            .map(|g| g.unit.clone())
            .collect(),
        free: problem.genes().genes.iter().map(|g| g.is_free()).collect(),
        bar,
        bar_in_evaluations: job.ga().termination.max_generations.is_none()
            && job.ga().termination.max_evaluations.is_some(),
        last_log: Instant::now(),
        evals: BufWriter::new(evals),
        error: None,
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| input(anyhow!("--threads: {e}")))?;
    let spread = match cluster {
        Some(c) => {
            if let Err(e) = c.start(&job.to_toml(), a.threads) {
                // a rank could not set the run up: nothing ran, so no folder is left behind
                drop(obs);
                abandon_new_folder(&dir, created);
                return Err(e);
            }
            say!(
                "mpi: {} rank(s) evaluate each generation ({} thread(s) on rank 0)",
                c.ranks(),
                threads
            );
            Some(c.spread(problem))
        }
        None => None,
    };
    let run_problem: &dyn Problem = spread.as_deref().unwrap_or(problem);
    let wall = Instant::now();
    let generation0 = engine.state.generation;
    let result = pool.install(|| engine.run(run_problem, &mut obs, Some(&cancel)));
    drop(spread);
    if let Some(c) = cluster {
        say!(
            "{}",
            c.summary(
                wall.elapsed().as_secs_f64(),
                engine.state.generation.saturating_sub(generation0) + 1
            )
        );
    }
    if let Some(b) = &obs.bar {
        b.finish_and_clear();
    }
    if let Some(e) = obs.error.take() {
        return Err(e);
    }
    if let Job::External { problem, .. } = &job {
        if let Some(why) = problem.fatal() {
            // nothing worth keeping was computed: leave the folder as it was before this run
            drop(obs);
            abandon_new_folder(&dir, created);
            return Err(input(anyhow!("{why}")));
        }
    }
    obs.save(&engine)?;
    let interrupted = result.reason == mrtune::ga::TerminationReason::Cancelled;
    write_run_info(
        &dir,
        if interrupted {
            "interrupted"
        } else {
            "finished"
        },
        Some(&result.reason.to_string()),
        engine.elapsed().as_secs_f64(),
        threads,
        cluster.map_or(1, |c| c.ranks()),
    );
    let plots = !interrupted && job.output().plots;
    if engine.best().is_none() {
        // stopped before one generation was complete: there is no result to report yet
        say!(
            "interrupted before generation 0 was evaluated: checkpoint saved; continue with `mrtune tune --resume {}`",
            dir.display()
        );
        return Ok(ExitCode::from(if term.load(Ordering::SeqCst) {
            143
        } else {
            130
        }));
    }
    match &job {
        Job::Model { run, problem } => finish(
            &dir,
            run,
            problem,
            &result,
            plots,
            &pool,
            &engine.state.history,
            &engine.pareto_front(),
        )?,
        Job::External { ext, problem } => finish_external(
            &dir,
            ext,
            problem.genes(),
            &result,
            plots,
            &engine.state.history,
            &engine.pareto_front(),
        )?,
    }
    if !interrupted && !result.best.eval.is_feasible() {
        // a run that found nothing feasible is not a result: say why, by count
        let mut reasons: std::collections::BTreeMap<String, usize> = Default::default();
        for e in &engine.state.evals {
            let why = e.failure.clone().unwrap_or_else(|| {
                if e.violation != 0.0 {
                    format!("violation {}", e.violation)
                } else {
                    format!("cost {}", e.cost)
                }
            });
            *reasons.entry(why).or_default() += 1;
        }
        let mut list: Vec<(String, usize)> = reasons.into_iter().collect();
        list.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
        eprintln!(
            "error: no feasible point in {} evaluations; the results in {} describe the least infeasible one. Why the last generation's {} candidates failed:",
            result.evaluations,
            dir.display(),
            engine.state.evals.len()
        );
        for (why, n) in list.iter().take(10) {
            eprintln!("  {n:>6} × {why}");
        }
        return Ok(ExitCode::from(2));
    }
    if interrupted {
        let code = if term.load(Ordering::SeqCst) {
            143
        } else {
            130
        };
        say!(
            "interrupted: checkpoint saved; continue with `mrtune tune --resume {}`",
            dir.display()
        );
        return Ok(ExitCode::from(code));
    }
    Ok(ExitCode::SUCCESS)
}

/// Writes best.json, summary.md and the plots, and prints the summary table.
#[allow(clippy::too_many_arguments)]
fn finish(
    dir: &Path,
    run: &ResolvedRun,
    problem: &TuningProblem,
    r: &GaResult,
    plots: bool,
    pool: &rayon::ThreadPool,
    history: &[GenerationStats],
    front: &[mrtune::ga::Individual],
) -> Result<(), Failure> {
    let best = GainSet::from_result(run, problem, r);
    let base = GainSet::from_genome(run, problem, &problem.codec.base_genome(), r);
    let json = best.to_json_pretty();
    write_atomic(&dir.join(BEST), format!("{json}\n").as_bytes())?;
    if r.reason == mrtune::ga::TerminationReason::Cancelled {
        // a signal: best.json and a short summary now; the baselines, the sensitivity and
        // the report take seconds, so `mrtune report DIR` (or the resumed run) writes them
        let mut summary =
            super::report::summary_markdown(&best, &base, r, dir, problem.genes(), None);
        summary.push_str(&format!(
            "\nInterrupted: the baselines, the sensitivity and report.html were not computed; `mrtune report {}` writes them, and `mrtune tune --resume {}` goes on.\n",
            dir.display(),
            dir.display()
        ));
        write_atomic(&dir.join(SUMMARY), summary.as_bytes())?;
        return Ok(());
    }
    // the tuned controller against every baseline on the same objective, and its sensitivity
    let (tuned, (baselines, _, _), sens) = {
        let _p = super::util::phase("scoring the baselines and the sensitivity");
        pool.install(|| {
            let tuned = problem.score(&r.best.genes);
            let rows = super::study::baselines(&problem.evaluator, &run.rig);
            let sens = mrtune::objective::sensitivity::sensitivity(problem, &r.best.genes);
            (tuned, rows, sens)
        })
    };
    let car = {
        let _p = super::util::phase(
            "checking the tuned controller at dt/2, on a dense sweep, a run-down, plant variants and sensor offsets",
        );
        pool.install(|| super::car::compute(run, problem, &r.best.genes))
    };
    let car_json = serde_json::to_string_pretty(&car).map_err(io)?;
    write_atomic(
        &dir.join(super::car::ROBUSTNESS),
        format!("{car_json}\n").as_bytes(),
    )?;
    let mut summary = super::report::summary_markdown(
        &best,
        &base,
        r,
        dir,
        problem.genes(),
        Some((&baselines, &tuned)),
    );
    summary.push_str(&super::car::markdown(&car));
    // a multi-objective run: the front, its files, and the baselines in its objective space
    let pareto = if run.objective.pareto.is_some() && !front.is_empty() {
        let (set, consts) = pool.install(|| {
            (
                mrtune::objective::run::ParetoSet::new(run, problem, front, r),
                super::pareto::constant_currents(&problem.evaluator, &run.rig),
            )
        });
        super::pareto::write(dir, &set)?;
        let mut marks = baselines.clone();
        marks.extend(consts);
        summary.push_str(&super::pareto::summary(&set, &marks));
        Some((set, marks))
    } else {
        None
    };
    write_atomic(&dir.join(SUMMARY), summary.as_bytes())?;
    let _ = writeln!(std::io::stdout(), "{summary}");
    let sens_json = serde_json::to_string_pretty(&sens).map_err(io)?;
    write_atomic(
        &dir.join("sensitivity.json"),
        format!("{sens_json}\n").as_bytes(),
    )?;
    if plots {
        let formats = run.output.formats.extensions();
        let _p = super::util::phase("drawing the plots");
        pool.install(|| {
            super::plots::run_plots(dir, problem, &best, &r.best.genes, history, &formats)
        })
        .map_err(|e| io(e.context("rendering plots")))?;
        if let Some((set, marks)) = &pareto {
            for ext in &formats {
                let path = dir.join(format!("pareto.{ext}"));
                super::pareto::plot(&path, set, marks)
                    .map_err(|e| io(e.context(format!("rendering {}", path.display()))))?;
            }
        }
        let w = &run.objective.weights;
        if w.transmitted_rms > 0.0 || w.transmitted_peak > 0.0 {
            // an isolation objective: the transmissibility picture of the tuned controller
            let tuned = (
                format!("tuned {}", best.controller.name()),
                best.controller_config.clone(),
                best.force_tracking,
            );
            pool.install(|| super::sweep::for_run(dir, &run.rig, tuned))
                .map_err(|e| io(e.context("rendering the sweep")))?;
        }
    }
    let page = super::html_report::render(&super::html_report::ReportInput {
        dir,
        best: &best,
        base_cost: base.objective.cost,
        genes: problem.genes(),
        tuned: &tuned,
        baselines: &baselines,
        sensitivity: Some(&sens),
        car: Some(&car),
    })
    .map_err(|e| io(e.context("rendering report.html")))?;
    write_atomic(&dir.join(super::html_report::REPORT), page.as_bytes())?;
    Ok(())
}

/// The `best.json` of an external-objective run for one genome and its evaluation.
fn external_gain_set(
    ext: &ResolvedExternal,
    genes: &mrtune::ga::GeneSet,
    genome: &[f64],
    e: &mrtune::ga::Evaluation,
    r: &GaResult,
) -> serde_json::Value {
    let params: Vec<serde_json::Value> = genes
        .genes
        .iter()
        .zip(genome)
        .map(|(g, v)| serde_json::json!({"name": g.name, "value": v, "tuned": g.is_free()}))
        .collect();
    let mut v = serde_json::json!({
        "format": 1, "kind": "external", "mrtune_version": env!("CARGO_PKG_VERSION"),
        "command": ext.external.command, "parameters": params, "cost": e.cost,
        "violation": e.violation, "feasible": e.is_feasible(), "failure": e.failure,
        "metrics": e.report, "seed": r.seed, "generations": r.generations,
        "evaluations": r.evaluations, "termination": r.reason.to_string(), "config_hash": ext.hash(),
        "external": ext.external, "genes": genes,
    });
    if !e.objectives.is_empty() {
        v["objectives"] = serde_json::json!(e.objectives);
    }
    v
}

/// best.json, summary.md (and a front's pareto.json / pareto.csv) of an external-objective
/// run.
#[allow(clippy::too_many_arguments)]
fn finish_external(
    dir: &Path,
    ext: &ResolvedExternal,
    genes: &mrtune::ga::GeneSet,
    r: &GaResult,
    plots: bool,
    history: &[GenerationStats],
    front: &[mrtune::ga::Individual],
) -> Result<(), Failure> {
    let e = &r.best.eval;
    let best = external_gain_set(ext, genes, &r.best.genes, e, r);
    write_atomic(
        &dir.join(BEST),
        format!("{}\n", serde_json::to_string_pretty(&best).map_err(io)?).as_bytes(),
    )?;
    let pareto = match (&ext.external.pareto, front.is_empty()) {
        (Some(p), false) => {
            let set = super::pareto::external_set(p, front, |i| {
                external_gain_set(ext, genes, &i.genes, &i.eval, r)
            });
            super::pareto::write_external(dir, &set)?;
            Some(set)
        }
        _ => None,
    };
    let mut s = format!(
        "# mrtune run with an external objective\n\n- command `{}`\n- seed {}, {} generations, {} evaluations ({} cache hits), stopped: {}\n- best cost {} (violation {}, {})\n\n| parameter | value |\n|---|---:|\n",
        ext.external.command.join(" "),
        r.seed,
        r.generations,
        r.evaluations,
        r.cache_hits,
        r.reason,
        super::util::num(e.cost, 9),
        e.violation,
        if e.is_feasible() { "feasible" } else { "infeasible" }
    );
    for (g, v) in genes.genes.iter().zip(&r.best.genes) {
        s.push_str(&format!("| {} | {:.9} |\n", g.name, v));
    }
    if let Some(set) = &pareto {
        s.push_str(&format!(
            "\n## Pareto front ({} of {} members, hypervolume {:.6} against reference {:?})\n\n| # | {} | cost |\n|---|{}---|\n",
            set.members.len(),
            set.front_size,
            set.hypervolume,
            set.reference,
            set.terms.join(" | "),
            "---|".repeat(set.terms.len())
        ));
        for (k, m) in set.members.iter().enumerate() {
            let vals: Vec<String> = m["objectives"]
                .as_array()
                .into_iter()
                .flatten()
                .map(|x| format!("{:.6}", x.as_f64().unwrap_or(f64::NAN)))
                .collect();
            let mark = if k == set.knee { " (knee)" } else { "" };
            s.push_str(&format!(
                "| {k}{mark} | {} | {:.6} |\n",
                vals.join(" | "),
                m["cost"].as_f64().unwrap_or(f64::NAN)
            ));
        }
    }
    write_atomic(&dir.join(SUMMARY), s.as_bytes())?;
    let _ = writeln!(std::io::stdout(), "{s}");
    if plots {
        super::plots::convergence(&dir.join("convergence.png"), history)
            .map_err(|e| io(e.context("rendering plots")))?;
    }
    Ok(())
}

/// `mrtune report DIR`: rewrites `report.html` (and `sensitivity.json`) of a finished run from
/// its files: `config.resolved.toml` rebuilds the problem, `best.json` holds the genes, and the
/// SVG plots already in the folder are inlined. Refused while the run is live.
pub fn report_cmd(a: ReportArgs) -> CliResult {
    let dir = &a.dir;
    if !dir.is_dir() {
        return Err(input(anyhow!("{}: no such results folder", dir.display())));
    }
    if !dir.join(RESOLVED).exists() {
        return Err(input(anyhow!(
            "{} is not a results folder (no {RESOLVED})",
            dir.display()
        )));
    }
    let _lock = super::folder::FolderLock::acquire(dir)?;
    let resolved = read_resolved(&dir.join(RESOLVED))?;
    let Resolved::Model(run) = resolved else {
        return Err(input(anyhow!(
            "{}: a run with an external objective has no simulated baselines to report against",
            dir.display()
        )));
    };
    let best = super::verify::load(&dir.join(BEST))?;
    let problem = run
        .problem()
        .context("cannot set up the objective")
        .map_err(input)?;
    let genome = problem
        .codec
        .encode(&best.controller_config, &best.force_tracking);
    let threads = check_threads(a.threads)?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(io)?;
    let (tuned, (baselines, _, _), sens, car) = pool.install(|| {
        (
            problem.score(&genome),
            super::study::baselines(&problem.evaluator, &run.rig),
            mrtune::objective::sensitivity::sensitivity(&problem, &genome),
            super::car::compute(&run, &problem, &genome),
        )
    });
    let car_json = serde_json::to_string_pretty(&car).map_err(io)?;
    write_atomic(
        &dir.join(super::car::ROBUSTNESS),
        format!("{car_json}\n").as_bytes(),
    )?;
    let base = problem.score(&problem.codec.base_genome());
    let page = super::html_report::render(&super::html_report::ReportInput {
        dir,
        best: &best,
        base_cost: base.cost,
        genes: problem.genes(),
        tuned: &tuned,
        baselines: &baselines,
        sensitivity: Some(&sens),
        car: Some(&car),
    })
    .map_err(|e| io(e.context("rendering report.html")))?;
    let sens_json = serde_json::to_string_pretty(&sens).map_err(io)?;
    write_atomic(
        &dir.join("sensitivity.json"),
        format!("{sens_json}\n").as_bytes(),
    )?;
    write_atomic(&dir.join(super::html_report::REPORT), page.as_bytes())?;
    println!("wrote {}", dir.join(super::html_report::REPORT).display());
    Ok(ExitCode::SUCCESS)
}

#[derive(clap::Args, Debug)]
pub struct ReportArgs {
    /// A finished run's results folder.
    dir: PathBuf,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
}
