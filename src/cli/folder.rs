//! The results folder, the one module that knows it: the names of the files a run writes,
//! the exclusive lock one run holds for its whole life, the list of what `--force` clears
//! (and nothing else), `run.json` and the `results/latest` link. `tune`, `status`,
//! `report` and `verify` reach the folder through it.

use std::fs;
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};

use anyhow::{anyhow, Context};

use super::util::write_atomic;
use super::{input, io, Failure};

/// The lock file inside a results folder; it holds the pid of the run that owns the folder.
pub const LOCK: &str = ".mrtune.lock";

/// An exclusive lock (`flock`) on a results folder, held until dropped, and released by the
/// kernel when the process dies, however it dies.
pub struct FolderLock {
    _file: fs::File,
}

impl FolderLock {
    /// Takes the folder's lock, or fails with exit 2 naming the pid that holds it.
    pub fn acquire(dir: &Path) -> Result<FolderLock, Failure> {
        let path = dir.join(LOCK);
        let mut f = fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .with_context(|| format!("cannot open {}", path.display()))
            .map_err(io)?;
        match f.try_lock() {
            Ok(()) => {}
            Err(fs::TryLockError::WouldBlock) => {
                let mut pid = String::new();
                let _ = f.read_to_string(&mut pid);
                let pid = pid.trim();
                return Err(input(anyhow!(
                    "{} is in use by another mrtune run{}; wait for it to finish or stop it",
                    dir.display(),
                    if pid.is_empty() {
                        String::new()
                    } else {
                        format!(" (pid {pid})")
                    }
                )));
            }
            Err(fs::TryLockError::Error(e)) => {
                return Err(io(
                    anyhow::Error::new(e).context(format!("cannot lock {}", path.display()))
                ))
            }
        }
        let mut write = || -> std::io::Result<()> {
            f.set_len(0)?;
            f.rewind()?;
            writeln!(f, "{}", std::process::id())?;
            f.flush()
        };
        write()
            .with_context(|| format!("cannot write {}", path.display()))
            .map_err(io)?;
        Ok(FolderLock { _file: f })
    }
}

/// File names inside a results folder.
pub const RESOLVED: &str = "config.resolved.toml";
pub const CHECKPOINT: &str = "checkpoint.bin";
/// The checkpoints' evaluation cache, appended to at each checkpoint (`ga::checkpoint`).
pub const CACHE_LOG: &str = "checkpoint.cache";
pub const HISTORY: &str = "history.csv";
pub const EVALUATIONS: &str = "evaluations.jsonl";
pub const BEST: &str = "best.json";
pub const SUMMARY: &str = "summary.md";
/// Wall-clock facts of the run (start, end, wall time, status): the one file that depends on
/// the clock, kept out of the reproducible files.
pub const RUN: &str = "run.json";
/// The self-contained HTML report.
pub const REPORT: &str = "report.html";
/// The Pareto set of a multi-objective run, as JSON and as CSV.
pub const PARETO_JSON: &str = "pareto.json";
pub const PARETO_CSV: &str = "pareto.csv";

/// Writes `run.json` (ignoring a failure: it is information, not a result).
pub fn write_run_info(
    dir: &Path,
    status: &str,
    termination: Option<&str>,
    wall_s: f64,
    threads: usize,
    ranks: usize,
) {
    let v = serde_json::json!({
        "status": status,
        "termination": termination,
        "wall_time_s": wall_s,
        "updated": humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string(),
        "mrtune_version": env!("CARGO_PKG_VERSION"),
        "threads": threads,
        "ranks": ranks,
        "pid": std::process::id(),
    });
    let _ = write_atomic(&dir.join(RUN), format!("{v:#}\n").as_bytes());
}

/// Points `results/latest` at a new default results folder (Unix; atomic via rename).
pub fn link_latest(dir: &Path) {
    #[cfg(unix)]
    if let (Some(parent), Some(name)) = (dir.parent(), dir.file_name()) {
        let tmp = parent.join(format!(".latest.tmp{}", std::process::id()));
        let _ = fs::remove_file(&tmp);
        if std::os::unix::fs::symlink(name, &tmp).is_ok()
            && fs::rename(&tmp, parent.join("latest")).is_err()
        {
            let _ = fs::remove_file(&tmp);
        }
    }
}

/// Whether `name` is a file that a `tune` run writes into its folder (including the temporary
/// files of an interrupted atomic write).
pub fn is_run_file(name: &str) -> bool {
    const FIXED: &[&str] = &[
        RESOLVED,
        CHECKPOINT,
        CACHE_LOG,
        HISTORY,
        EVALUATIONS,
        BEST,
        SUMMARY,
        RUN,
        "sweep.csv",
        "convergence.png",
        "reductions.png",
        "convergence.svg",
        "reductions.svg",
        REPORT,
        "sensitivity.json",
        PARETO_JSON,
        PARETO_CSV,
        "pareto.png",
        "pareto.svg",
    ];
    if FIXED.contains(&name) {
        return true;
    }
    let plot = |ext: &str| {
        name.strip_suffix(ext)
            .is_some_and(|stem| stem.starts_with("time_") || stem.starts_with("sweep"))
    };
    if plot(".png") || plot(".svg") {
        return true;
    }
    // `.NAME.tmpPID` left by a write that was killed half-way
    name.strip_prefix('.')
        .and_then(|n| n.rsplit_once(".tmp"))
        .is_some_and(|(base, pid)| {
            !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit()) && is_run_file(base)
        })
}

/// The entries of `dir` other than its lock file.
pub fn entries(dir: &Path) -> Result<Vec<PathBuf>, Failure> {
    let rd = fs::read_dir(dir)
        .with_context(|| format!("cannot read {}", dir.display()))
        .map_err(input)?;
    let mut out = Vec::new();
    for e in rd {
        let e = e.map_err(io)?;
        if e.file_name() != LOCK {
            out.push(e.path());
        }
    }
    out.sort();
    Ok(out)
}

/// Removes every file a previous run wrote into `dir` (and nothing else); returns how many.
pub fn clear_run_files(dir: &Path) -> Result<usize, Failure> {
    let mut n = 0;
    for p in entries(dir)? {
        let name = p.file_name().map(|n| n.to_string_lossy().into_owned());
        if name.as_deref().is_some_and(is_run_file) && p.is_file() {
            fs::remove_file(&p)
                .with_context(|| format!("cannot remove {}", p.display()))
                .map_err(io)?;
            n += 1;
        }
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_files_are_recognised_and_user_files_are_not() {
        for f in [
            "best.json",
            "checkpoint.bin",
            "time_5Hz.png",
            "time_10Hz.svg",
            ".best.json.tmp1234",
            "sweep.png",
        ] {
            assert!(is_run_file(f), "{f}");
        }
        for f in [
            "notes.txt",
            "best.json.bak",
            ".best.json.tmp",
            "my.png",
            ".x.tmp12",
        ] {
            assert!(!is_run_file(f), "{f}");
        }
    }
}
