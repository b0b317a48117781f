//! `mrtune verify`: re-simulates gain sets with the rig and objective recorded in them and
//! compares every metric (CI regression of tuned gains).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{anyhow, Context};

use super::util::{read_text, result_kind, ResultKind};
use super::{input, CliResult, Failure};
use mrtune::objective::run::{compare, GainSet, GAIN_SET_FORMAT};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Gain sets (best.json files).
    #[arg(required = true)]
    gainsets: Vec<PathBuf>,
    /// Relative tolerance per metric.
    #[arg(long, default_value_t = 1e-9)]
    rtol: f64,
    /// Also re-simulate each gain set at half its objective's step and fail when J moves by
    /// more than the tolerance (the objective's `[dt_check] tolerance`, default 1e-3).
    #[arg(long)]
    dt_check: bool,
    /// The largest relative change of J allowed by `--dt-check` (overrides the objective's).
    #[arg(long, value_name = "REL")]
    dt_tolerance: Option<f64>,
}

/// What `check` is asked to do beside comparing.
#[derive(Debug, Clone, Copy)]
struct Checks {
    rtol: f64,
    dt: Option<Option<f64>>,
}

/// Reads and checks a gain set file.
pub fn load(path: &std::path::Path) -> Result<GainSet, Failure> {
    let text = read_text(path)?;
    let g = GainSet::from_json(&text)
        .with_context(|| format!("{} is not a valid gain set", path.display()))
        .map_err(input)?;
    if g.format != GAIN_SET_FORMAT {
        return Err(input(anyhow!(
            "{}: gain set format {} (this mrtune reads {GAIN_SET_FORMAT})",
            path.display(),
            g.format
        )));
    }
    g.check_consistent()
        .map_err(|e| input(anyhow!("{} is not a valid gain set: {e}", path.display())))?;
    g.rig
        .validate()
        .with_context(|| format!("{}: recorded rig", path.display()))
        .map_err(input)?;
    Ok(g)
}

pub fn run(a: Args) -> CliResult {
    if !(a.rtol.is_finite() && a.rtol >= 0.0) {
        return Err(input(anyhow!("--rtol {}: must be >= 0", a.rtol)));
    }
    if let Some(t) = a.dt_tolerance {
        if !(t.is_finite() && t > 0.0) {
            return Err(input(anyhow!("--dt-tolerance {t}: must be > 0")));
        }
        if !a.dt_check {
            return Err(input(anyhow!("--dt-tolerance needs --dt-check")));
        }
    }
    let checks = Checks {
        rtol: a.rtol,
        dt: a.dt_check.then_some(a.dt_tolerance),
    };
    let mut regressions = 0;
    let mut bad: Option<Failure> = None;
    let mut errors = 0;
    let single = a.gainsets.len() == 1;
    // a file that cannot be checked: reported (with several files, at once) and counted
    let mut fail = |e: Failure, errors: &mut usize| {
        let (Failure::Input(err) | Failure::Io(err)) = &e;
        if !single {
            eprintln!("error: {err:#}");
        }
        *errors += 1;
        bad.get_or_insert(e);
    };
    for path in &a.gainsets {
        let label = |k: usize| format!("{}[{k}]", path.display());
        // every gain set in the file, checked in order (a front has one per member)
        let checks: Result<Vec<Result<bool, Failure>>, Failure> = match result_kind(path) {
            ResultKind::External => Ok(vec![verify_external(path, a.rtol)]),
            ResultKind::GainSet => {
                Ok(vec![load(path).and_then(|g| {
                    check(&path.display().to_string(), &g, checks)
                })])
            }
            ResultKind::Pareto => super::pareto::load(path).map(|set| {
                set.members
                    .iter()
                    .enumerate()
                    .map(|(k, m)| check(&label(k), m, checks))
                    .collect()
            }),
            ResultKind::ExternalPareto => super::pareto::load_external(path).map(|set| {
                set.members
                    .iter()
                    .enumerate()
                    .map(|(k, m)| {
                        serde_json::from_value::<ExternalGainSet>(m.clone())
                            .map_err(|e| input(anyhow!("{}: {e}", label(k))))
                            .and_then(|g| check_external(&label(k), &g, a.rtol))
                    })
                    .collect()
            }),
        };
        let mut regressed = false;
        for r in checks.unwrap_or_else(|e| vec![Err(e)]) {
            match r {
                Ok(ok) => regressed |= !ok,
                Err(e) => fail(e, &mut errors),
            }
        }
        if regressed {
            regressions += 1;
        }
    }
    if let Some(e) = bad {
        if a.gainsets.len() == 1 {
            return Err(e);
        }
        // each error was printed above; main prints only this summary line
        return Err(input(anyhow!(
            "{} of {} gain set(s) could not be checked",
            errors,
            a.gainsets.len()
        )));
    }
    Ok(if regressions > 0 {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// Re-simulates one gain set and prints `ok` or `FAIL` with the metrics beyond `rtol`; true
/// when every metric agrees.
fn check(label: &str, g: &GainSet, checks: Checks) -> Result<bool, Failure> {
    let same = compare_now(label, g, checks.rtol)?;
    let Some(tol) = checks.dt else {
        return Ok(same);
    };
    let r = mrtune::objective::convergence::dt_check(
        &g.rig,
        &g.objective_config,
        &g.controller_config,
        &g.force_tracking,
        tol,
    )
    .map_err(|e| input(anyhow!("{label}: at dt/2: {e}")))?;
    println!(
        "{}  {}  dt {} → {}: J {} → {} (relative change {:.2e} {} {:.1e}); most-moved scenario {} ({:.2e}), metric {} ({:.2e})",
        if r.passed { "ok dt" } else { "FAIL dt" },
        label,
        r.dt_s,
        r.dt_s / 2.0,
        super::util::num(r.cost, 4),
        super::util::num(r.cost_half_dt, 4),
        r.cost_rel_change,
        if r.passed { "<=" } else { ">" },
        r.tolerance,
        r.worst_scenario,
        r.worst_scenario_rel_change,
        r.worst_metric,
        r.worst_metric_rel_change,
    );
    Ok(same && r.passed)
}

/// Re-simulates and compares every recorded metric.
fn compare_now(label: &str, g: &GainSet, a_rtol: f64) -> Result<bool, Failure> {
    let now = g.rescore().map_err(|e| input(anyhow!("{label}: {e}")))?;
    let diffs = compare(g, &now);
    let worst = diffs.iter().map(|d| d.rel).fold(0.0, f64::max);
    let failed: Vec<_> = diffs
        .iter()
        .filter(|d| d.rel.is_nan() || d.rel > a_rtol)
        .collect();
    if g.mrtune_version != env!("CARGO_PKG_VERSION") {
        eprintln!(
            "note: {} was made by mrtune {}, this is {}",
            label,
            g.mrtune_version,
            env!("CARGO_PKG_VERSION")
        );
    }
    if failed.is_empty() {
        println!(
            "ok    {}  ({:?}, {} metrics, largest relative difference {worst:.3e} <= {:.1e})",
            label,
            g.controller,
            diffs.len(),
            a_rtol
        );
    } else {
        println!(
            "FAIL  {}  ({} of {} metrics beyond rtol {:.1e})",
            label,
            failed.len(),
            diffs.len(),
            a_rtol
        );
        println!(
            "      {:<40} {:>22} {:>22} {:>10}",
            "metric", "recorded", "now", "rel"
        );
        for d in &failed {
            println!(
                "      {:<40} {:>22.15e} {:>22.15e} {:>10.3e}",
                d.what, d.recorded, d.now, d.rel
            );
        }
    }
    Ok(failed.is_empty())
}

/// The gain set of an external-objective run.
#[derive(Debug, Clone, serde::Deserialize)]
pub struct ExternalGainSet {
    pub mrtune_version: String,
    pub command: Vec<String>,
    pub parameters: Vec<ExternalParam>,
    pub cost: f64,
    pub violation: f64,
    #[serde(default)]
    pub metrics: std::collections::BTreeMap<String, f64>,
    pub seed: u64,
    pub config_hash: String,
    /// The objective as the run used it (recorded since this version; older files lack it).
    pub external: Option<mrtune::objective::run::CommandObjective>,
    pub genes: Option<mrtune::ga::GeneSet>,
}

#[derive(Debug, Clone, serde::Deserialize)]
pub struct ExternalParam {
    pub name: String,
    pub value: f64,
    #[serde(default)]
    pub tuned: bool,
}

/// Reads an external-objective gain set.
pub fn load_external(path: &std::path::Path) -> Result<ExternalGainSet, Failure> {
    let text = read_text(path)?;
    serde_json::from_str(&text)
        .with_context(|| {
            format!(
                "{} is not a valid external-objective gain set",
                path.display()
            )
        })
        .map_err(input)
}

/// Re-runs the recorded command on the recorded genes and compares the cost, the violation
/// and every metric. Ok(false) is a regression.
fn verify_external(path: &std::path::Path, rtol: f64) -> Result<bool, Failure> {
    let g = load_external(path)?;
    check_external(&path.display().to_string(), &g, rtol)
}

/// Re-runs the recorded command on one external gain set; prints `ok` or `FAIL`.
fn check_external(label: &str, g: &ExternalGainSet, rtol: f64) -> Result<bool, Failure> {
    use mrtune::ga::Problem;
    let (Some(cfg), Some(genes)) = (&g.external, &g.genes) else {
        return Err(input(anyhow!(
            "{}: this external-objective gain set does not record its objective (made by mrtune {} before it did); run the command again through `mrtune eval`",
            label,
            g.mrtune_version
        )));
    };
    let genome: Vec<f64> = genes
        .genes
        .iter()
        .map(|gene| {
            g.parameters
                .iter()
                .find(|p| p.name == gene.name)
                .map(|p| p.value)
                .ok_or_else(|| input(anyhow!("{}: no value for gene `{}`", label, gene.name)))
        })
        .collect::<Result<_, _>>()?;
    let cwd = std::path::PathBuf::from(cfg.cwd.clone().unwrap_or_else(|| ".".into()));
    let cancel = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let problem = super::external::CommandProblem::new(genes.clone(), cfg, cwd, 1, cancel)
        .with_context(|| format!("{}: cannot start `{}`", label, cfg.command.join(" ")))
        .map_err(input)?;
    let e = problem.evaluate(&genome);
    if let Some(f) = &e.failure {
        return Err(input(anyhow!(
            "{}: the command failed on the recorded genes: {f}",
            label
        )));
    }
    let rel = |a: f64, b: f64| {
        if a == b {
            0.0
        } else {
            (a - b).abs() / a.abs().max(b.abs()).max(1e-300)
        }
    };
    let mut rows = vec![
        ("cost".to_string(), g.cost, e.cost),
        ("violation".into(), g.violation, e.violation),
    ];
    for (k, v) in &g.metrics {
        rows.push((
            format!("metrics.{k}"),
            *v,
            e.report.get(k).copied().unwrap_or(f64::NAN),
        ));
    }
    let worst = rows.iter().map(|r| rel(r.1, r.2)).fold(0.0, f64::max);
    let failed: Vec<_> = rows
        .iter()
        .filter(|r| {
            let d = rel(r.1, r.2);
            d.is_nan() || d > rtol
        })
        .collect();
    if failed.is_empty() {
        println!(
            "ok    {}  (external `{}`, {} values, largest relative difference {worst:.3e} <= {rtol:.1e})",
            label,
            cfg.command.join(" "),
            rows.len()
        );
        Ok(true)
    } else {
        println!(
            "FAIL  {}  ({} of {} values beyond rtol {rtol:.1e})",
            label,
            failed.len(),
            rows.len()
        );
        for (what, rec, now) in failed {
            println!(
                "      {what:<40} {rec:>22.15e} {now:>22.15e} {:>10.3e}",
                rel(*rec, *now)
            );
        }
        Ok(false)
    }
}
