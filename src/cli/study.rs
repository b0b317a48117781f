//! `mrtune study`: the thesis comparison table (spec §4.5, thesis Tables 5.2/5.3 in spirit):
//! passive-on, skyhook, PID and fuzzy PID with untuned defaults, and GA-tuned gain sets, as RMS
//! and peak reductions against the passive mount per scenario.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;

use super::util::{load_rig, read_text};
use super::{input, CliResult};
use mrtune::config::{ControllerConfig, FuzzyPidConfig, PidConfig, RigConfig, SkyhookConfig};
use mrtune::objective::{Evaluator, ObjectiveConfig, Score};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// GA-tuned gain sets (best.json) to add as rows; the first one's rig and objective are
    /// used for every row unless --config/--objective are given.
    gainsets: Vec<PathBuf>,
    /// Rig config (default: the first gain set's, else the embedded configs/rig.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Objective (default: the first gain set's, else objectives/thesis_rms_peak.toml as built in).
    #[arg(long)]
    objective: Option<PathBuf>,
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
    let sets = a
        .gainsets
        .iter()
        .map(|p| super::verify::load(p).map(|g| (p.clone(), g)))
        .collect::<Result<Vec<_>, _>>()?;
    let rig = match (&a.config, sets.first()) {
        (Some(p), _) => load_rig(p)?,
        (None, Some((_, g))) => g.rig.clone(),
        (None, None) => RigConfig::default(),
    };
    let objective = match (&a.objective, sets.first()) {
        (Some(p), _) => ObjectiveConfig::from_toml(&read_text(p)?)
            .with_context(|| format!("invalid objective {}", p.display()))
            .map_err(input)?,
        (None, Some((_, g))) => g.objective_config.clone(),
        (None, None) => ObjectiveConfig::from_toml(THESIS_OBJECTIVE).map_err(input)?,
    };
    let ev = Evaluator::new(&rig, &objective).map_err(input)?;
    let ft = rig.force_tracking;
    let mut rows: Vec<(String, Score)> = Vec::new();
    for (name, c) in [
        ("passive-on (I_max)", ControllerConfig::PassiveOn),
        (
            "skyhook (c_sky 2000)",
            ControllerConfig::Skyhook(SkyhookConfig::default()),
        ),
        (
            "PID (untuned defaults)",
            ControllerConfig::Pid(PidConfig::default()),
        ),
        (
            "fuzzy-PID (untuned defaults)",
            ControllerConfig::FuzzyPid(FuzzyPidConfig::default()),
        ),
    ] {
        rows.push((name.to_string(), ev.score(&c, &ft)));
    }
    let mut notes = Vec::new();
    for (p, g) in &sets {
        let kind = match g.controller {
            mrtune::objective::Family::Pid => "PID",
            mrtune::objective::Family::FuzzyPid => "fuzzy-PID",
        };
        rows.push((
            format!("{kind} (GA-tuned, seed {})", g.seed),
            ev.score(&g.controller_config, &g.force_tracking),
        ));
        notes.push(format!(
            "- {kind} (GA-tuned): `{}`, seed {}, {} generations, {} evaluations, J = {:.6}{}",
            p.display(),
            g.seed,
            g.generations,
            g.evaluations,
            g.objective.cost,
            if g.rig != rig || g.objective_config != objective {
                " (tuned on a different rig or objective than this table)"
            } else {
                ""
            }
        ));
    }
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
    println!("| controller | scenario | RMS z̈ | RMS θ̈ | RMS φ̈ | peak z̈ | peak θ̈ | peak φ̈ | mean I [A] | J |");
    println!("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|");
    for (name, s) in &rows {
        for (k, r) in s.reports.iter().enumerate() {
            let a = r.rms_reduction_pct.to_array();
            let p = r.peak_reduction_pct.to_array();
            println!(
                "| {name} | {} | {} | {} | {} | {} | {} | {} | {:.3} | {} |",
                r.label,
                cell(a[0]),
                cell(a[1]),
                cell(a[2]),
                cell(p[0]),
                cell(p[1]),
                cell(p[2]),
                r.mean_current_a,
                if k == 0 {
                    format!("{:.4}", s.cost)
                } else {
                    String::new()
                }
            );
        }
    }
    if !notes.is_empty() {
        println!("\n{}", notes.join("\n"));
    }
    Ok(ExitCode::SUCCESS)
}
