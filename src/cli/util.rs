//! File helpers shared by the commands: reading configs with context, atomic writes that never
//! clobber a user's file.

use std::fs;
use std::io::Write;
use std::path::Path;

use anyhow::Context;

use super::{input, io, Failure};
use mrtune::config::{DamperConfig, RigConfig};

/// Reads a whole text file; a failure is bad input naming the file.
pub fn read_text(path: &Path) -> Result<String, Failure> {
    fs::read_to_string(path)
        .with_context(|| format!("cannot read {}", path.display()))
        .map_err(input)
}

/// What a results JSON file holds, from its `kind` field.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ResultKind {
    /// A `best.json` of the simulator objective (no `kind`), or a file that is not JSON at
    /// all (its loader then names the problem).
    GainSet,
    /// `kind: "external"`: the `best.json` of an external objective.
    External,
    /// `kind: "pareto"`: the `pareto.json` of a simulator objective.
    Pareto,
    /// `kind: "pareto-external"`: the `pareto.json` of an external objective.
    ExternalPareto,
}

/// Reads a results file's `kind` once, so that a command dispatches on it without parsing
/// the file for every possible kind.
pub fn result_kind(path: &Path) -> ResultKind {
    let v = read_text(path)
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok());
    match v.as_ref().and_then(|v| v["kind"].as_str()) {
        Some("external") => ResultKind::External,
        Some("pareto") => ResultKind::Pareto,
        Some("pareto-external") => ResultKind::ExternalPareto,
        _ => ResultKind::GainSet,
    }
}

/// Reads and validates a rig config file.
pub fn load_rig(path: &Path) -> Result<RigConfig, Failure> {
    let text = read_text(path)?;
    RigConfig::from_toml(&text)
        .with_context(|| format!("invalid rig config {}", path.display()))
        .map_err(input)
}

/// Reads and validates a damper model file.
pub fn load_damper(path: &Path) -> Result<DamperConfig, Failure> {
    let text = read_text(path)?;
    DamperConfig::from_toml(&text)
        .with_context(|| format!("invalid damper file {}", path.display()))
        .map_err(input)
}

/// Refuses to touch an existing file unless `force`.
pub fn ensure_new(path: &Path, force: bool) -> Result<(), Failure> {
    if path.exists() && !force {
        return Err(input(anyhow::anyhow!(
            "{} exists; refusing to overwrite it (pass --force)",
            path.display()
        )));
    }
    Ok(())
}

/// Writes `bytes` into `path` at offset `at`, dropping what the file held from there on
/// (creating it when `at` is 0), and syncs it: an append-only log whose tail past `at` is
/// not its owner's (`ga::checkpoint`'s cache log).
pub fn append_at(path: &Path, at: u64, bytes: &[u8]) -> Result<(), Failure> {
    use std::io::{Seek, SeekFrom};
    let res = (|| -> std::io::Result<()> {
        let mut f = fs::OpenOptions::new()
            .write(true)
            .create(at == 0)
            .truncate(false)
            .open(path)?;
        f.set_len(at)?;
        f.seek(SeekFrom::Start(at))?;
        f.write_all(bytes)?;
        f.sync_all()?;
        if at == 0 {
            if let Some(d) = path.parent().and_then(|d| fs::File::open(d).ok()) {
                let _ = d.sync_all();
            }
        }
        Ok(())
    })();
    res.with_context(|| format!("cannot write {}", path.display()))
        .map_err(io)
}

/// Writes `bytes` to `path` atomically: temp file in the same folder, fsync, rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), Failure> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into());
    let tmp = dir.join(format!(".{name}.tmp{}", std::process::id()));
    let res = (|| -> std::io::Result<()> {
        let mut f = fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        fs::rename(&tmp, path)?;
        if let Ok(d) = fs::File::open(dir) {
            let _ = d.sync_all();
        }
        Ok(())
    })();
    if res.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    res.with_context(|| format!("cannot write {}", path.display()))
        .map_err(io)
}

/// A cost or metric for people: fixed point with `digits` decimals in the everyday range,
/// scientific beyond it (a worker's J of −1e308 is 9 characters, not 309).
pub fn num(x: f64, digits: usize) -> String {
    if x.is_finite() && x != 0.0 && (x.abs() >= 1e7 || x.abs() < 1e-4) {
        format!("{x:.digits$e}")
    } else {
        format!("{x:.digits$}")
    }
}

/// A progress bar on a terminal's stderr for a step of `len` units (nothing when stderr is
/// not a terminal, so logs and pipes stay clean).
pub fn progress(len: u64, unit: &str) -> Option<indicatif::ProgressBar> {
    use std::io::IsTerminal;
    std::io::stderr().is_terminal().then(|| {
        let b = indicatif::ProgressBar::new(len);
        b.set_style(
            indicatif::ProgressStyle::with_template(&format!(
                "{{elapsed_precise}} [{{bar:28}}] {{percent}}% of {{human_len}} {unit}, ETA {{eta}}"
            ))
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        b
    })
}

/// A step of unknown length, announced on stderr: a spinner with the elapsed time on a
/// terminal, one line otherwise; dropping it says how long the step took.
pub struct Phase {
    bar: Option<indicatif::ProgressBar>,
    what: String,
    start: std::time::Instant,
}

/// Starts a [`Phase`].
pub fn phase(what: &str) -> Phase {
    use std::io::IsTerminal;
    let bar = std::io::stderr().is_terminal().then(|| {
        let b = indicatif::ProgressBar::new_spinner();
        b.set_style(
            indicatif::ProgressStyle::with_template("{spinner} [{elapsed_precise}] {msg}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_spinner()),
        );
        b.set_message(what.to_string());
        b.enable_steady_tick(std::time::Duration::from_millis(200));
        b
    });
    if bar.is_none() {
        eprintln!("{what} ...");
    }
    Phase {
        bar,
        what: what.to_string(),
        start: std::time::Instant::now(),
    }
}

impl Drop for Phase {
    fn drop(&mut self) {
        if let Some(b) = self.bar.take() {
            b.finish_and_clear();
        }
        eprintln!("{}: {:.1} s", self.what, self.start.elapsed().as_secs_f64());
    }
}
