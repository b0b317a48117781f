//! `mrtune zn`: Ziegler–Nichols second method (thesis Table 4.4) on the ideal-actuator model
//! of spec §4.3, with the spec's caveat printed beside the numbers.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::anyhow;

use super::util::load_rig;
use super::{input, CliResult};
use mrtune::config::{PidConfig, RigConfig};
use mrtune::model::Plant;
use mrtune::sim::zn::{critical_gain, zn_table, Ultimate};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Rig config (default: the embedded configs/rig.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Largest gain searched [kg].
    #[arg(long, default_value_t = 1e4)]
    max_gain: f64,
}

/// Search limit of the study's baseline [kg].
const STUDY_MAX_GAIN: f64 = 1e4;

fn ultimate(rig: &RigConfig, k_max: f64) -> Option<Ultimate> {
    critical_gain(&Plant::from(&rig.plant), rig.simulation.dt_s, k_max)
}

/// The ZN PID of `rig` as a study row, if a finite critical gain exists.
pub fn baseline_pid(rig: &RigConfig) -> Option<(String, PidConfig)> {
    let u = ultimate(rig, STUDY_MAX_GAIN)?;
    let g = zn_table(&u)[2].1;
    Some((
        format!(
            "PID (Ziegler–Nichols, K_cr {:.2} kg, P_cr {:.2e} s)",
            u.kcr, u.pcr
        ),
        PidConfig {
            kp: g.kp,
            ki: g.ki,
            kd: g.kd,
            ..rig_pid(rig)
        },
    ))
}

fn rig_pid(rig: &RigConfig) -> PidConfig {
    match &rig.controller {
        mrtune::config::ControllerConfig::Pid(p) => *p,
        _ => PidConfig::default(),
    }
}

pub fn run(a: Args) -> CliResult {
    if !(a.max_gain.is_finite() && a.max_gain > 0.0) {
        return Err(input(anyhow!("--max-gain {}: must be > 0", a.max_gain)));
    }
    let rig = match &a.config {
        Some(p) => load_rig(p)?,
        None => RigConfig::default(),
    };
    let dt = rig.simulation.dt_s;
    println!(
        "Ziegler–Nichols second method on the ideal-actuator model (spec §4.3): P-only feedback of each\nmount's acceleration to an ideal force actuator, with the one-step delay of dt = {dt:e} s.\n"
    );
    match ultimate(&rig, a.max_gain) {
        None => {
            println!(
                "No finite critical gain: the loop is stable for every Kp up to {} kg, so the second\nmethod has nothing to work with. Tune with the GA (`mrtune tune`).",
                a.max_gain
            );
        }
        Some(u) => {
            println!(
                "K_cr = {:.4} kg, P_cr = {:.4e} s ({:.2} steps)\n",
                u.kcr,
                u.pcr,
                u.pcr / dt
            );
            println!("| controller | Kp [kg] | Ki [N·s/m] | Kd [kg·s] |\n|---|---:|---:|---:|");
            for (name, g) in zn_table(&u) {
                println!("| {name} | {:.4} | {:.4} | {:.6e} |", g.kp, g.ki, g.kd);
            }
            println!(
                "\nCaveat (spec §4.3): in continuous time this loop is stable for every Kp ≥ 0; the critical\ngain above exists only because of the one-step sampling delay, and its period of about two\nsteps is the sample rate's, not the mount's. The ZN gains are therefore artefacts of dt\n(halve dt and K_cr stays while P_cr halves), and semi-active clipping could never go\nunstable anyway. Use them as a baseline only; GA tuning is the primary method."
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}
