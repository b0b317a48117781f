//! The end-of-run checks that a tuned controller holds up where a car takes it: the step-size
//! check, the robustness table and the probes past the bounds its genes ended on. `tune`
//! and `report` compute them into `robustness.json`; `summary.md` and `report.html` show them.

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

use mrtune::objective::convergence::{dt_check, DtCheckReport};
use mrtune::objective::robustness::{robustness, RobustnessReport};
use mrtune::objective::run::ResolvedRun;
use mrtune::objective::sensitivity::{bound_probes, BoundProbe};
use mrtune::objective::TuningProblem;

use super::util::num;

/// The file the checks are written to.
pub const ROBUSTNESS: &str = "robustness.json";

/// Everything the checks found, as `robustness.json` holds it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CarChecks {
    /// `None` when the objective could not be set up at dt/2 (the reason in `errors`).
    pub dt_check: Option<DtCheckReport>,
    pub robustness: Option<RobustnessReport>,
    pub bound_probes: Vec<BoundProbe>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub errors: Vec<String>,
}

/// Runs the checks on a tuned genome (on the caller's thread pool): the step-size check and
/// the bound probes always, the robustness table when the objective has a `[robustness]`
/// table (`mrtune study --robustness` scores it for any gain set).
pub fn compute(run: &ResolvedRun, problem: &TuningProblem, genome: &[f64]) -> CarChecks {
    let (c, ft) = problem.codec.decode(genome);
    let mut errors = Vec::new();
    let dt = dt_check(&run.rig, &run.objective, &c, &ft, None)
        .map_err(|e| errors.push(format!("dt check: {e}")))
        .ok();
    // the table takes a few hundred runs, so it is the objective's choice (`[robustness]`)
    let rob = run.objective.robustness.and_then(|cfg| {
        robustness(&run.rig, &run.objective, &c, &ft, &cfg)
            .map_err(|e| errors.push(format!("robustness: {e}")))
            .ok()
    });
    CarChecks {
        dt_check: dt,
        robustness: rob,
        bound_probes: bound_probes(problem, genome),
        errors,
    }
}

/// The relative fall of J past a bound below which the bound counts as an optimum.
pub const PROBE_REL: f64 = 1e-4;

/// The summary's sections.
pub fn markdown(c: &CarChecks) -> String {
    let mut s = String::new();
    if let Some(d) = &c.dt_check {
        let _ = writeln!(
            s,
            "\n## Converged in the time step\n\nAt dt = {} s and dt/2: J {} and {}, a relative change of {:.2e} ({} the tolerance {:.1e}). The scenario that moves most is {} ({:.2e}); the metric, {} ({:.2e}).",
            d.dt_s,
            num(d.cost, 6),
            num(d.cost_half_dt, 6),
            d.cost_rel_change,
            if d.passed { "within" } else { "**beyond**" },
            d.tolerance,
            d.worst_scenario,
            d.worst_scenario_rel_change,
            d.worst_metric,
            d.worst_metric_rel_change
        );
        if !d.passed {
            s.push_str("\n**This result is not converged in the time step**: halve `simulation.dt_s` in the objective, or give the integrator a leak, and tune again.\n");
        }
    }
    if let Some(r) = &c.robustness {
        s.push_str("\n## Robustness against the best constant current\n\nEach case is scored for the tuned controller and for constant currents from 0 A to I_max; the comparison is with the best constant *of that case* (per speed for the sweep and the run-down). A positive change is a loss.\n\n| case | worst at | tuned | best constant | at [A] | tuned vs constant |\n|---|---|---:|---:|---:|---:|\n");
        for row in &r.rows {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {:.3} | {:+.1} % |",
                row.case,
                row.worst_at,
                num(row.tuned, 4),
                num(row.best_constant, 4),
                row.best_constant_a,
                100.0 * row.rel
            );
        }
        if let Some(w) = r.worst() {
            let _ = writeln!(
                s,
                "\nWorst case: {} at {}, {:+.1} % against {:.3} A.",
                w.case,
                w.worst_at,
                100.0 * w.rel,
                w.best_constant_a
            );
        }
    }
    if !c.bound_probes.is_empty() {
        s.push_str("\n## Genes on a bound: does J improve past it?\n\n| gene | bound | value | J | J past the bound (10 %, 50 % of the range) | verdict |\n|---|---|---:|---:|---|---|\n");
        for p in &c.bound_probes {
            let past: Vec<String> = p
                .past
                .iter()
                .map(|(x, j)| {
                    if j.is_nan() {
                        format!("{} → invalid", num(*x, 4))
                    } else {
                        format!("{} → {}", num(*x, 4), num(*j, 6))
                    }
                })
                .collect();
            let verdict = if p.improves(PROBE_REL) {
                "**J still improves: the bound, not the controller, sets this value**".to_string()
            } else if let Some(n) = &p.note {
                n.clone()
            } else {
                "J does not improve past it".into()
            };
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} |",
                p.gene,
                p.bound,
                num(p.value, 6),
                num(p.cost, 6),
                past.join("; "),
                verdict
            );
        }
    }
    for e in &c.errors {
        let _ = writeln!(s, "\nnote: {e}");
    }
    s
}

/// The report's section (HTML).
pub fn html(c: &CarChecks) -> String {
    let esc = super::html_report::esc;
    let mut h = String::from("<section id=\"car\">\n<h2>Where a car takes it</h2>\n");
    if let Some(d) = &c.dt_check {
        let _ = writeln!(
            h,
            "<h3>Converged in the time step</h3>\n<p{}>J at dt = {} s: {}; at dt/2: {}; relative change {:.2e} ({} the tolerance {:.1e}). Most-moved scenario {} ({:.2e}), metric {} ({:.2e}).</p>",
            if d.passed { "" } else { " class=\"warn\"" },
            d.dt_s,
            num(d.cost, 6),
            num(d.cost_half_dt, 6),
            d.cost_rel_change,
            if d.passed { "within" } else { "beyond" },
            d.tolerance,
            esc(&d.worst_scenario),
            d.worst_scenario_rel_change,
            esc(&d.worst_metric),
            d.worst_metric_rel_change
        );
    }
    if let Some(r) = &c.robustness {
        h.push_str("<h3>Robustness against the best constant current</h3>\n<div style=\"overflow-x:auto\"><table>\n<tr><th>case</th><th>worst at</th><th>tuned</th><th>best constant</th><th>at [A]</th><th>tuned vs constant</th></tr>\n");
        for row in &r.rows {
            let _ = writeln!(
                h,
                "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{:.3}</td><td{}>{:+.1} %</td></tr>",
                esc(&row.case),
                esc(&row.worst_at),
                num(row.tuned, 4),
                num(row.best_constant, 4),
                row.best_constant_a,
                if row.rel > 0.0 { " class=\"warn\"" } else { "" },
                100.0 * row.rel
            );
        }
        h.push_str("</table></div>\n");
    }
    if !c.bound_probes.is_empty() {
        h.push_str("<h3>Genes on a bound</h3>\n<ul>\n");
        for p in &c.bound_probes {
            let _ = writeln!(
                h,
                "<li{}><code>{}</code> on its {} bound ({}): {}</li>",
                if p.improves(PROBE_REL) {
                    " class=\"warn\""
                } else {
                    ""
                },
                esc(&p.gene),
                p.bound,
                num(p.value, 6),
                if p.improves(PROBE_REL) {
                    format!(
                        "J falls by {} past it: the bound sets this value",
                        num(p.improvement, 4)
                    )
                } else if let Some(n) = &p.note {
                    esc(n)
                } else {
                    "J does not improve past it".into()
                }
            );
        }
        h.push_str("</ul>\n");
    }
    h.push_str("</section>\n");
    h
}
