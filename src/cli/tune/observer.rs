//! The run's observer: progress bar and log lines, `history.csv`, `evaluations.jsonl`,
//! `best.json` and the checkpoint, each written atomically as generations complete.

use std::fs;
use std::io::{BufRead, BufWriter, Write};
use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::Context;
use indicatif::ProgressBar;

use crate::cli::folder::*;
use crate::cli::util::{append_at, write_atomic};
use crate::cli::{input, io, Failure};
use mrtune::ga::{checkpoint, Control, Engine, GenerationStats, Observer, Timing};

/// Whether `history.csv` has the hypervolume column: a multi-objective run adds the
/// hypervolume of its front (NaN for the other algorithms).
fn has_hypervolume(stats: &[GenerationStats]) -> bool {
    stats.iter().any(|h| !h.hypervolume.is_nan())
}

/// `history.csv`'s rows for `stats`, with or without the hypervolume column.
fn history_rows(stats: &[GenerationStats], hv: bool) -> String {
    let mut s = String::new();
    for h in stats {
        s.push_str(&format!(
            "{},{},{},{:e},{:e},{:e},{:e},{:e},{},{:e},{}",
            h.generation,
            h.evaluations,
            h.cache_hits,
            h.best_cost,
            h.gen_best,
            h.mean,
            h.median,
            h.worst,
            h.feasible,
            h.diversity,
            h.reseeded
        ));
        if hv {
            s.push_str(&format!(",{:e}", h.hypervolume));
        }
        s.push('\n');
    }
    s
}

/// The whole of `history.csv`.
pub(crate) fn history_csv(stats: &[GenerationStats]) -> String {
    let hv = has_hypervolume(stats);
    let mut s = String::from(
        "generation,evaluations,cache_hits,best_cost,gen_best,mean,median,worst,feasible,diversity,reseeded",
    );
    s.push_str(if hv { ",hypervolume\n" } else { "\n" });
    s.push_str(&history_rows(stats, hv));
    s
}

/// Whether the file at `path` holds at least `len` bytes (a file this run appends to, which
/// something else may have removed or cut).
fn holds(path: &Path, len: u64) -> bool {
    fs::metadata(path).is_ok_and(|m| m.len() >= len)
}

/// How much of `history.csv` this run has written: its length, its rows and whether it has
/// the hypervolume column (none before the first save, which writes the whole file).
#[derive(Default)]
pub(crate) struct HistoryFile {
    bytes: u64,
    rows: usize,
    hv: bool,
}

/// Keeps only the lines of generations ≤ `last` (after a resume).
pub(crate) fn truncate_evaluations(path: &Path, last: Option<u64>) -> Result<(), Failure> {
    if !path.exists() {
        return Ok(());
    }
    let f = fs::File::open(path)
        .with_context(|| format!("cannot read {}", path.display()))
        .map_err(input)?;
    let mut keep = String::new();
    for line in std::io::BufReader::new(f).lines() {
        let line = line.map_err(io)?;
        let g = serde_json::from_str::<serde_json::Value>(&line)
            .ok()
            .and_then(|v| v["generation"].as_u64());
        if let (Some(g), Some(l)) = (g, last) {
            if g <= l {
                keep.push_str(&line);
                keep.push('\n');
            }
        }
    }
    write_atomic(path, keep.as_bytes())
}

pub(crate) struct RunObserver<'a> {
    pub(crate) dir: &'a Path,
    pub(crate) fingerprint: String,
    pub(crate) every: u64,
    pub(crate) names: Vec<String>,
    pub(crate) units: Vec<String>,
    pub(crate) free: Vec<bool>,
    pub(crate) bar: Option<ProgressBar>,
    /// The bar counts evaluations (a run bounded by evaluations only), not generations.
    pub(crate) bar_in_evaluations: bool,
    pub(crate) last_log: Instant,
    pub(crate) evals: BufWriter<fs::File>,
    /// The checkpoints' cache log as far as it is written.
    pub(crate) log: checkpoint::CacheLog,
    /// `history.csv` as far as it is written.
    pub(crate) history: HistoryFile,
    pub(crate) error: Option<Failure>,
}

impl RunObserver<'_> {
    pub(crate) fn save(&mut self, engine: &Engine) -> Result<(), Failure> {
        self.evals.flush().map_err(io)?;
        self.save_history(&engine.state.history)?;
        // the cache's new insertions onto the log first (synced), then the checkpoint that
        // marks them: a save killed between the two leaves the last checkpoint whole, and the
        // bytes past its mark are dropped by the next append
        let lp = self.dir.join(CACHE_LOG);
        if !self.log.is_empty() && !holds(&lp, self.log.len()) {
            // the log was removed or cut under the running process: the engine holds all of
            // it, so it starts again, whole
            self.log = checkpoint::CacheLog::default();
        }
        let mut saved = checkpoint::save(engine, &self.fingerprint, &mut self.log);
        if let Err(e) = append_at(&lp, saved.at, &saved.append) {
            if saved.at == 0 {
                return Err(e);
            }
            // the same, removed between the check and the write
            self.log = checkpoint::CacheLog::default();
            saved = checkpoint::save(engine, &self.fingerprint, &mut self.log);
            append_at(&lp, saved.at, &saved.append)?;
        }
        write_atomic(&self.dir.join(CHECKPOINT), &saved.checkpoint)
    }

    /// `history.csv` as of `h`: the rows since the last save appended, so that a save costs
    /// its own generations, not the run's; the whole file, atomically, at the first save of
    /// this process (after a resume that drops rows past the checkpoint) and when the
    /// hypervolume column appears.
    fn save_history(&mut self, h: &[GenerationStats]) -> Result<(), Failure> {
        let path = self.dir.join(HISTORY);
        let new = &h[self.history.rows.min(h.len())..];
        let hv = self.history.hv || has_hypervolume(new);
        let whole = self.history.bytes == 0
            || hv != self.history.hv
            || self.history.rows > h.len()
            || !holds(&path, self.history.bytes);
        if !whole {
            if new.is_empty() {
                return Ok(());
            }
            let text = history_rows(new, hv);
            if append_at(&path, self.history.bytes, text.as_bytes()).is_ok() {
                self.history.bytes += text.len() as u64;
                self.history.rows = h.len();
                return Ok(());
            }
        }
        // the whole file; also where it was removed or cut under the run (and an append
        // failed: a real write error fails here too, and is reported)
        let text = history_csv(h);
        write_atomic(&path, text.as_bytes())?;
        self.history = HistoryFile {
            bytes: text.len() as u64,
            rows: h.len(),
            hv,
        };
        Ok(())
    }

    pub(crate) fn line(&self, s: &GenerationStats, engine: &Engine, t: &Timing) -> String {
        let best = engine.best();
        let red = best
            .map(|b| {
                let r = &b.eval.report;
                let g = |k: &str| r.get(&format!("mean.rms_reduction_pct.{k}")).copied();
                match (g("bounce"), g("pitch"), g("roll")) {
                    (Some(z), Some(p), Some(q)) => format!("RMS↓ {z:.1}/{p:.1}/{q:.1} %"),
                    // an external objective: its own metrics, the first few by name
                    _ => r
                        .iter()
                        .take(3)
                        .map(|(k, v)| format!("{k} {v:.5}"))
                        .collect::<Vec<_>>()
                        .join(", "),
                }
            })
            .unwrap_or_default();
        // a long genome would fill the terminal: the first few genes, then a count
        const SHOWN: usize = 6;
        let genes = best
            .map(|b| {
                let all: Vec<String> = self
                    .names
                    .iter()
                    .zip(&self.units)
                    .zip(&b.genes)
                    .zip(&self.free)
                    .filter(|(_, free)| **free)
                    .map(|(((n, u), v), _)| format!("{n} = {v:.5} {u}"))
                    .collect();
                let more = all.len().saturating_sub(SHOWN);
                let mut text = all.into_iter().take(SHOWN).collect::<Vec<_>>().join(", ");
                if more > 0 {
                    text.push_str(&format!(", … {more} more in evaluations.jsonl"));
                }
                text
            })
            .unwrap_or_default();
        format!(
            "gen {} evals {} ({:.0}/s, cache {}) best J = {}{} {red} [{genes}]",
            s.generation,
            s.evaluations,
            t.evals_per_s,
            s.cache_hits,
            crate::cli::util::num(s.best_cost, 5),
            match (
                best.is_some_and(|b| !b.eval.is_feasible()),
                engine.state.best_island
            ) {
                (true, _) => " (infeasible)".to_string(),
                (false, Some(k)) => format!(" (island {k})"),
                (false, None) => String::new(),
            },
        )
    }
}

impl Observer for RunObserver<'_> {
    fn on_generation(&mut self, s: &GenerationStats, engine: &Engine, t: &Timing) -> Control {
        let g = s.generation;
        let mut write = || -> std::io::Result<()> {
            for (i, (x, e)) in engine
                .state
                .genomes
                .iter()
                .zip(&engine.state.evals)
                .enumerate()
            {
                let genes: serde_json::Map<String, serde_json::Value> = self
                    .names
                    .iter()
                    .cloned()
                    .zip(x.iter().map(|v| serde_json::json!(v)))
                    .collect();
                let row = serde_json::json!({
                    "generation": g, "index": i, "genes": genes, "cost": e.cost,
                    "violation": e.violation, "feasible": e.is_feasible(),
                    "failure": e.failure, "metrics": e.report,
                });
                writeln!(self.evals, "{row}")?;
            }
            Ok(())
        };
        if let Err(e) = write() {
            self.error = Some(io(
                anyhow::Error::new(e).context(format!("writing {EVALUATIONS}"))
            ));
            return Control::Stop;
        }
        if (g + 1).is_multiple_of(self.every.max(1)) {
            if let Err(e) = self.save(engine) {
                self.error = Some(e);
                return Control::Stop;
            }
        }
        let line = self.line(s, engine, t);
        match &self.bar {
            Some(b) => {
                b.set_position(if self.bar_in_evaluations {
                    engine.state.evaluations
                } else {
                    g + 1
                });
                b.set_message(line);
            }
            None => {
                if self.last_log.elapsed() >= Duration::from_secs(2) || g == 0 {
                    say!("[{:>8.1}s] {line}", t.elapsed.as_secs_f64());
                    self.last_log = Instant::now();
                }
            }
        }
        Control::Continue
    }

    fn on_event(&mut self, e: &mrtune::ga::Event) {
        let msg = e.to_string();
        match &self.bar {
            Some(b) => b.println(msg),
            None => say!("{msg}"),
        }
    }
}
