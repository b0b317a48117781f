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

use super::util::{load_damper, load_rig, read_text, write_atomic};
use super::{input, io, CliResult, Failure};
use mrtune::config::RigConfig;
use mrtune::ga::{
    checkpoint, Control, Engine, GaResult, GenerationStats, Observer, Problem, Timing,
};
use mrtune::objective::run::{GainSet, ResolvedRun, RunConfig};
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
    #[arg(long)]
    max_time: Option<String>,
    /// Write into an existing non-empty results folder.
    #[arg(long)]
    force: bool,
}

/// File names inside a results folder.
pub const RESOLVED: &str = "config.resolved.toml";
pub const CHECKPOINT: &str = "checkpoint.bin";
pub const HISTORY: &str = "history.csv";
pub const EVALUATIONS: &str = "evaluations.jsonl";
pub const BEST: &str = "best.json";
pub const SUMMARY: &str = "summary.md";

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

/// Reads a run config and inlines every file it names.
fn resolve(path: &Path) -> Result<ResolvedRun, Failure> {
    let text = read_text(path)?;
    let rc = RunConfig::from_toml(&text)
        .with_context(|| format!("invalid run config {}", path.display()))
        .map_err(input)?;
    let dir = path.parent().unwrap_or(Path::new("."));
    let mut rig = match &rc.rig {
        Some(r) => load_rig(&relative(dir, r))?,
        None => RigConfig::default(),
    };
    if let Some(d) = &rc.damper {
        rig.damper = load_damper(&relative(dir, d))?;
    }
    let op = relative(dir, &rc.objective);
    let objective = ObjectiveConfig::from_toml(&read_text(&op)?)
        .with_context(|| format!("invalid objective {}", op.display()))
        .map_err(input)?;
    let base = rc.base.clone().unwrap_or_else(|| rig.controller.clone());
    Ok(ResolvedRun {
        mrtune_version: env!("CARGO_PKG_VERSION").into(),
        seed: rc.seed,
        controller: rc.controller,
        warm_start: rc.warm_start,
        genome: rc.genome,
        base,
        output: rc.output,
        ga: rc.ga,
        objective,
        rig,
    })
}

fn utc_stamp() -> String {
    let t = humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string();
    t.replace(['-', ':'], "")
        .replace('T', "-")
        .trim_end_matches('Z')
        .to_string()
}

fn history_csv(stats: &[GenerationStats]) -> String {
    let mut s = String::from(
        "generation,evaluations,cache_hits,best_cost,gen_best,mean,median,worst,feasible,diversity,reseeded\n",
    );
    for h in stats {
        s.push_str(&format!(
            "{},{},{},{:e},{:e},{:e},{:e},{:e},{},{:e},{}\n",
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
    bar: Option<ProgressBar>,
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
                let g = |k: &str| {
                    r.get(&format!("mean.rms_reduction_pct.{k}"))
                        .copied()
                        .unwrap_or(f64::NAN)
                };
                format!(
                    "RMS↓ {:.1}/{:.1}/{:.1} %",
                    g("bounce"),
                    g("pitch"),
                    g("roll")
                )
            })
            .unwrap_or_default();
        format!(
            "gen {} evals {} ({:.0}/s, cache {}) best J = {:.5}{} {red}",
            s.generation,
            s.evaluations,
            t.evals_per_s,
            s.cache_hits,
            s.best_cost,
            if best.is_some_and(|b| !b.eval.is_feasible()) {
                " (infeasible)"
            } else {
                ""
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
        if (g + 1) % self.every.max(1) == 0 {
            if let Err(e) = self.save(engine) {
                self.error = Some(e);
                return Control::Stop;
            }
        }
        let line = self.line(s, engine, t);
        match &self.bar {
            Some(b) => {
                b.set_position(g + 1);
                b.set_message(line);
            }
            None => {
                if self.last_log.elapsed() >= Duration::from_secs(2) || g == 0 {
                    eprintln!("[{:>8.1}s] {line}", t.elapsed.as_secs_f64());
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
            None => eprintln!("{msg}"),
        }
    }
}

pub fn run(a: Args) -> CliResult {
    let max_time = a.max_time.as_deref().map(parse_budget).transpose()?;
    let resuming = a.resume.is_some();
    let (run, dir, problem, mut engine) = if let Some(dir) = &a.resume {
        let rp = dir.join(RESOLVED);
        let mut run: ResolvedRun = mrtune::config::parse_toml(&read_text(&rp)?)
            .with_context(|| format!("invalid {}", rp.display()))
            .map_err(input)?;
        run.validate()
            .with_context(|| format!("invalid {}", rp.display()))
            .map_err(input)?;
        if max_time.is_some() {
            run.ga.termination.max_time_s = max_time;
        }
        let problem = run.problem().map_err(input)?;
        let cp = dir.join(CHECKPOINT);
        let bytes = fs::read(&cp)
            .with_context(|| format!("cannot read {}", cp.display()))
            .map_err(input)?;
        let mut engine = checkpoint::from_bytes(&bytes, &problem.fingerprint())
            .with_context(|| format!("cannot resume from {}", cp.display()))
            .map_err(input)?;
        engine.config.termination.max_time_s = run.ga.termination.max_time_s;
        (run, dir.clone(), problem, engine)
    } else {
        let path = a
            .config
            .as_ref()
            .expect("clap requires CONFIG without --resume");
        let mut run = resolve(path)?;
        if let Some(s) = a.seed {
            run.seed = s;
        }
        if max_time.is_some() {
            run.ga.termination.max_time_s = max_time;
        }
        run.validate()
            .with_context(|| format!("invalid run config {}", path.display()))
            .map_err(input)?;
        let dir = a.out.clone().unwrap_or_else(|| {
            let stem = path
                .file_stem()
                .map_or("run".into(), |s| s.to_string_lossy().into_owned());
            PathBuf::from("results").join(format!("{stem}-s{}-{}", run.seed, utc_stamp()))
        });
        if dir.exists() && fs::read_dir(&dir).map_or(true, |mut d| d.next().is_some()) && !a.force {
            return Err(input(anyhow!(
                "{} exists and is not empty; refusing to overwrite a previous run (pass --force, or --resume it)",
                dir.display()
            )));
        }
        let problem = run
            .problem()
            .with_context(|| format!("cannot set up the objective of {}", path.display()))
            .map_err(input)?;
        let seeds = if run.warm_start {
            vec![problem.codec.base_genome()]
        } else {
            vec![]
        };
        let engine = Engine::new(
            run.ga.clone(),
            problem.codec.genes.clone(),
            run.seed,
            &seeds,
        )
        .with_context(|| format!("invalid GA settings in {}", path.display()))
        .map_err(input)?;
        fs::create_dir_all(&dir)
            .with_context(|| format!("cannot create {}", dir.display()))
            .map_err(io)?;
        write_atomic(&dir.join(RESOLVED), run.to_toml().as_bytes())?;
        let _ = fs::remove_file(dir.join(EVALUATIONS));
        (run, dir, problem, engine)
    };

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

    let cancel = Arc::new(AtomicBool::new(false));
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
        let b = match run.ga.termination.max_generations {
            Some(n) => ProgressBar::new(n),
            None => ProgressBar::new_spinner(),
        };
        b.set_style(
            ProgressStyle::with_template(
                "{elapsed_precise} [{bar:28}] {pos}/{len} gen, ETA {eta}  {msg}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        b.set_position(engine.state.generation);
        b
    });
    eprintln!(
        "mrtune {}: tuning {:?} on {} scenario(s) ({}), seed {}, population {}, {} free gene(s); results in {}",
        env!("CARGO_PKG_VERSION"),
        run.controller,
        problem.evaluator.prepared.len(),
        problem.evaluator.labels().join(", "),
        run.seed,
        run.ga.population,
        problem.codec.genes.free().len(),
        dir.display()
    );
    let mut obs = RunObserver {
        dir: &dir,
        fingerprint: problem.fingerprint(),
        every: run.output.checkpoint_every,
        names: problem
            .codec
            .genes
            .genes
            .iter()
            .map(|g| g.name.clone())
            .collect(),
        bar,
        last_log: Instant::now(),
        evals: BufWriter::new(evals),
        error: None,
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(a.threads.unwrap_or(0))
        .build()
        .map_err(|e| input(anyhow!("--threads: {e}")))?;
    let result = pool.install(|| engine.run(&problem, &mut obs, Some(&cancel)));
    if let Some(b) = &obs.bar {
        b.finish_and_clear();
    }
    if let Some(e) = obs.error.take() {
        return Err(e);
    }
    obs.save(&engine)?;
    let interrupted = result.reason == mrtune::ga::TerminationReason::Cancelled;
    finish(
        &dir,
        &run,
        &problem,
        &result,
        !interrupted && run.output.plots,
        &pool,
        &engine.state.history,
    )?;
    if interrupted {
        let code = if term.load(Ordering::SeqCst) {
            143
        } else {
            130
        };
        eprintln!(
            "interrupted: checkpoint saved; continue with `mrtune tune --resume {}`",
            dir.display()
        );
        return Ok(ExitCode::from(code));
    }
    Ok(ExitCode::SUCCESS)
}

/// Writes best.json, summary.md and the plots, and prints the summary table.
fn finish(
    dir: &Path,
    run: &ResolvedRun,
    problem: &TuningProblem,
    r: &GaResult,
    plots: bool,
    pool: &rayon::ThreadPool,
    history: &[GenerationStats],
) -> Result<(), Failure> {
    let best = GainSet::from_result(run, problem, r);
    let base = GainSet::from_genome(run, problem, &problem.codec.base_genome(), r);
    let json = serde_json::to_string_pretty(&best).map_err(io)?;
    write_atomic(&dir.join(BEST), format!("{json}\n").as_bytes())?;
    let summary = super::report::summary_markdown(&best, &base, r, dir);
    write_atomic(&dir.join(SUMMARY), summary.as_bytes())?;
    println!("{summary}");
    if plots {
        pool.install(|| super::plots::run_plots(dir, problem, &best, &r.best.genes, history))
            .map_err(|e| io(e.context("rendering plots")))?;
    }
    Ok(())
}
