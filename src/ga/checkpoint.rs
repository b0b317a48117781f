//! Checkpoint format: the whole engine state, versioned and checksummed.
//!
//! ```text
//! bytes 0..12   magic  "MRTUNE-CKPT\0"
//! bytes 12..16  format version, u32 little-endian
//! bytes 16..24  payload length, u64 little-endian
//! bytes 24..56  SHA-256 of the payload
//! bytes 56..    payload: CBOR of { config, genes, fingerprint, state, log }
//! ```
//! CBOR keeps every f64 exact (NaN and infinities included). A truncated, corrupt or
//! version-mismatched file is an error, never a silent fresh start.
//!
//! The evaluation cache and the history are most of a run's state and grow with it (16.6 MB
//! of cache after the 20 000 evaluations of `configs/fuzzy_pid.toml`; about 250 bytes of
//! history per generation), so written whole at every checkpoint they made checkpointing
//! quadratic in the run's length. [`save`] therefore keeps both in a separate append-only
//! *cache log* and puts in the checkpoint only a [`LogMark`]: how many bytes of the log
//! belong to it, their SHA-256, the cache's insertion count and the history's length. Each
//! save appends the cache's insertions and the history's rows since the last one; [`resume`]
//! replays the marked prefix through the same insertions, so the cache, its order and its
//! evictions are exactly the saved run's, and the history too. Anything in the log past the
//! mark (a save killed between its two writes) is not the checkpoint's and is dropped.
//!
//! ```text
//! cache log:    magic "MRTUNE-CLOG\0", u32 version, then records of
//!               u64 length (little-endian) + CBOR of
//!               { reset, inserted, entries: [(genome, evaluation)], history: [row] }
//! ```
//! Each record also holds the cache's insertion count after it. A `reset` record empties the
//! cache before its entries: the first record of a log, and
//! any record written after more insertions than the cache holds (its evictions are then
//! beyond the log's reach, so the record carries the whole cache).
//!
//! [`to_bytes`] and [`from_bytes`] keep the self-contained form, the cache inline (`log`
//! empty); format version 1 files, which are all of that form, still read.

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use thiserror::Error;

use super::core::Evaluation;
use super::engine::Engine;
use super::genes::GeneSet;
use super::settings::GaConfig;
use super::state::{GaState, GenerationStats};

/// Leading bytes of every checkpoint.
pub const MAGIC: &[u8; 12] = b"MRTUNE-CKPT\0";
/// Current format version (2: the cache may live in a cache log).
pub const VERSION: u32 = 2;
/// The oldest version this mrtune reads.
const OLDEST: u32 = 1;
const HEADER: usize = 12 + 4 + 8 + 32;
/// Leading bytes of a cache log, and its format version.
pub const LOG_MAGIC: &[u8; 12] = b"MRTUNE-CLOG\0";
const LOG_VERSION: u32 = 1;
const LOG_HEADER: usize = 12 + 4;

/// Why a checkpoint cannot be used.
#[derive(Debug, Error, PartialEq)]
pub enum CheckpointError {
    #[error("not an mrtune checkpoint (bad magic bytes)")]
    BadMagic,
    #[error("checkpoint is truncated: {got} bytes, expected {expected}")]
    Truncated { got: usize, expected: usize },
    #[error(
        "checkpoint format version {found}, this mrtune reads versions {OLDEST} to {expected}"
    )]
    Version { found: u32, expected: u32 },
    #[error("checkpoint is corrupt (checksum mismatch)")]
    Checksum,
    #[error("checkpoint payload cannot be decoded: {0}")]
    Decode(String),
    #[error("checkpoint belongs to another problem (genes or objective differ)")]
    ProblemMismatch,
    #[error("checkpoint state is inconsistent: {0}")]
    Invalid(String),
    #[error("the checkpoint's cache log is missing")]
    LogMissing,
    #[error(
        "the checkpoint's cache log is truncated: {got} bytes, the checkpoint needs {expected}"
    )]
    LogTruncated { got: u64, expected: u64 },
    #[error("the checkpoint's cache log is corrupt ({0})")]
    LogCorrupt(String),
}

/// The part of the cache log a checkpoint holds: its first `bytes` bytes, whose SHA-256 is
/// `sha256`, which replayed make `inserted` insertions into the cache and give `history`
/// rows of the run's history.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LogMark {
    pub bytes: u64,
    pub inserted: u64,
    pub history: u64,
    pub sha256: [u8; 32],
}

#[derive(Serialize, Deserialize)]
struct Payload {
    config: GaConfig,
    genes: GeneSet,
    fingerprint: String,
    state: GaState,
    /// Where the cache is when not in `state` (version 2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    log: Option<LogMark>,
}

/// One record of the cache log, as written (borrowing the cache's evaluations).
#[derive(Serialize)]
struct RecordOut<'a> {
    reset: bool,
    /// The cache's insertion count after the record.
    inserted: u64,
    entries: Vec<(Vec<f64>, &'a Evaluation)>,
    /// The history's rows since the last record.
    history: &'a [GenerationStats],
}

/// One record of the cache log, as read.
#[derive(Deserialize)]
struct Record {
    reset: bool,
    inserted: u64,
    entries: Vec<(Vec<f64>, Evaluation)>,
    history: Vec<GenerationStats>,
}

/// A run's cache log as far as it has been written: its length, the insertions it covers
/// and the running SHA-256 of its bytes. A new one is empty: its first [`save`] writes the
/// log's header and the whole cache.
#[derive(Clone, Default)]
pub struct CacheLog {
    bytes: u64,
    inserted: u64,
    history: u64,
    hasher: Sha256,
}

impl CacheLog {
    /// The log's length in bytes: where the next [`Saved::append`] goes (anything in the
    /// file past it is not part of any checkpoint).
    pub fn len(&self) -> u64 {
        self.bytes
    }

    /// True before the first [`save`].
    pub fn is_empty(&self) -> bool {
        self.bytes == 0
    }
}

/// What [`save`] gives back: the bytes to write into the cache log at offset `at`, dropping
/// what the file holds past it (write and sync them first), then the checkpoint itself
/// (write it atomically).
pub struct Saved {
    pub at: u64,
    pub append: Vec<u8>,
    pub checkpoint: Vec<u8>,
}

fn encode(payload: &Payload) -> Vec<u8> {
    let mut body = Vec::new();
    ciborium::into_writer(payload, &mut body).expect("CBOR encoding to memory cannot fail");
    let mut out = Vec::with_capacity(HEADER + body.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    out.extend_from_slice(&(body.len() as u64).to_le_bytes());
    out.extend_from_slice(&Sha256::digest(&body));
    out.extend_from_slice(&body);
    out
}

/// A checkpoint with its cache and history in `log`: the cache's insertions and the history's
/// rows since the last save as the log's next record, and the state without either, marked
/// with the log's new length. Its cost grows with what the run did since the last save, not
/// with the run.
pub fn save(engine: &Engine, fingerprint: &str, log: &mut CacheLog) -> Saved {
    let at = log.bytes;
    let mut append = Vec::new();
    if log.bytes == 0 {
        append.extend_from_slice(LOG_MAGIC);
        append.extend_from_slice(&LOG_VERSION.to_le_bytes());
    }
    let held = engine.order.len() as u64;
    // a fresh log, more insertions than the cache holds, or a cache rolled back behind the
    // log (not done between saves today): the whole cache, after a reset
    let reset =
        log.bytes == 0 || engine.inserted < log.inserted || engine.inserted - log.inserted > held;
    let take = if reset {
        held
    } else {
        engine.inserted - log.inserted
    } as usize;
    let rows = &engine.state.history[(log.history as usize).min(engine.state.history.len())..];
    if take > 0 || reset || !rows.is_empty() {
        let entries = engine
            .order
            .iter()
            .skip(held as usize - take)
            .map(|k| {
                (
                    k.iter().map(|b| f64::from_bits(*b)).collect(),
                    &engine.cache[k],
                )
            })
            .collect();
        let mut body = Vec::new();
        let out = RecordOut {
            reset,
            inserted: engine.inserted,
            entries,
            history: rows,
        };
        ciborium::into_writer(&out, &mut body).expect("CBOR encoding to memory cannot fail");
        append.extend_from_slice(&(body.len() as u64).to_le_bytes());
        append.extend_from_slice(&body);
    }
    log.hasher.update(&append);
    log.bytes += append.len() as u64;
    log.inserted = engine.inserted;
    log.history = engine.state.history.len() as u64;
    let mark = LogMark {
        bytes: log.bytes,
        inserted: log.inserted,
        history: log.history,
        sha256: log.hasher.clone().finalize().into(),
    };
    let checkpoint = encode(&Payload {
        config: engine.config.clone(),
        genes: engine.genes.clone(),
        fingerprint: fingerprint.to_string(),
        state: engine.bare_snapshot(),
        log: Some(mark),
    });
    Saved {
        at,
        append,
        checkpoint,
    }
}

/// Serialises the engine with the problem's fingerprint, the cache inline (self-contained).
pub fn to_bytes(engine: &Engine, fingerprint: &str) -> Vec<u8> {
    encode(&Payload {
        config: engine.config.clone(),
        genes: engine.genes.clone(),
        fingerprint: fingerprint.to_string(),
        state: engine.snapshot(),
        log: None,
    })
}

/// The seed and GA settings a valid checkpoint was saved with (for saying why a checkpoint
/// does not match its run); `None` if the file cannot be read as a checkpoint.
pub fn saved_settings(bytes: &[u8]) -> Option<(u64, GaConfig)> {
    if bytes.len() < HEADER || &bytes[..12] != MAGIC {
        return None;
    }
    let p: Payload = ciborium::from_reader(&bytes[HEADER..]).ok()?;
    Some((p.state.seed, p.config))
}

/// Restores an engine from a self-contained checkpoint ([`to_bytes`]); `fingerprint` must
/// match the one it was saved with. A checkpoint whose cache is in a log needs [`resume`].
pub fn from_bytes(bytes: &[u8], fingerprint: &str) -> Result<Engine, CheckpointError> {
    resume(bytes, None, fingerprint).map(|(e, _)| e)
}

/// Restores an engine from a checkpoint and, where its cache is in a log, that log (the
/// whole file; what lies past the checkpoint's mark is ignored). Gives back the log as far
/// as the checkpoint holds it, to [`save`] on from: the caller drops the file's bytes past
/// [`CacheLog::len`] before appending. A self-contained checkpoint gives an empty log, which
/// the next save starts anew.
pub fn resume(
    bytes: &[u8],
    log: Option<&[u8]>,
    fingerprint: &str,
) -> Result<(Engine, CacheLog), CheckpointError> {
    if bytes.len() < 12 || &bytes[..12] != MAGIC {
        if bytes.len() < 12 && MAGIC.starts_with(bytes) {
            return Err(CheckpointError::Truncated {
                got: bytes.len(),
                expected: HEADER,
            });
        }
        return Err(CheckpointError::BadMagic);
    }
    if bytes.len() < HEADER {
        return Err(CheckpointError::Truncated {
            got: bytes.len(),
            expected: HEADER,
        });
    }
    let version = u32::from_le_bytes(bytes[12..16].try_into().unwrap());
    if !(OLDEST..=VERSION).contains(&version) {
        return Err(CheckpointError::Version {
            found: version,
            expected: VERSION,
        });
    }
    let len = u64::from_le_bytes(bytes[16..24].try_into().unwrap()) as usize;
    let expected = HEADER.saturating_add(len);
    if bytes.len() != expected {
        return Err(CheckpointError::Truncated {
            got: bytes.len(),
            expected,
        });
    }
    let body = &bytes[HEADER..];
    if Sha256::digest(body).as_slice() != &bytes[24..56] {
        return Err(CheckpointError::Checksum);
    }
    let p: Payload =
        ciborium::from_reader(body).map_err(|e| CheckpointError::Decode(e.to_string()))?;
    if p.fingerprint != fingerprint {
        return Err(CheckpointError::ProblemMismatch);
    }
    let n = p.state.genomes.len();
    // CMA-ES (and the local CMA-ES phase) changes its population on restarts and cuts its last
    // generation to the budget; the GA and SHADE keep theirs
    let shape_ok = match (&p.state.local, p.config.algorithm) {
        (Some(lp), _) => n >= 1 && n <= lp.cma.lambda,
        (None, super::Algorithm::Cmaes(_)) => n >= 1,
        _ => n == p.config.population,
    };
    if !shape_ok || p.state.genomes.iter().any(|g| g.len() != p.genes.len()) {
        return Err(CheckpointError::Invalid("population shape".into()));
    }
    if !(p.state.evals.is_empty() || p.state.evals.len() == n) {
        return Err(CheckpointError::Invalid("evaluation count".into()));
    }
    let Some(mark) = p.log else {
        let e = Engine::from_state(p.config, p.genes, p.state)
            .map_err(|e| CheckpointError::Invalid(e.to_string()))?;
        return Ok((e, CacheLog::default()));
    };
    if !p.state.cache.is_empty() || !p.state.history.is_empty() {
        return Err(CheckpointError::Invalid(
            "a cache or history both inline and in a log".into(),
        ));
    }
    let log = log.ok_or(CheckpointError::LogMissing)?;
    let prefix = usize::try_from(mark.bytes)
        .ok()
        .and_then(|m| log.get(..m))
        .ok_or(CheckpointError::LogTruncated {
            got: log.len() as u64,
            expected: mark.bytes,
        })?;
    let hasher = Sha256::new_with_prefix(prefix);
    if hasher.clone().finalize().as_slice() != mark.sha256 {
        return Err(CheckpointError::LogCorrupt("checksum mismatch".into()));
    }
    let mut e = Engine::from_state(p.config, p.genes, p.state)
        .map_err(|e| CheckpointError::Invalid(e.to_string()))?;
    replay(&mut e, prefix)?;
    if e.inserted != mark.inserted || e.state.history.len() as u64 != mark.history {
        return Err(CheckpointError::LogCorrupt(format!(
            "{} insertions and {} history rows replayed, the checkpoint counts {} and {}",
            e.inserted,
            e.state.history.len(),
            mark.inserted,
            mark.history
        )));
    }
    Ok((
        e,
        CacheLog {
            bytes: mark.bytes,
            inserted: mark.inserted,
            history: mark.history,
            hasher,
        },
    ))
}

/// Replays a cache log's records into `engine`'s cache (whose insertion count is then the
/// log's).
fn replay(engine: &mut Engine, log: &[u8]) -> Result<(), CheckpointError> {
    let bad = |why: &str| CheckpointError::LogCorrupt(why.into());
    if log.len() < LOG_HEADER || &log[..12] != LOG_MAGIC {
        return Err(bad("bad magic bytes"));
    }
    let version = u32::from_le_bytes(log[12..16].try_into().unwrap());
    if version != LOG_VERSION {
        return Err(bad(&format!(
            "format version {version}, expected {LOG_VERSION}"
        )));
    }
    let mut at = LOG_HEADER;
    let mut first = true;
    while at < log.len() {
        let len = log
            .get(at..at + 8)
            .map(|b| u64::from_le_bytes(b.try_into().unwrap()))
            .ok_or_else(|| bad("a record cut short"))?;
        let body = usize::try_from(len)
            .ok()
            .and_then(|n| log.get(at + 8..(at + 8).checked_add(n)?))
            .ok_or_else(|| bad("a record cut short"))?;
        let r: Record = ciborium::from_reader(body).map_err(|e| bad(&e.to_string()))?;
        if first && !r.reset {
            return Err(bad("the first record does not reset the cache"));
        }
        if r.reset {
            engine.clear_cache();
            // the insertions before a reset are gone from the log: the count is the record's
            engine.inserted = r.inserted.saturating_sub(r.entries.len() as u64);
        }
        for (g, ev) in r.entries {
            if g.len() != engine.genes.len() {
                return Err(bad("a genome of the wrong length"));
            }
            engine.remember(&g, ev);
        }
        engine.state.history.extend(r.history);
        if engine.inserted != r.inserted {
            return Err(bad(&format!(
                "a record replays to {} insertions, it counts {}",
                engine.inserted, r.inserted
            )));
        }
        at += 8 + body.len();
        first = false;
    }
    Ok(())
}
