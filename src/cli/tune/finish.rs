//! The end of a run: `best.json`, `summary.md`, the plots and the report for the simulated
//! objective, and the gain set and summary of an external one.

use std::io::Write;
use std::path::Path;

use crate::cli::folder::*;
use crate::cli::util::write_atomic;
use crate::cli::{io, Failure};
use mrtune::ga::{GaResult, GenerationStats, Problem};
use mrtune::objective::run::{GainSet, ResolvedExternal, ResolvedRun};
use mrtune::objective::TuningProblem;

/// Writes best.json, summary.md and the plots, and prints the summary table.
#[allow(clippy::too_many_arguments)]
pub(crate) fn finish(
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
            crate::cli::report::summary_markdown(&best, &base, r, dir, problem.genes(), None);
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
        let _p = crate::cli::util::phase("scoring the baselines and the sensitivity");
        pool.install(|| {
            let tuned = problem.score(&r.best.genes);
            let rows = crate::cli::study::baselines(&problem.evaluator, &run.rig);
            let sens = mrtune::objective::sensitivity::sensitivity(problem, &r.best.genes);
            (tuned, rows, sens)
        })
    };
    let car = {
        let _p = crate::cli::util::phase(
            "checking the tuned controller at dt/2, on a dense sweep, a run-down, plant variants and sensor offsets",
        );
        pool.install(|| crate::cli::car::compute(run, problem, &r.best.genes))
    };
    let car_json = serde_json::to_string_pretty(&car).map_err(io)?;
    write_atomic(
        &dir.join(crate::cli::car::ROBUSTNESS),
        format!("{car_json}\n").as_bytes(),
    )?;
    let mut summary = crate::cli::report::summary_markdown(
        &best,
        &base,
        r,
        dir,
        problem.genes(),
        Some((&baselines, &tuned)),
    );
    summary.push_str(&crate::cli::car::markdown(&car));
    // a multi-objective run: the front, its files, and the baselines in its objective space
    let pareto = if run.objective.pareto.is_some() && !front.is_empty() {
        let (set, consts) = pool.install(|| {
            (
                mrtune::objective::run::ParetoSet::new(run, problem, front, r),
                crate::cli::pareto::constant_currents(&problem.evaluator, &run.rig),
            )
        });
        crate::cli::pareto::write(dir, &set)?;
        let mut marks = baselines.clone();
        marks.extend(consts);
        summary.push_str(&crate::cli::pareto::summary(&set, &marks));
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
        let _p = crate::cli::util::phase("drawing the plots");
        pool.install(|| {
            crate::cli::plots::run_plots(dir, problem, &best, &r.best.genes, history, &formats)
        })
        .map_err(|e| io(e.context("rendering plots")))?;
        if let Some((set, marks)) = &pareto {
            for ext in &formats {
                let path = dir.join(format!("pareto.{ext}"));
                crate::cli::pareto::plot(&path, set, marks)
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
            pool.install(|| crate::cli::sweep::for_run(dir, &run.rig, tuned))
                .map_err(|e| io(e.context("rendering the sweep")))?;
        }
    }
    let page = crate::cli::html_report::render(&crate::cli::html_report::ReportInput {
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
    write_atomic(&dir.join(crate::cli::html_report::REPORT), page.as_bytes())?;
    Ok(())
}

/// The `best.json` of an external-objective run for one genome and its evaluation.
pub(crate) fn external_gain_set(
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
pub(crate) fn finish_external(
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
            let set = crate::cli::pareto::external_set(p, front, |i| {
                external_gain_set(ext, genes, &i.genes, &i.eval, r)
            });
            crate::cli::pareto::write_external(dir, &set)?;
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
        crate::cli::util::num(e.cost, 9),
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
        crate::cli::plots::convergence(&dir.join("convergence.png"), history)
            .map_err(|e| io(e.context("rendering plots")))?;
    }
    Ok(())
}
