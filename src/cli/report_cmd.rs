//! `mrtune report DIR`: the report of a finished run, written again from its folder.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{anyhow, Context};

use super::folder::{FolderLock, BEST, RESOLVED};
use super::util::write_atomic;
use super::{input, io, CliResult};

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
    let _lock = FolderLock::acquire(dir)?;
    let resolved = super::tune::read_resolved(&dir.join(RESOLVED))?;
    let super::tune::Resolved::Model(run) = resolved else {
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
    let threads = super::tune::check_threads(a.threads)?;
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
        genes: mrtune::ga::Problem::genes(&problem),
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
