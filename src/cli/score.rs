//! `mrtune score DAMPER.toml DATA.csv`: a damper file driven along any record (by the same
//! path as `fit`), with its RMS error, R², Spencer's E_t, E_x, E_v and per-level errors.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{anyhow, Context};
use clap::ValueEnum;

use super::util::{read_text, write_atomic};
use super::{input, CliResult};
use mrtune::config::{DamperConfig, DamperModelConfig};
use mrtune::fit::data::{parse_record, ReadOptions};
use mrtune::fit::predict::score_damper;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Format {
    Text,
    Json,
}

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Damper model file (as `fit` writes it, or a rig's `[damper]` table on its own).
    damper: PathBuf,
    /// Record to score on (CSV in the test-data format; the NEES layout is recognised).
    data: PathBuf,
    /// Output format.
    #[arg(long, value_enum, default_value = "text")]
    format: Format,
    /// Command voltage per coil current [V/A] for a `command_v` column (default: the
    /// Bouc–Wen model's own volts_per_amp, else 1).
    #[arg(long)]
    volts_per_amp: Option<f64>,
    /// Cut-off of the low-pass used when velocity or acceleration is derived [Hz] (default:
    /// the damper file's test_machine.cutoff_hz, the one it was fitted with, else 50).
    #[arg(long)]
    cutoff_hz: Option<f64>,
    /// Also write the sample-by-sample forces here (CSV: time_s, displacement_m,
    /// velocity_m_s, current_a, force_n, predicted_n, residual_n).
    #[arg(long)]
    predictions: Option<PathBuf>,
}

pub fn run(a: Args) -> CliResult {
    let damper = DamperConfig::from_toml(&read_text(&a.damper)?)
        .with_context(|| format!("invalid damper file {}", a.damper.display()))
        .map_err(input)?;
    let vpa = a.volts_per_amp.unwrap_or(match &damper.model {
        DamperModelConfig::BoucWen(b) if b.volts_per_amp > 0.0 => b.volts_per_amp,
        _ => 1.0,
    });
    if !(vpa.is_finite() && vpa > 0.0) {
        return Err(input(anyhow!("--volts-per-amp {vpa}: must be > 0")));
    }
    let cutoff_hz = a
        .cutoff_hz
        .or(damper.test_machine.cutoff_hz)
        .unwrap_or(50.0);
    if !(cutoff_hz.is_finite() && cutoff_hz > 0.0) {
        return Err(input(anyhow!("--cutoff-hz {cutoff_hz}: must be > 0")));
    }
    let ds = parse_record(
        &read_text(&a.data)?,
        &ReadOptions {
            cutoff_hz,
            volts_per_amp: vpa,
            i_max_a: Some(damper.i_max_a),
        },
    )
    .with_context(|| format!("invalid data file {}", a.data.display()))
    .map_err(input)?;
    if ds.clamped > 0 {
        eprintln!(
            "warning: {}: {} of {} samples had a current outside the damper's range [0, {}] A and were clamped",
            a.data.display(),
            ds.clamped,
            ds.samples.len(),
            damper.i_max_a
        );
    }
    let (sc, pred) = score_damper(&damper, &ds.samples).map_err(|e| {
        input(anyhow!(
            "{} diverges on {} at t = {} s (sample {})",
            a.damper.display(),
            a.data.display(),
            e.t,
            e.index + 1
        ))
    })?;
    if let Some(p) = &a.predictions {
        let mut out = String::from(
            "time_s,displacement_m,velocity_m_s,current_a,force_n,predicted_n,residual_n\n",
        );
        for (x, f) in ds.samples.iter().zip(&pred) {
            out.push_str(&format!(
                "{:?},{:?},{:?},{:?},{:?},{:?},{:?}\n",
                x.t,
                x.x,
                x.v,
                x.current,
                x.force,
                f,
                x.force - f
            ));
        }
        write_atomic(p, out.as_bytes())?;
    }
    match a.format {
        Format::Json => {
            let mut v = serde_json::to_value(&sc).map_err(input)?;
            v["damper"] = serde_json::json!(a.damper.display().to_string());
            v["data"] = serde_json::json!(a.data.display().to_string());
            v["clamped_samples"] = serde_json::json!(ds.clamped);
            println!("{}", serde_json::to_string_pretty(&v).map_err(super::io)?);
        }
        Format::Text => {
            println!(
                "{} on {} ({} samples): RMS error {:.3} N, max {:.3} N, R² {:.5}, E_t {:.4}, E_x {:.4}, E_v {:.4}",
                a.damper.display(),
                a.data.display(),
                sc.samples,
                sc.rms_error_n,
                sc.max_error_n,
                sc.r2,
                sc.e_t,
                sc.e_x,
                sc.e_v
            );
            for l in &sc.per_current {
                println!(
                    "  {:>6.3} A ({:>6} samples): RMS {:>8.3} N, max {:>8.3} N",
                    l.current_a, l.samples, l.rms_error_n, l.max_error_n
                );
            }
            if let Some(l) = &sc.between_levels {
                println!(
                    "  between levels ({:>6} samples): RMS {:>8.3} N, max {:>8.3} N",
                    l.samples, l.rms_error_n, l.max_error_n
                );
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}
