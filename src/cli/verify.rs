//! `mrtune verify`: re-simulates gain sets with the rig and objective recorded in them and
//! compares every metric (CI regression of tuned gains).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{anyhow, Context};

use super::util::read_text;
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
}

/// Reads and checks a gain set file.
pub fn load(path: &std::path::Path) -> Result<GainSet, Failure> {
    let text = read_text(path)?;
    let g: GainSet = serde_json::from_str(&text)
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
    let mut regressions = 0;
    let mut bad: Option<Failure> = None;
    let mut errors = 0;
    let single = a.gainsets.len() == 1;
    for path in &a.gainsets {
        let g = match load(path) {
            Ok(g) => g,
            Err(e) => {
                let (Failure::Input(err) | Failure::Io(err)) = &e;
                if !single {
                    eprintln!("error: {err:#}");
                }
                errors += 1;
                bad.get_or_insert(e);
                continue;
            }
        };
        let now = match g.rescore() {
            Ok(n) => n,
            Err(e) => {
                if !single {
                    eprintln!("error: {}: {e}", path.display());
                }
                errors += 1;
                bad.get_or_insert(input(anyhow!("{}: {e}", path.display())));
                continue;
            }
        };
        let diffs = compare(&g, &now);
        let worst = diffs.iter().map(|d| d.rel).fold(0.0, f64::max);
        let failed: Vec<_> = diffs
            .iter()
            .filter(|d| d.rel.is_nan() || d.rel > a.rtol)
            .collect();
        if g.mrtune_version != env!("CARGO_PKG_VERSION") {
            eprintln!(
                "note: {} was made by mrtune {}, this is {}",
                path.display(),
                g.mrtune_version,
                env!("CARGO_PKG_VERSION")
            );
        }
        if failed.is_empty() {
            println!(
                "ok    {}  ({:?}, {} metrics, largest relative difference {worst:.3e} <= {:.1e})",
                path.display(),
                g.controller,
                diffs.len(),
                a.rtol
            );
        } else {
            regressions += 1;
            println!(
                "FAIL  {}  ({} of {} metrics beyond rtol {:.1e})",
                path.display(),
                failed.len(),
                diffs.len(),
                a.rtol
            );
            println!(
                "      {:<40} {:>22} {:>22} {:>10}",
                "metric", "recorded", "now", "rel"
            );
            for d in failed {
                println!(
                    "      {:<40} {:>22.15e} {:>22.15e} {:>10.3e}",
                    d.what, d.recorded, d.now, d.rel
                );
            }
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
