//! `mrtune export`: a gain set as JSON, TOML, CSV, a MATLAB script or a C header.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::ValueEnum;

use super::util::{ensure_new, result_kind, write_atomic, ResultKind};
use super::{io, CliResult};
use mrtune::objective::run::GainSet;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Format {
    Json,
    Toml,
    Csv,
    Matlab,
    C,
    Fis,
}

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Gain set (best.json).
    gainset: PathBuf,
    /// Output format: the gain set as JSON or TOML, a CSV of parameters, a MATLAB script (a
    /// `gains` struct with the whole controller, and Simulink.Parameter objects), a C header
    /// (every constant and a reference implementation of the control law), or a Fuzzy Logic
    /// Toolbox .fis of a fuzzy PID's scheduler.
    #[arg(long, value_enum)]
    format: Format,
    /// Output file (default: standard output).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Overwrite an existing output file.
    #[arg(long)]
    force: bool,
    /// With a pareto.json: the member to export (0-based, as in pareto.csv).
    #[arg(long, conflicts_with = "pick")]
    index: Option<usize>,
    /// With a pareto.json: pick a member by rule. `knee`: closest to the ideal point once
    /// each term is scaled to [0, 1] over the front (docs/guide.md, "Pareto fronts").
    #[arg(long, value_enum)]
    pick: Option<Pick>,
}

/// Rules that pick one member of a front.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Pick {
    Knee,
}

/// The member `--index` / `--pick` choose in a front of `n` members with knee `knee`; without
/// either, the error lists the choices.
fn choose(
    path: &std::path::Path,
    n: usize,
    knee: usize,
    index: Option<usize>,
    pick: Option<Pick>,
) -> Result<usize, super::Failure> {
    use anyhow::anyhow;
    match (index, pick) {
        (Some(k), _) if k < n => Ok(k),
        (Some(k), _) => Err(super::input(anyhow!(
            "--index {k}: {} has {n} members (0..{})",
            path.display(),
            n - 1
        ))),
        (None, Some(Pick::Knee)) => Ok(knee),
        (None, None) => Err(super::input(anyhow!(
            "{} is a Pareto front of {n} members: choose one with --index K (0..{}) or --pick knee",
            path.display(),
            n - 1
        ))),
    }
}

/// `--index` and `--pick` on a file that is not a front are an error.
fn no_choice(
    path: &std::path::Path,
    index: Option<usize>,
    pick: Option<Pick>,
) -> Result<(), super::Failure> {
    if index.is_some() || pick.is_some() {
        return Err(super::input(anyhow::anyhow!(
            "--index and --pick choose a member of a pareto.json; {} is a single gain set",
            path.display()
        )));
    }
    Ok(())
}

/// Shortest text that parses back to exactly `x` (Rust's `{:?}` for f64).
fn num(x: f64) -> String {
    format!("{x:?}")
}

pub fn run(a: Args) -> CliResult {
    use anyhow::anyhow;
    let path = &a.gainset;
    let external = |g: &super::verify::ExternalGainSet| {
        let text = render_external(g, a.format).map_err(|e| super::input(anyhow!(e)))?;
        write_out(&a, &text)
    };
    let g = match result_kind(path) {
        ResultKind::ExternalPareto => {
            let set = super::pareto::load_external(path)?;
            let k = choose(path, set.members.len(), set.knee, a.index, a.pick)?;
            let g = serde_json::from_value(set.members[k].clone())
                .map_err(|e| super::input(anyhow!("{}[{k}]: {e}", path.display())))?;
            return external(&g);
        }
        ResultKind::External => {
            no_choice(path, a.index, a.pick)?;
            return external(&super::verify::load_external(path)?);
        }
        ResultKind::Pareto => {
            let mut set = super::pareto::load(path)?;
            let k = choose(path, set.members.len(), set.knee, a.index, a.pick)?;
            set.members.swap_remove(k)
        }
        ResultKind::GainSet => {
            no_choice(path, a.index, a.pick)?;
            super::verify::load(path)?
        }
    };
    let text = match a.format {
        Format::Fis => super::controller_export::fis(&g).map_err(|e| super::input(anyhow!(e)))?,
        f => render(&g, f),
    };
    write_out(&a, &text)
}

fn write_out(a: &Args, text: &str) -> CliResult {
    match &a.out {
        Some(p) => {
            ensure_new(p, a.force)?;
            write_atomic(p, text.as_bytes())?;
        }
        None => {
            use std::io::Write;
            std::io::stdout().write_all(text.as_bytes()).map_err(io)?;
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// Renders the gain set in `format`.
pub fn render(g: &GainSet, format: Format) -> String {
    let kind = g.controller.name();
    let prov = format!(
        "mrtune {} gain set, controller {kind}, objective {} (J = {}), seed {}, config {}",
        g.mrtune_version,
        g.objective.name,
        num(g.objective.cost),
        g.seed,
        g.config_hash
    );
    let mut s = String::new();
    match format {
        Format::Json => {
            let params: serde_json::Map<String, serde_json::Value> = g
                .parameters
                .iter()
                .map(|p| {
                    (
                        p.name.clone(),
                        serde_json::json!({"value": p.value, "unit": p.unit, "tuned": p.tuned}),
                    )
                })
                .collect();
            let v = serde_json::json!({
                "controller": kind, "seed": g.seed, "config_hash": g.config_hash,
                "objective": g.objective.name, "cost": g.objective.cost, "parameters": params,
            });
            s = serde_json::to_string_pretty(&v).unwrap_or_default();
            s.push('\n');
        }
        Format::Toml => {
            s.push_str(&format!(
                "# {prov}\ncontroller = \"{kind}\"\nseed = {}\n\n[parameters]\n",
                g.seed
            ));
            for p in &g.parameters {
                s.push_str(&format!(
                    "{} = {}  # {}{}\n",
                    p.name,
                    num(p.value),
                    p.unit,
                    if p.tuned { "" } else { " (frozen)" }
                ));
            }
        }
        Format::Csv => {
            s.push_str("name,value,unit,tuned\n");
            for p in &g.parameters {
                s.push_str(&format!(
                    "{},{},{},{}\n",
                    p.name,
                    num(p.value),
                    p.unit,
                    p.tuned
                ));
            }
        }
        Format::Matlab => s = super::controller_export::matlab_script(g, &prov),
        Format::C => s = super::c_export::c_header(g, &prov),
        Format::Fis => s = super::controller_export::fis(g).unwrap_or_else(|e| format!("{e}\n")),
    }
    s
}

/// The parameters of an external-objective gain set (there is no controller to write out).
fn render_external(g: &super::verify::ExternalGainSet, format: Format) -> Result<String, String> {
    let prov = format!(
        "mrtune {} gain set of the external objective `{}` (cost = {}), seed {}, config {}",
        g.mrtune_version,
        g.command.join(" "),
        num(g.cost),
        g.seed,
        g.config_hash
    );
    let ident = |n: &str| -> String {
        n.chars()
            .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
            .collect()
    };
    let mut s = String::new();
    match format {
        Format::Json => {
            let params: serde_json::Map<String, serde_json::Value> = g
                .parameters
                .iter()
                .map(|p| {
                    (
                        p.name.clone(),
                        serde_json::json!({"value": p.value, "tuned": p.tuned}),
                    )
                })
                .collect();
            let v = serde_json::json!({"kind": "external", "command": g.command, "seed": g.seed,
                "config_hash": g.config_hash, "cost": g.cost, "parameters": params});
            s = serde_json::to_string_pretty(&v).unwrap_or_default();
            s.push('\n');
        }
        Format::Toml => {
            s.push_str(&format!(
                "# {prov}\nkind = \"external\"\nseed = {}\n\n[parameters]\n",
                g.seed
            ));
            for p in &g.parameters {
                s.push_str(&format!("{} = {}\n", p.name, num(p.value)));
            }
        }
        Format::Csv => {
            s.push_str("name,value,tuned\n");
            for p in &g.parameters {
                s.push_str(&format!("{},{},{}\n", p.name, num(p.value), p.tuned));
            }
        }
        Format::Matlab => {
            s.push_str(&format!("% {prov}\ngains = struct();\n"));
            for p in &g.parameters {
                s.push_str(&format!("gains.{} = {};\n", ident(&p.name), num(p.value)));
            }
        }
        Format::C => {
            s.push_str(&format!(
                "/* {prov} */\n#ifndef MRTUNE_GAINS_H\n#define MRTUNE_GAINS_H\n\n"
            ));
            for p in &g.parameters {
                s.push_str(&format!(
                    "static const double MRTUNE_{} = {};\n",
                    ident(&p.name).to_uppercase(),
                    num(p.value)
                ));
            }
            s.push_str("\n#endif /* MRTUNE_GAINS_H */\n");
        }
        Format::Fis => {
            return Err(
                "--format fis needs a fuzzy-pid gain set, not an external objective's".into(),
            )
        }
    }
    Ok(s)
}
