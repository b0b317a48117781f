//! `mrtune status DIR`: where a run stands, from its files alone, without touching its lock
//! or any file: generation, evaluations, best J and genes, whether it is running, and an ETA.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::SystemTime;

use anyhow::{anyhow, Context};

use super::folder::LOCK;
use super::folder::{EVALUATIONS, HISTORY, RESOLVED, RUN};
use super::util::read_text;
use super::{input, CliResult};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// A results folder (written by `mrtune tune`).
    dir: PathBuf,
}

/// The pid in the folder's lock file, if that process is alive and is an mrtune.
fn owner(dir: &Path) -> Option<u32> {
    let pid: u32 = std::fs::read_to_string(dir.join(LOCK))
        .ok()?
        .trim()
        .parse()
        .ok()?;
    let cmd = std::fs::read(format!("/proc/{pid}/cmdline")).ok()?;
    String::from_utf8_lossy(&cmd)
        .contains("mrtune")
        .then_some(pid)
}

fn modified(p: &Path) -> Option<SystemTime> {
    std::fs::metadata(p).and_then(|m| m.modified()).ok()
}

pub fn run(a: Args) -> CliResult {
    let dir = &a.dir;
    if !dir.join(RESOLVED).exists() {
        if dir.join(super::folder::LOCK).exists() {
            // `tune` locks the folder before it writes the resolved config
            println!(
                "{}: starting (locked by a run that has not written {RESOLVED} yet)",
                dir.display()
            );
            return Ok(std::process::ExitCode::SUCCESS);
        }
        return Err(input(anyhow!(
            "{} is not a results folder (no {RESOLVED})",
            dir.display()
        )));
    }
    let resolved: toml::Value = toml::from_str(&read_text(&dir.join(RESOLVED))?)
        .with_context(|| format!("invalid {}", dir.join(RESOLVED).display()))
        .map_err(input)?;
    let limit = |key: &str| {
        resolved
            .get("ga")
            .and_then(|g| g.get("termination"))
            .and_then(|t| t.get(key))
            .cloned()
    };
    let max_gen = limit("max_generations").and_then(|v| v.as_integer());
    let max_evals = limit("max_evaluations").and_then(|v| v.as_integer());
    let history = std::fs::read_to_string(dir.join(HISTORY)).unwrap_or_default();
    let last: Option<Vec<String>> = history
        .lines()
        .skip(1)
        .last()
        .map(|l| l.split(',').map(String::from).collect());
    let run: Option<serde_json::Value> = std::fs::read_to_string(dir.join(RUN))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok());
    let live = owner(dir);
    let state = match (&live, &run) {
        (Some(pid), _) => format!("running (pid {pid})"),
        (None, Some(r)) if r["status"] == "finished" => format!(
            "finished: {} ({:.1} s wall)",
            r["termination"].as_str().unwrap_or("?"),
            r["wall_time_s"].as_f64().unwrap_or(f64::NAN)
        ),
        (None, Some(r)) if r["status"] == "interrupted" => {
            "interrupted by a signal; continue with `mrtune tune --resume`".into()
        }
        _ => "not running, not finished (killed?); continue with `mrtune tune --resume`".into(),
    };
    println!("{}: {state}", dir.display());
    let Some(row) = last else {
        println!("no generation finished yet");
        return Ok(ExitCode::SUCCESS);
    };
    let gen: u64 = row[0].parse().unwrap_or(0);
    let evals: u64 = row[1].parse().unwrap_or(0);
    let best: f64 = row[3].parse().unwrap_or(f64::NAN);
    println!(
        "generation {}{}, evaluations {evals}{}, best J = {best:.6}",
        gen + 1,
        max_gen.map_or(String::new(), |m| format!(" of {m}")),
        max_evals.map_or(String::new(), |m| format!(" of {m}")),
    );
    print_best_genes(dir, gen);
    // ETA from the files' times: the rate so far against whichever budget ends first
    let max_time =
        limit("max_time_s").and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)));
    if live.is_some() {
        if let (Some(t0), Some(t1)) = (modified(&dir.join(RESOLVED)), modified(&dir.join(HISTORY)))
        {
            if let Ok(spent) = t1.duration_since(t0) {
                let spent = spent.as_secs_f64();
                if let Some((left, basis)) =
                    eta(spent, gen + 1, evals, max_gen, max_evals, max_time)
                {
                    println!(
                        "ETA about {} ({basis}; history.csv lags by up to `checkpoint_every` generations)",
                        humantime::format_duration(std::time::Duration::from_secs(left.round() as u64)),
                    );
                }
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// The best feasible individual logged up to generation `gen` (one consistent snapshot:
/// the log runs ahead of history.csv, which is written with the checkpoints).
fn print_best_genes(dir: &Path, gen: u64) {
    // the polish's individuals are not logged
    let mut best_line: Option<serde_json::Value> = None;
    if let Ok(text) = std::fs::read_to_string(dir.join(EVALUATIONS)) {
        for l in text.lines() {
            let Ok(v) = serde_json::from_str::<serde_json::Value>(l) else {
                continue; // a line being written
            };
            // one consistent snapshot: the log runs ahead of history.csv, which is written
            // with the checkpoints
            if v["feasible"] != true || v["generation"].as_u64().is_some_and(|g| g > gen) {
                continue;
            }
            let c = v["cost"].as_f64().unwrap_or(f64::INFINITY);
            if best_line
                .as_ref()
                .is_none_or(|b| c < b["cost"].as_f64().unwrap_or(f64::INFINITY))
            {
                best_line = Some(v);
            }
        }
    }
    if let Some(b) = best_line {
        if let Some(genes) = b["genes"].as_object() {
            let list: Vec<String> = genes
                .iter()
                .map(|(k, v)| {
                    format!(
                        "{k} = {}",
                        v.as_f64().map_or(v.to_string(), |x| format!("{x:.6}"))
                    )
                })
                .collect();
            println!(
                "best genes (generation {}): {}",
                b["generation"]
                    .as_u64()
                    .map_or("?".into(), |g| (g + 1).to_string()),
                list.join(", ")
            );
        }
    }
}

/// Seconds left and how they were found, from the time `spent` on `gens` generations and
/// `evals` evaluations, against each budget the run has (the first one reached ends it).
fn eta(
    spent: f64,
    gens: u64,
    evals: u64,
    max_gen: Option<i64>,
    max_evals: Option<i64>,
    max_time: Option<f64>,
) -> Option<(f64, String)> {
    let mut best: Option<(f64, String)> = None;
    let mut offer = |left: f64, basis: String| {
        if left.is_finite() && best.as_ref().is_none_or(|(b, _)| left < *b) {
            best = Some((left.max(0.0), basis));
        }
    };
    if let Some(m) = max_gen.filter(|_| gens > 0) {
        let per = spent / gens as f64;
        offer(
            (m as f64 - gens as f64) * per,
            format!("{per:.2} s per generation, {m} generations"),
        );
    }
    if let Some(m) = max_evals.filter(|_| evals > 0) {
        let per = spent / evals as f64;
        offer(
            (m as f64 - evals as f64) * per,
            format!("{:.1} evaluations per second, {m} evaluations", 1.0 / per),
        );
    }
    if let Some(t) = max_time {
        offer(t - spent, format!("the {t} s time budget"));
    }
    best
}

#[cfg(test)]
mod tests {
    use super::eta;

    #[test]
    fn the_eta_follows_the_budget_that_ends_first() {
        // 10 s for 5 generations and 100 evaluations
        let (s, why) = eta(10.0, 5, 100, Some(20), None, None).unwrap();
        assert_eq!((s, why.contains("generation")), (30.0, true));
        let (s, why) = eta(10.0, 5, 100, None, Some(400), None).unwrap();
        assert_eq!((s, why.contains("evaluations")), (30.0, true));
        let (s, _) = eta(10.0, 5, 100, Some(20), Some(150), Some(100.0)).unwrap();
        assert_eq!(s, 5.0);
        assert!(eta(10.0, 5, 100, None, None, None).is_none());
    }
}
