//! Checkpoint format: the whole engine state, versioned and checksummed.
//!
//! ```text
//! bytes 0..12   magic  "MRTUNE-CKPT\0"
//! bytes 12..16  format version, u32 little-endian
//! bytes 16..24  payload length, u64 little-endian
//! bytes 24..56  SHA-256 of the payload
//! bytes 56..    payload: CBOR of { config, genes, fingerprint, state }
//! ```
//! CBOR keeps every f64 exact (NaN and infinities included). A truncated, corrupt or
//! version-mismatched file is an error, never a silent fresh start.

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use thiserror::Error;

use super::engine::Engine;
use super::genes::GeneSet;
use super::settings::GaConfig;
use super::state::GaState;

/// Leading bytes of every checkpoint.
pub const MAGIC: &[u8; 12] = b"MRTUNE-CKPT\0";
/// Current format version.
pub const VERSION: u32 = 1;
const HEADER: usize = 12 + 4 + 8 + 32;

/// Why a checkpoint cannot be used.
#[derive(Debug, Error, PartialEq)]
pub enum CheckpointError {
    #[error("not an mrtune checkpoint (bad magic bytes)")]
    BadMagic,
    #[error("checkpoint is truncated: {got} bytes, expected {expected}")]
    Truncated { got: usize, expected: usize },
    #[error("checkpoint format version {found}, this mrtune reads version {expected}")]
    Version { found: u32, expected: u32 },
    #[error("checkpoint is corrupt (checksum mismatch)")]
    Checksum,
    #[error("checkpoint payload cannot be decoded: {0}")]
    Decode(String),
    #[error("checkpoint belongs to another problem (genes or objective differ)")]
    ProblemMismatch,
    #[error("checkpoint state is inconsistent: {0}")]
    Invalid(String),
}

#[derive(Serialize, Deserialize)]
struct Payload {
    config: GaConfig,
    genes: GeneSet,
    fingerprint: String,
    state: GaState,
}

/// Serialises the engine with the problem's fingerprint.
pub fn to_bytes(engine: &Engine, fingerprint: &str) -> Vec<u8> {
    let payload = Payload {
        config: engine.config.clone(),
        genes: engine.genes.clone(),
        fingerprint: fingerprint.to_string(),
        state: engine.snapshot(),
    };
    let mut body = Vec::new();
    ciborium::into_writer(&payload, &mut body).expect("CBOR encoding to memory cannot fail");
    let mut out = Vec::with_capacity(HEADER + body.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    out.extend_from_slice(&(body.len() as u64).to_le_bytes());
    out.extend_from_slice(&Sha256::digest(&body));
    out.extend_from_slice(&body);
    out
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

/// Restores an engine; `fingerprint` must match the one it was saved with.
pub fn from_bytes(bytes: &[u8], fingerprint: &str) -> Result<Engine, CheckpointError> {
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
    if version != VERSION {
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
    Engine::from_state(p.config, p.genes, p.state)
        .map_err(|e| CheckpointError::Invalid(e.to_string()))
}
