//! `mrtune characterize`: a damper test record from the virtual crank-slider rig
//! (`dataset.csv` and `dataset.meta.json`), the data `fit` meets first.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{anyhow, Context};

use super::util::{read_text, write_atomic};
use super::{input, io, CliResult};
use mrtune::fit::data::{to_csv, COLUMNS};
use mrtune::fit::rig::{characterize, RigTestConfig};

#[derive(clap::Args, Debug)]
pub struct CharacterizeArgs {
    /// Virtual rig config (TOML; default: spec §3.1.4 test on the scaled Bouc–Wen damper).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Output folder for dataset.csv and dataset.meta.json.
    #[arg(long, default_value = "data")]
    out: PathBuf,
    /// Overwrite an existing dataset.
    #[arg(long)]
    force: bool,
}

pub fn characterize_cmd(a: CharacterizeArgs) -> CliResult {
    let cfg: RigTestConfig = match &a.config {
        Some(p) => RigTestConfig::from_toml(&read_text(p)?)
            .with_context(|| format!("invalid test-rig config {}", p.display()))
            .map_err(input)?,
        None => RigTestConfig::default(),
    };
    cfg.validate()
        .with_context(|| {
            format!(
                "invalid test-rig config {}",
                a.config
                    .as_deref()
                    .unwrap_or(Path::new("(defaults)"))
                    .display()
            )
        })
        .map_err(input)?;
    let data = a.out.join("dataset.csv");
    if data.exists() && !a.force {
        return Err(input(anyhow!(
            "{} exists; refusing to overwrite it (pass --force)",
            data.display()
        )));
    }
    let samples = characterize(&cfg);
    fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot create {}", a.out.display()))
        .map_err(io)?;
    write_atomic(&data, to_csv(&samples).as_bytes())?;
    let meta = serde_json::json!({
        "mrtune_version": env!("CARGO_PKG_VERSION"),
        "generator": "mrtune characterize (virtual crank-slider rig)",
        "columns": COLUMNS,
        "units": ["-", "s", "m", "m/s", "m/s^2", "A", "N"],
        "samples": samples.len(),
        "tests": cfg.frequencies_hz.len() * cfg.currents_a.len(),
        "first_cycle_dropped": true,
        "config": cfg,
    });
    write_atomic(
        &a.out.join("dataset.meta.json"),
        serde_json::to_string_pretty(&meta).map_err(io)?.as_bytes(),
    )?;
    println!(
        "wrote {} ({} samples, {} tests) and dataset.meta.json",
        data.display(),
        samples.len(),
        cfg.frequencies_hz.len() * cfg.currents_a.len()
    );
    Ok(ExitCode::SUCCESS)
}
