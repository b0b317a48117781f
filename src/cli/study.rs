//! `mrtune study`: the comparison table (spec §4.5, thesis Tables 5.2/5.3 in spirit, and the
//! band objective of spec §4.6): the best constant current (a 1-D search), passive-off and -on,
//! skyhook, balance logic, the causal scheduler, PID and fuzzy PID with untuned defaults, a
//! Ziegler–Nichols PID where one exists, and GA-tuned gain sets, as RMS, peak and
//! transmitted-force reductions against the passive mount per scenario.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;

use super::util::{load_rig, read_text, result_kind, ResultKind};
use super::{input, CliResult, Failure};
use mrtune::config::{
    BalanceConfig, ControllerConfig, FuzzyPidConfig, PidConfig, RigConfig, ScheduledConfig,
    SkyhookConfig,
};
use mrtune::objective::run::GainSet;
use mrtune::objective::{
    best_constant_current, oracle_schedule, Evaluator, ObjectiveConfig, Score,
};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Tuned gain sets (best.json) to add as rows; the first one's rig and objective are
    /// used for every row unless --config/--objective are given.
    gainsets: Vec<PathBuf>,
    /// Rig config (default: the first gain set's, else the embedded configs/rig.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Objective (default: the first gain set's, else objectives/thesis_rms_peak.toml as built in).
    #[arg(long)]
    objective: Option<PathBuf>,
    /// Also score each gain set on the robustness cases (dense sweep, run-down, ±plant
    /// variants, sensor offsets) against the best constant current of each case, the table
    /// `tune` writes to robustness.json.
    #[arg(long)]
    robustness: bool,
}

/// The thesis objective, embedded so `study` works from any folder.
const THESIS_OBJECTIVE: &str = include_str!("../../objectives/thesis_rms_peak.toml");

fn cell(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.1}")
    } else {
        "–".into()
    }
}

pub fn run(a: Args) -> CliResult {
    let sets = load_sets(&a.gainsets)?;
    let rig = match (&a.config, sets.first()) {
        (Some(p), _) => load_rig(p)?,
        (None, Some((_, g, _))) => g.rig.clone(),
        (None, None) => RigConfig::default(),
    };
    let objective = match (&a.objective, sets.first()) {
        (Some(p), _) => ObjectiveConfig::from_toml(&read_text(p)?)
            .with_context(|| format!("invalid objective {}", p.display()))
            .map_err(input)?,
        (None, Some((_, g, _))) => g.objective_config.clone(),
        (None, None) => ObjectiveConfig::from_toml(THESIS_OBJECTIVE).map_err(input)?,
    };
    let ev = Evaluator::new(&rig, &objective).map_err(input)?;
    let ft = rig.force_tracking;
    let (mut rows, best_i, best_c) = baselines(&ev, &rig);
    let oracle = oracle_schedule(&ev, &ft);
    let mut notes = Vec::new();
    let mut tuned = Vec::new();
    for (p, g, tag) in &sets {
        let kind = g.controller.label();
        let score = ev.score(&g.controller_config, &g.force_tracking);
        let same = g.rig == rig && g.objective_config == objective;
        tuned.push((kind, g.seed, score.cost, same, g.objective.name.clone()));
        rows.push((
            match tag {
                Some(t) => format!("{kind} ({t} of `{}`)", p.display()),
                None => format!(
                    "{kind} ({}-tuned on `{}`, seed {})",
                    tuner(&g.optimizer),
                    g.objective.name,
                    g.seed
                ),
            },
            score,
        ));
        let genes: Vec<String> = g
            .parameters
            .iter()
            .filter(|p| p.tuned)
            .map(|p| format!("{} = {:.6} {}", p.name, p.value, p.unit))
            .collect();
        notes.push(format!(
            "- {kind} ({}-tuned): `{}`, seed {}, {} generations, {} evaluations, J = {:.6} on `{}`{}\n  tuned: {}",
            tuner(&g.optimizer),
            p.display(),
            g.seed,
            g.generations,
            g.evaluations,
            g.objective.cost,
            g.objective.name,
            if same {
                ""
            } else {
                " (tuned on a different rig or objective than this table)"
            },
            genes.join(", ")
        ));
    }
    print_tables(&ev, &rows);
    println!(
        "\nOn `{}`: the best constant current is {best_i:.4} A with J = {:.4}; the oracle schedule (per scenario the better of 0 A and I_max, chosen with hindsight; spec §4.6) gives J = {oracle:.4}.",
        objective.name, best_c.cost
    );
    for (kind, seed, j, same, on) in &tuned {
        let vs = 100.0 * (best_c.cost - j) / best_c.cost;
        println!(
            "- {kind} (seed {seed}, tuned on `{on}`{}): J = {j:.4}, {} than the best constant current by {:.1} %",
            if *same { "" } else { ", another objective" },
            if vs >= 0.0 { "better" } else { "worse" },
            vs.abs()
        );
    }
    if a.robustness && !sets.is_empty() {
        print_robustness(&rig, &objective, &sets)?;
    }
    if !notes.is_empty() {
        println!("\n{}", notes.join("\n"));
    }
    Ok(ExitCode::SUCCESS)
}

/// The gain sets to compare, each with its file and, for a member of a Pareto front, its
/// tag: a front gives its knee and the member at each term's minimum.
fn load_sets(paths: &[PathBuf]) -> Result<Vec<(PathBuf, GainSet, Option<String>)>, Failure> {
    Ok(paths
        .iter()
        .map(|p| {
            let kind = result_kind(p);
            if matches!(kind, ResultKind::External | ResultKind::ExternalPareto) {
                return Err(input(anyhow::anyhow!(
                    "{}: a gain set of an external objective has no controller to simulate; `study` compares mrtune's controllers (use `mrtune verify` to re-run its command)",
                    p.display()
                )));
            }
            if kind == ResultKind::Pareto {
                // a front: its knee and the member at each term's minimum
                let set = super::pareto::load(p)?;
                let mut picks = vec![(set.knee, "Pareto knee".to_string())];
                for (j, t) in set.terms.iter().enumerate() {
                    let k = (0..set.members.len())
                        .min_by(|&a, &b| {
                            let (x, y) = (
                                set.members[a].objective.objectives[j],
                                set.members[b].objective.objectives[j],
                            );
                            x.total_cmp(&y).then(a.cmp(&b))
                        })
                        .unwrap_or(0);
                    picks.push((k, format!("Pareto min {t}")));
                }
                return Ok(picks
                    .into_iter()
                    .map(|(k, tag)| {
                        (
                            p.clone(),
                            set.members[k].clone(),
                            Some(format!("{tag}, member {k}")),
                        )
                    })
                    .collect());
            }
            super::verify::load(p).map(|g| vec![(p.clone(), g, None)])
        })
        .collect::<Result<Vec<_>, _>>()?
        .into_iter()
        .flatten()
        .collect::<Vec<_>>())
}

/// The passive table, then every controller's reductions against it, scenario by scenario.
fn print_tables(ev: &Evaluator, rows: &[(String, Score)]) {
    println!("Passive mount (the baseline, RMS / peak in m/s² and rad/s²):\n");
    println!("| scenario | RMS z̈ | RMS θ̈ | RMS φ̈ | peak z̈ | peak θ̈ | peak φ̈ |");
    println!("|---|---:|---:|---:|---:|---:|---:|");
    for p in &ev.prepared {
        println!(
            "| {} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} |",
            p.label,
            p.passive.rms[0],
            p.passive.rms[1],
            p.passive.rms[2],
            p.passive.peak[0],
            p.passive.peak[1],
            p.passive.peak[2]
        );
    }
    println!("\nReduction against passive, % (RMS z̈/θ̈/φ̈ | peak z̈/θ̈/φ̈), mean coil current:\n");
    println!("| controller | scenario | RMS z̈ | RMS θ̈ | RMS φ̈ | peak z̈ | peak θ̈ | peak φ̈ | RMS F_T | mean I [A] | J |");
    println!("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for (name, s) in rows {
        for (k, r) in s.reports.iter().enumerate() {
            let a = r.rms_reduction_pct.to_array();
            let p = r.peak_reduction_pct.to_array();
            println!(
                "| {name} | {} | {} | {} | {} | {} | {} | {} | {} | {:.3} | {} |",
                r.label,
                cell(a[0]),
                cell(a[1]),
                cell(a[2]),
                cell(p[0]),
                cell(p[1]),
                cell(p[2]),
                cell(r.transmitted_force_rms_reduction_pct),
                r.mean_current_a,
                if k == 0 {
                    format!("{:.4}", s.cost)
                } else {
                    String::new()
                }
            );
        }
    }
}

/// The robustness table: each gain set's worst case of the sweep, the run-down, the plant
/// variants and the sensor offsets, against the best constant current of that case.
fn print_robustness(
    rig: &RigConfig,
    objective: &ObjectiveConfig,
    sets: &[(PathBuf, GainSet, Option<String>)],
) -> Result<(), Failure> {
    let cfg = objective.robustness.unwrap_or_default();
    println!("\nRobustness: each case against the best constant current of that case (per speed for the sweep and the run-down); a positive change is a loss.\n");
    println!("| controller | sweep (worst speed) | run-down (worst speed) | worst plant variant | worst sensor offset |");
    println!("|---|---|---|---|---|");
    for (p, g, _) in sets {
        let r = mrtune::objective::robustness::robustness(
            rig,
            objective,
            &g.controller_config,
            &g.force_tracking,
            &cfg,
        )
        .map_err(input)?;
        let worst = |pred: &dyn Fn(&str) -> bool| {
            r.rows
                .iter()
                .filter(|row| pred(&row.case))
                .max_by(|a, b| a.rel.total_cmp(&b.rel))
                .map_or("–".to_string(), |row| {
                    let at = if row.worst_at == "J" {
                        &row.case
                    } else {
                        &row.worst_at
                    };
                    format!(
                        "{:+.1} % ({at}, vs {:.3} A)",
                        100.0 * row.rel,
                        row.best_constant_a
                    )
                })
        };
        println!(
            "| {} (`{}`) | {} | {} | {} | {} |",
            g.controller.label(),
            p.display(),
            worst(&|c| c == "sweep"),
            worst(&|c| c == "run-down"),
            worst(&|c| ["mass", "damper", "unbalance"]
                .iter()
                .any(|k| c.starts_with(k))),
            worst(&|c| c.contains("offset")),
        );
    }
    Ok(())
}

/// Every baseline on one rig and objective, scored in parallel: the best constant current
/// first, then passive-off and -on, skyhook, balance logic, the causal scheduler, untuned PID
/// and fuzzy PID, and a Ziegler–Nichols PID where one exists. Also returns the best constant
/// current and its score.
pub fn baselines(ev: &Evaluator, rig: &RigConfig) -> (Vec<(String, Score)>, f64, Score) {
    let ft = rig.force_tracking;
    let i_max = rig.damper.i_max_a;
    let mut named: Vec<(String, ControllerConfig)> = vec![
        ("passive-off (0 A)".into(), ControllerConfig::PassiveOff),
        ("passive-on (I_max)".into(), ControllerConfig::PassiveOn),
        (
            "skyhook (c_sky 2000)".into(),
            ControllerConfig::Skyhook(SkyhookConfig::default()),
        ),
        (
            "balance logic (on-off)".into(),
            ControllerConfig::Balance(BalanceConfig::default()),
        ),
        (
            "scheduled (spec §4.6 causal scheduler)".into(),
            ControllerConfig::Scheduled(ScheduledConfig {
                breakpoints: vec![1.0, 1.0],
                values: vec![i_max, 0.0],
                ..ScheduledConfig::default()
            }),
        ),
        (
            "PID (untuned defaults)".into(),
            ControllerConfig::Pid(PidConfig::default()),
        ),
        (
            "fuzzy-PID (untuned defaults)".into(),
            ControllerConfig::FuzzyPid(FuzzyPidConfig::default()),
        ),
    ];
    if let Some(zn) = super::zn::baseline_pid(rig) {
        named.push((zn.0, ControllerConfig::Pid(zn.1)));
    }
    // one batch: the lanes and every thread, each score bit for bit as alone
    let candidates: Vec<(ControllerConfig, _)> =
        named.iter().map(|(_, c)| (c.clone(), ft)).collect();
    let mut rows: Vec<(String, Score)> = named
        .iter()
        .map(|(name, _)| name.clone())
        .zip(ev.score_batch(&candidates))
        .collect();
    let (best_i, best_c) = best_constant_current(ev, &ft);
    rows.insert(
        0,
        (
            format!("best constant current ({best_i:.4} A)"),
            best_c.clone(),
        ),
    );
    (rows, best_i, best_c)
}

/// The name of the algorithm a gain set was tuned with, for its row label.
fn tuner(a: &mrtune::ga::Algorithm) -> &'static str {
    match a {
        mrtune::ga::Algorithm::Ga => "GA",
        mrtune::ga::Algorithm::Cmaes(_) => "CMA-ES",
        mrtune::ga::Algorithm::Shade(_) => "SHADE",
        mrtune::ga::Algorithm::Nsga2(_) => "NSGA-II",
    }
}
