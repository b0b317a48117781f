//! `mrtune tune`: an overnight GA tuning run with progress, checkpoints, resume, signals, and a
//! results folder (config, history, evaluations, checkpoint, best gain set, summary, plots).

use std::fs;
use std::io::{BufWriter, IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{anyhow, Context};
use indicatif::{ProgressBar, ProgressStyle};

use finish::{finish, finish_external};
#[cfg(feature = "mpi")]
pub use job::parse_resolved;
pub(super) use job::read_resolved;
use job::{mismatch_reason, new_engine};
pub use job::{resolve, Job, Resolved};
use observer::{truncate_evaluations, RunObserver};

use super::cluster::Cluster;
use super::folder::{
    self, link_latest, write_run_info, FolderLock, CACHE_LOG, CHECKPOINT, EVALUATIONS, RESOLVED,
};
use super::util::write_atomic;
use super::{input, io, CliResult, Failure};
use mrtune::ga::{checkpoint, Engine, GaResult, Problem};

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

mod finish;
mod job;
mod observer;

fn parse_budget(s: &str) -> Result<f64, Failure> {
    let d = humantime::parse_duration(s)
        .map_err(|e| input(anyhow!("--max-time {s:?}: {e} (examples: 90s, 20min, 8h)")))?;
    if d.is_zero() {
        return Err(input(anyhow!("--max-time {s:?}: must be longer than zero")));
    }
    Ok(d.as_secs_f64())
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

fn utc_stamp() -> String {
    let t = humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string();
    t.replace(['-', ':'], "")
        .replace('T', "-")
        .trim_end_matches('Z')
        .to_string()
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

/// A run's folder, opened for this process: its job, its engine, its lock, and whether this
/// run created the folder.
struct Opened {
    job: Job,
    dir: PathBuf,
    engine: Engine,
    /// The checkpoint's cache log as far as the engine holds it.
    log: checkpoint::CacheLog,
    _lock: FolderLock,
    created: bool,
}

/// `--resume DIR`: the job from `config.resolved.toml`, the engine from the checkpoint (or
/// from generation 0 when the run was killed before its first one).
fn reopen(
    dir: &Path,
    max_time: Option<f64>,
    threads: usize,
    cancel: &Arc<AtomicBool>,
) -> Result<Opened, Failure> {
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
    let job = resolved.into_job(threads, Arc::clone(cancel))?;
    let cp = dir.join(CHECKPOINT);
    let (engine, log) = if cp.exists() {
        let bytes = fs::read(&cp)
            .with_context(|| format!("cannot read {}", cp.display()))
            .map_err(input)?;
        let lp = dir.join(CACHE_LOG);
        let log_bytes = match fs::read(&lp) {
            Ok(b) => Some(b),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
            Err(e) => {
                return Err(input(
                    anyhow::Error::new(e).context(format!("cannot read {}", lp.display())),
                ))
            }
        };
        let (mut engine, log) =
            match checkpoint::resume(&bytes, log_bytes.as_deref(), &job.fingerprint()) {
                Ok(e) => e,
                Err(checkpoint::CheckpointError::ProblemMismatch) => {
                    return Err(input(anyhow!(
                        "cannot resume from {}: {}",
                        cp.display(),
                        mismatch_reason(&bytes, &job)
                    )))
                }
                Err(e) => {
                    use checkpoint::CheckpointError::{LogCorrupt, LogMissing, LogTruncated};
                    let what = match e {
                        LogMissing | LogTruncated { .. } | LogCorrupt(_) => {
                            format!("{} with {}", cp.display(), lp.display())
                        }
                        _ => cp.display().to_string(),
                    };
                    return Err(input(
                        anyhow::Error::new(e).context(format!("cannot resume from {what}")),
                    ));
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
        (engine, log)
    } else {
        // killed before its first checkpoint: config.resolved.toml is all it takes to start
        // again from generation 0, which is exactly where the run began
        say!(
            "note: {} has no checkpoint yet; starting the run again from generation 0",
            dir.display()
        );
        (new_engine(&job, &rp)?, checkpoint::CacheLog::default())
    };
    Ok(Opened {
        job,
        dir: dir.to_path_buf(),
        engine,
        log,
        _lock: lock,
        created: false,
    })
}

/// A new run from `CONFIG`: resolved, validated and written into its (new, empty, or
/// `--force`-cleared) folder.
fn open_new(
    a: &Args,
    max_time: Option<f64>,
    threads: usize,
    cancel: &Arc<AtomicBool>,
) -> Result<Opened, Failure> {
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
        .into_job(threads, Arc::clone(cancel))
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
                "is not empty; refusing to overwrite a previous run (pass --force, or --resume it)"
                    .into()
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
    Ok(Opened {
        job,
        dir,
        engine,
        log: checkpoint::CacheLog::default(),
        _lock: lock,
        created,
    })
}

/// SIGINT and SIGTERM set `cancel` (a second one while saving ends the process at once);
/// the returned flag tells SIGTERM (exit 143) from SIGINT (130).
fn install_signals(cancel: &Arc<AtomicBool>) -> Result<Arc<AtomicBool>, Failure> {
    let term = Arc::new(AtomicBool::new(false));
    for (sig, code) in [
        (signal_hook::consts::SIGINT, 130),
        (signal_hook::consts::SIGTERM, 143),
    ] {
        // a second signal while saving ends the process at once
        signal_hook::flag::register_conditional_shutdown(sig, code, Arc::clone(cancel))
            .map_err(io)?;
        signal_hook::flag::register(sig, Arc::clone(cancel)).map_err(io)?;
    }
    signal_hook::flag::register(signal_hook::consts::SIGTERM, Arc::clone(&term)).map_err(io)?;
    Ok(term)
}

/// The progress bar on a terminal, counted in generations, or in evaluations when only an
/// evaluation budget is set.
fn progress_bar(job: &Job, engine: &Engine) -> Option<ProgressBar> {
    let tty = std::io::stderr().is_terminal();
    tty.then(|| {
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
    })
}

/// The observer that writes the results folder as the run goes.
fn observer<'a>(
    dir: &'a Path,
    job: &Job,
    bar: Option<ProgressBar>,
    evals: fs::File,
    log: checkpoint::CacheLog,
) -> RunObserver<'a> {
    let problem = job.problem();
    RunObserver {
        dir,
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
        log,
        history: Default::default(),
        error: None,
    }
}

/// A run that found nothing feasible is not a result: say why, by count (exit 2).
fn report_infeasible(engine: &Engine, result: &GaResult, dir: &Path) -> CliResult {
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
    Ok(ExitCode::from(2))
}

/// Runs the engine on this process's pool, or with the cluster's ranks evaluating each
/// generation (after they have set the job up from its resolved config).
fn drive(
    engine: &mut Engine,
    job: &Job,
    obs: &mut RunObserver,
    pool: &rayon::ThreadPool,
    cluster: Option<&dyn Cluster>,
    cancel: &AtomicBool,
    user_threads: Option<usize>,
) -> Result<GaResult, Failure> {
    let problem = job.problem();
    let spread = match cluster {
        Some(c) => {
            c.start(&job.to_toml(), user_threads)?;
            say!(
                "mpi: {} rank(s) evaluate each generation ({} thread(s) on rank 0)",
                c.ranks(),
                pool.current_num_threads()
            );
            Some(c.spread(problem))
        }
        None => None,
    };
    let run_problem: &dyn Problem = spread.as_deref().unwrap_or(problem);
    let wall = Instant::now();
    let generation0 = engine.state.generation;
    let result = pool.install(|| engine.run(run_problem, obs, Some(cancel)));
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
    Ok(result)
}

/// The gain set, summary, plots and report of a run with at least one evaluated generation.
fn write_results(
    job: &Job,
    dir: &Path,
    engine: &Engine,
    result: &GaResult,
    plots: bool,
    pool: &rayon::ThreadPool,
) -> Result<(), Failure> {
    match job {
        Job::Model { run, problem } => finish(
            dir,
            run,
            problem,
            result,
            plots,
            pool,
            &engine.state.history,
            &engine.pareto_front(),
        ),
        Job::External { ext, problem } => finish_external(
            dir,
            ext,
            problem.genes(),
            result,
            plots,
            &engine.state.history,
            &engine.pareto_front(),
        ),
    }
}

/// The exit code of an interrupted run: 143 after SIGTERM, 130 after SIGINT.
fn interrupted_code(term: &AtomicBool) -> ExitCode {
    ExitCode::from(if term.load(Ordering::SeqCst) {
        143
    } else {
        130
    })
}

/// `evaluations.jsonl`, opened for appending; a resumed run first cuts it back to where the
/// checkpoint stands.
fn open_evaluations(dir: &Path, engine: &Engine, resuming: bool) -> Result<fs::File, Failure> {
    let last = engine.state.history.last().map(|h| h.generation);
    if resuming {
        truncate_evaluations(&dir.join(EVALUATIONS), last)?;
    }
    fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(dir.join(EVALUATIONS))
        .with_context(|| format!("cannot open {}", dir.join(EVALUATIONS).display()))
        .map_err(io)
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
    let Opened {
        job,
        dir,
        mut engine,
        log,
        _lock,
        created,
    } = match &a.resume {
        Some(dir) => reopen(dir, max_time, threads, &cancel)?,
        None => open_new(&a, max_time, threads, &cancel)?,
    };
    let problem = job.problem();
    let ranks = cluster.map_or(1, |c| c.ranks());
    write_run_info(
        &dir,
        "running",
        None,
        engine.elapsed().as_secs_f64(),
        threads,
        ranks,
    );

    let evals = open_evaluations(&dir, &engine, resuming)?;
    let term = install_signals(&cancel)?;
    let bar = progress_bar(&job, &engine);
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
    let mut obs = observer(&dir, &job, bar, evals, log);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| input(anyhow!("--threads: {e}")))?;
    let result = match drive(
        &mut engine,
        &job,
        &mut obs,
        &pool,
        cluster,
        &cancel,
        a.threads,
    ) {
        Ok(r) => r,
        Err(e) => {
            // a rank could not set the run up: nothing ran, so no folder is left behind
            drop(obs);
            abandon_new_folder(&dir, created);
            return Err(e);
        }
    };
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
    let status = if interrupted {
        "interrupted"
    } else {
        "finished"
    };
    let why = result.reason.to_string();
    write_run_info(
        &dir,
        status,
        Some(&why),
        engine.elapsed().as_secs_f64(),
        threads,
        ranks,
    );
    let plots = !interrupted && job.output().plots;
    if engine.best().is_none() {
        // stopped before one generation was complete: there is no result to report yet
        say!(
            "interrupted before generation 0 was evaluated: checkpoint saved; continue with `mrtune tune --resume {}`",
            dir.display()
        );
        return Ok(interrupted_code(&term));
    }
    write_results(&job, &dir, &engine, &result, plots, &pool)?;
    if !interrupted && !result.best.eval.is_feasible() {
        return report_infeasible(&engine, &result, &dir);
    }
    if interrupted {
        let code = interrupted_code(&term);
        say!(
            "interrupted: checkpoint saved; continue with `mrtune tune --resume {}`",
            dir.display()
        );
        return Ok(code);
    }
    Ok(ExitCode::SUCCESS)
}
