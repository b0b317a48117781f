//! Human-readable summaries: the morning table of a tuning run.

use std::path::Path;

use mrtune::ga::{GaResult, GeneSet};
use mrtune::objective::run::GainSet;
use mrtune::objective::Score;

fn pct(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.1}")
    } else {
        "–".into()
    }
}

/// `summary.md`: reductions against passive and against the untuned base gains.
pub fn summary_markdown(
    best: &GainSet,
    base: &GainSet,
    r: &GaResult,
    dir: &Path,
    genes: &GeneSet,
    comparison: Option<(&[(String, Score)], &Score)>,
) -> String {
    let mut s = String::new();
    run_lines(&mut s, best, base, r, dir);
    gains_table(&mut s, best, genes);
    reduction_tables(&mut s, best, base);
    if let Some((baselines, tuned)) = comparison {
        comparison_table(&mut s, best, baselines, tuned);
    }
    s
}

/// The run: algorithm, budget, J, the untuned base and how to reproduce it.
fn run_lines(s: &mut String, best: &GainSet, base: &GainSet, r: &GaResult, dir: &Path) {
    s.push_str(&format!(
        "# mrtune tuning summary: {} on `{}`\n\n",
        best.controller.label(),
        best.objective.name
    ));
    s.push_str(&format!(
        "- {} (algorithm `{}`), seed {}, {} generations, {} evaluations ({} cache hits), stopped: {}\n",
        match best.optimizer {
            mrtune::ga::Algorithm::Ga => "genetic algorithm",
            mrtune::ga::Algorithm::Cmaes(c) => match c.restarts {
                mrtune::ga::cmaes::RestartPolicy::Bipop => "CMA-ES with BIPOP restarts",
                mrtune::ga::cmaes::RestartPolicy::Ipop => "CMA-ES with IPOP restarts",
                mrtune::ga::cmaes::RestartPolicy::None => "CMA-ES without restarts",
            },
            mrtune::ga::Algorithm::Shade(_) => "SHADE adaptive differential evolution",
            mrtune::ga::Algorithm::Nsga2(_) => "NSGA-II multi-objective evolutionary algorithm",
        },
        best.optimizer.name(),
        r.seed,
        r.generations,
        r.evaluations,
        r.cache_hits,
        best.termination
    ));
    if let Some(isl) = &island_line(best) {
        s.push_str(isl);
    }
    s.push_str(&format!(
        "- objective J = {} (fitness C_p − J = {}), violation {}, {}\n",
        super::util::num(best.objective.cost, 6),
        super::util::num(best.objective.fitness, 6),
        super::util::num(best.objective.violation, 6),
        if best.objective.feasible {
            "feasible"
        } else {
            "INFEASIBLE"
        }
    ));
    s.push_str(&format!(
        "- untuned base gains: J = {:.6}\n- config hash {}\n- mrtune {}; reproduce with `mrtune verify {}`\n\n",
        base.objective.cost,
        best.config_hash,
        best.mrtune_version,
        dir.join("best.json").display()
    ));
}

/// The tuned gains, with every gene that ended on a bound named.
fn gains_table(s: &mut String, best: &GainSet, genes: &GeneSet) {
    s.push_str(
        "## Tuned gains\n\n| parameter | value | unit | tuned | range | on a bound |\n|---|---:|---|---|---|---|\n",
    );
    let mut on_bound = Vec::new();
    for p in &best.parameters {
        let (range, flag) = super::html_report::gene_range(genes, p);
        if !flag.is_empty() {
            on_bound.push(format!("`{}` ({flag})", p.name));
        }
        s.push_str(&format!(
            "| {} | {:.6} | {} | {} | {range} | {} |\n",
            p.name,
            p.value,
            p.unit,
            if p.tuned { "yes" } else { "frozen" },
            if flag.is_empty() { "" } else { flag },
        ));
    }
    if !on_bound.is_empty() {
        s.push_str(&format!(
            "\n**{} tuned gene(s) on a bound of the search range:** {}. The best controller may \
             lie outside the range; widen it under `[genome]` if the bound is only an assumption \
             (the probes at the end of this summary say whether J improves past it).\n",
            on_bound.len(),
            on_bound.join(", ")
        ));
    }
}

/// Reductions against the passive mount, tuned against untuned, and the passive reference.
fn reduction_tables(s: &mut String, best: &GainSet, base: &GainSet) {
    s.push_str("\n## Reductions against the passive mount (%)\n\n");
    s.push_str(
        "| scenario | gains | RMS z̈ | RMS θ̈ | RMS φ̈ | peak z̈ | peak θ̈ | peak φ̈ | RMS F_T | mean I [A] |\n",
    );
    s.push_str("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|\n");
    for (t, u) in best.scenarios.iter().zip(&base.scenarios) {
        for (name, x) in [("untuned", u), ("tuned", t)] {
            let a = x.rms_reduction_pct.to_array();
            let p = x.peak_reduction_pct.to_array();
            s.push_str(&format!(
                "| {} | {name} | {} | {} | {} | {} | {} | {} | {} | {:.3} |\n",
                t.label,
                pct(a[0]),
                pct(a[1]),
                pct(a[2]),
                pct(p[0]),
                pct(p[1]),
                pct(p[2]),
                pct(x.transmitted_force_rms_reduction_pct),
                x.mean_current_a
            ));
        }
    }
    s.push_str("\n## Tuned against untuned (% further reduction of RMS / peak)\n\n");
    s.push_str("| scenario | RMS z̈ | RMS θ̈ | RMS φ̈ | peak z̈ | peak θ̈ | peak φ̈ |\n|---|---:|---:|---:|---:|---:|---:|\n");
    for (t, u) in best.scenarios.iter().zip(&base.scenarios) {
        let f = |a: [f64; 3], b: [f64; 3], d: usize| pct(100.0 * (b[d] - a[d]) / b[d]);
        let (tr, ur) = (t.rms.to_array(), u.rms.to_array());
        let (tp, up) = (t.peak.to_array(), u.peak.to_array());
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} |\n",
            t.label,
            f(tr, ur, 0),
            f(tr, ur, 1),
            f(tr, ur, 2),
            f(tp, up, 0),
            f(tp, up, 1),
            f(tp, up, 2)
        ));
    }
    s.push_str("\n## Passive reference (RMS, m/s² and rad/s²; transmitted force F_T in N)\n\n| scenario | z̈ | θ̈ | φ̈ | F_T | tuned F_T |\n|---|---:|---:|---:|---:|---:|\n");
    for t in &best.scenarios {
        let p = t.passive_rms.to_array();
        s.push_str(&format!(
            "| {} | {:.4} | {:.4} | {:.4} | {:.2} | {:.2} |\n",
            t.label, p[0], p[1], p[2], t.passive_transmitted_force_rms_n, t.transmitted_force_rms_n
        ));
    }
    s.push_str(
        "\nRMS F_T is the force the mounts pass to the base (spec §4.6), as % reduction against the passive mount; negative means more force reaches the chassis.\n",
    );
}

/// Every baseline's J beside the tuned controller's, and which of them beat it.
fn comparison_table(s: &mut String, best: &GainSet, baselines: &[(String, Score)], tuned: &Score) {
    s.push_str(
        "\n## Against every baseline on the same objective\n\n| controller | J |\n|---|---:|\n",
    );
    let mut rows: Vec<(String, f64)> = baselines.iter().map(|(n, x)| (n.clone(), x.cost)).collect();
    rows.push((format!("**tuned {}**", best.controller.label()), tuned.cost));
    rows.sort_by(|a, b| a.1.total_cmp(&b.1));
    for (n, j) in &rows {
        s.push_str(&format!("| {n} | {j:.4} |\n"));
    }
    let beaten = super::html_report::beaten_by(tuned.cost, baselines);
    if beaten.is_empty() {
        s.push_str("\nThe tuned controller beats every baseline on this objective.\n");
    } else {
        s.push_str(&format!(
            "\n**{} baseline(s) beat the tuned controller on this objective:** {}. The objective may reward something other than what the controller is meant to do (docs/guide.md, \"The study\").\n",
            beaten.len(),
            beaten
                .iter()
                .map(|(n, x)| format!("{n} (J {:.4})", x.cost))
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    s.push_str(
        "\nSee `report.html` for the metrics, the sensitivity of each gene and every plot.\n",
    );
}

/// The island-model line of the summary, when the run had islands.
fn island_line(best: &GainSet) -> Option<String> {
    best.best_island
        .map(|k| format!("- island model: the best was found by island {k}\n"))
}
