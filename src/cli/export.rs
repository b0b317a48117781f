//! `mrtune export`: a gain set as JSON, TOML, CSV, a MATLAB script or a C header.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::ValueEnum;

use super::util::{ensure_new, write_atomic};
use super::{io, CliResult};
use mrtune::objective::run::GainSet;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Format {
    Json,
    Toml,
    Csv,
    Matlab,
    C,
}

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Gain set (best.json).
    gainset: PathBuf,
    /// Output format: the gain set as JSON or TOML, a CSV of parameters, a MATLAB script that
    /// defines a `gains` struct, or a C header of `static const double` constants.
    #[arg(long, value_enum)]
    format: Format,
    /// Output file (default: standard output).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Overwrite an existing output file.
    #[arg(long)]
    force: bool,
}

/// Shortest text that parses back to exactly `x` (Rust's `{:?}` for f64).
fn num(x: f64) -> String {
    format!("{x:?}")
}

/// Units in plain ASCII for C and MATLAB sources.
fn ascii_unit(u: &str) -> String {
    u.replace('·', "*").replace('²', "^2")
}

fn ident(name: &str) -> String {
    name.chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect()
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
        Format::Matlab => {
            s.push_str(&format!("% {prov}\n% Defines the struct `gains`; units in the comments.\ngains = struct();\ngains.controller = '{kind}';\n"));
            for p in &g.parameters {
                s.push_str(&format!(
                    "gains.{} = {};  % [{}]{}\n",
                    ident(&p.name),
                    num(p.value),
                    ascii_unit(&p.unit),
                    if p.tuned { "" } else { " frozen" }
                ));
            }
        }
        Format::C => {
            s.push_str(&format!(
                "/* {prov} */\n#ifndef MRTUNE_GAINS_H\n#define MRTUNE_GAINS_H\n\n"
            ));
            for p in &g.parameters {
                s.push_str(&format!(
                    "static const double MRTUNE_{} = {};  /* [{}]{} */\n",
                    ident(&p.name).to_uppercase(),
                    num(p.value),
                    ascii_unit(&p.unit),
                    if p.tuned { "" } else { " frozen" }
                ));
            }
            s.push_str("\n#endif /* MRTUNE_GAINS_H */\n");
        }
    }
    s
}

pub fn run(a: Args) -> CliResult {
    let g = super::verify::load(&a.gainset)?;
    let text = render(&g, a.format);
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
