//! Damper test data: the CSV format shared by `characterize` (writes it) and `fit` (reads it),
//! with validation that names the line of every bad row.
//!
//! Columns (header names are the units contract): `test_id`, `time_s`, `displacement_m`,
//! `velocity_m_s`, `acceleration_m_s2`, `current_a`, `force_n`. `velocity_m_s` and
//! `acceleration_m_s2` may be omitted; they are then derived from the displacement (see
//! [`derive_kinematics`]).

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// One sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    pub test: u32,
    pub t: f64,
    pub x: f64,
    pub v: f64,
    pub a: f64,
    pub current: f64,
    pub force: f64,
}

/// A validated dataset, samples in file order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Dataset {
    pub samples: Vec<Sample>,
    /// True when velocity and acceleration were derived from displacement.
    pub derived: bool,
}

/// A problem with a data file; `line` is 1-based and counts the header.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum DataError {
    #[error("header: missing column `{0}` (need test_id, time_s, displacement_m, current_a, force_n; velocity_m_s and acceleration_m_s2 optional)")]
    MissingColumn(String),
    #[error("line {line}: column `{column}`: {what}")]
    Bad {
        line: usize,
        column: String,
        what: String,
    },
    #[error("line {line}: time goes backwards in test {test} ({t} s after {prev} s)")]
    TimeBackwards {
        line: usize,
        test: u32,
        t: f64,
        prev: f64,
    },
    #[error("line {line}: row has {got} fields, the header has {expected}")]
    Width {
        line: usize,
        got: usize,
        expected: usize,
    },
    #[error("current {current} A (first at line {line}): only {count} samples on the {branch} branch, need at least {min}")]
    TooFew {
        current: f64,
        line: usize,
        branch: &'static str,
        count: usize,
        min: usize,
    },
    #[error("no data rows")]
    Empty,
    #[error("{0}")]
    Csv(String),
}

/// Column names, in the order `characterize` writes them.
pub const COLUMNS: [&str; 7] = [
    "test_id",
    "time_s",
    "displacement_m",
    "velocity_m_s",
    "acceleration_m_s2",
    "current_a",
    "force_n",
];

/// Minimum samples per current level and acceleration branch.
pub const MIN_SAMPLES: usize = 50;

/// Parses and validates CSV text. `cutoff_hz` is the smoothing cut-off used only when
/// velocity and acceleration must be derived.
pub fn parse_csv(text: &str, cutoff_hz: f64) -> Result<Dataset, DataError> {
    let mut rdr = csv::ReaderBuilder::new()
        .has_headers(true)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    let header = rdr
        .headers()
        .map_err(|e| DataError::Csv(e.to_string()))?
        .clone();
    let col = |name: &str| header.iter().position(|h| h == name);
    let need = |name: &str| col(name).ok_or_else(|| DataError::MissingColumn(name.into()));
    let (ci, ct, cx, cc, cf) = (
        need("test_id")?,
        need("time_s")?,
        need("displacement_m")?,
        need("current_a")?,
        need("force_n")?,
    );
    let (cv, ca) = (col("velocity_m_s"), col("acceleration_m_s2"));
    let derived = cv.is_none() || ca.is_none();
    let mut samples = Vec::new();
    let mut lines = Vec::new();
    for (k, rec) in rdr.records().enumerate() {
        let line = k + 2;
        let rec = rec.map_err(|e| DataError::Csv(format!("line {line}: {e}")))?;
        if rec.len() != header.len() {
            return Err(DataError::Width {
                line,
                got: rec.len(),
                expected: header.len(),
            });
        }
        let num = |c: usize| -> Result<f64, DataError> {
            let s = &rec[c];
            let v: f64 = s.parse().map_err(|_| DataError::Bad {
                line,
                column: header[c].to_string(),
                what: format!("{s:?} is not a number"),
            })?;
            if !v.is_finite() {
                return Err(DataError::Bad {
                    line,
                    column: header[c].to_string(),
                    what: format!("{s} is not finite"),
                });
            }
            Ok(v)
        };
        let test = rec[ci].parse::<u32>().map_err(|_| DataError::Bad {
            line,
            column: "test_id".into(),
            what: format!("{:?} is not a non-negative integer", &rec[ci]),
        })?;
        let current = num(cc)?;
        if current < 0.0 {
            return Err(DataError::Bad {
                line,
                column: "current_a".into(),
                what: format!("{current} < 0"),
            });
        }
        samples.push(Sample {
            test,
            t: num(ct)?,
            x: num(cx)?,
            v: cv.map(num).transpose()?.unwrap_or(0.0),
            a: ca.map(num).transpose()?.unwrap_or(0.0),
            current,
            force: num(cf)?,
        });
        lines.push(line);
    }
    if samples.is_empty() {
        return Err(DataError::Empty);
    }
    // monotone time within each test
    let mut last: std::collections::HashMap<u32, f64> = Default::default();
    for (s, &line) in samples.iter().zip(&lines) {
        if let Some(&prev) = last.get(&s.test) {
            if s.t <= prev {
                return Err(DataError::TimeBackwards {
                    line,
                    test: s.test,
                    t: s.t,
                    prev,
                });
            }
        }
        last.insert(s.test, s.t);
    }
    let mut ds = Dataset { samples, derived };
    if derived {
        derive_kinematics(&mut ds, cutoff_hz);
    }
    // enough samples per current level and branch
    for (level, first) in current_levels_with_lines(&ds.samples, &lines) {
        for (branch, pos) in [
            ("positive-acceleration", true),
            ("negative-acceleration", false),
        ] {
            let count = ds
                .samples
                .iter()
                .filter(|s| same_level(s.current, level) && (s.a > 0.0) == pos && s.a != 0.0)
                .count();
            if count < MIN_SAMPLES {
                return Err(DataError::TooFew {
                    current: level,
                    line: first,
                    branch,
                    count,
                    min: MIN_SAMPLES,
                });
            }
        }
    }
    Ok(ds)
}

/// Current levels are grouped to within 1 mA.
pub fn same_level(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-3
}

fn current_levels_with_lines(s: &[Sample], lines: &[usize]) -> Vec<(f64, usize)> {
    let mut out: Vec<(f64, usize)> = Vec::new();
    for (x, &l) in s.iter().zip(lines) {
        if !out.iter().any(|(c, _)| same_level(*c, x.current)) {
            out.push((x.current, l));
        }
    }
    out.sort_by(|a, b| a.0.total_cmp(&b.0));
    out
}

/// Distinct current levels, ascending.
pub fn current_levels(s: &[Sample]) -> Vec<f64> {
    let lines = vec![0; s.len()];
    current_levels_with_lines(s, &lines)
        .into_iter()
        .map(|(c, _)| c)
        .collect()
}

/// Derives velocity and acceleration from displacement, per test: the displacement is smoothed
/// by a zero-phase (forward–backward) first-order low-pass at `cutoff_hz`, then differentiated
/// by central differences (one-sided at the ends), twice. Zero phase keeps the force–velocity
/// loops undistorted; the cut-off should sit well above the test frequency (default 50 Hz for
/// tests at a few Hz).
pub fn derive_kinematics(ds: &mut Dataset, cutoff_hz: f64) {
    let mut start = 0;
    let n = ds.samples.len();
    while start < n {
        let test = ds.samples[start].test;
        let mut end = start;
        while end < n && ds.samples[end].test == test {
            end += 1;
        }
        let seg = &mut ds.samples[start..end];
        let t: Vec<f64> = seg.iter().map(|s| s.t).collect();
        let x: Vec<f64> = seg.iter().map(|s| s.x).collect();
        let xs = zero_phase_lowpass(&t, &x, cutoff_hz);
        let v = central_diff(&t, &xs);
        let a = central_diff(&t, &v);
        for (k, s) in seg.iter_mut().enumerate() {
            s.v = v[k];
            s.a = a[k];
        }
        start = end;
    }
    ds.derived = true;
}

fn zero_phase_lowpass(t: &[f64], x: &[f64], fc: f64) -> Vec<f64> {
    let n = x.len();
    if n < 2 || fc.is_nan() || fc <= 0.0 {
        return x.to_vec();
    }
    let tau = 1.0 / (2.0 * std::f64::consts::PI * fc);
    let mut y = x.to_vec();
    for k in 1..n {
        let a = (t[k] - t[k - 1]) / (tau + (t[k] - t[k - 1]));
        y[k] = y[k - 1] + a * (x[k] - y[k - 1]);
    }
    let mut z = y.clone();
    for k in (0..n - 1).rev() {
        let a = (t[k + 1] - t[k]) / (tau + (t[k + 1] - t[k]));
        z[k] = z[k + 1] + a * (y[k] - z[k + 1]);
    }
    z
}

fn central_diff(t: &[f64], x: &[f64]) -> Vec<f64> {
    let n = x.len();
    let mut d = vec![0.0; n];
    if n < 2 {
        return d;
    }
    for k in 0..n {
        let (i, j) = if k == 0 {
            (0, 1)
        } else if k == n - 1 {
            (n - 2, n - 1)
        } else {
            (k - 1, k + 1)
        };
        d[k] = (x[j] - x[i]) / (t[j] - t[i]);
    }
    d
}

/// Writes samples as CSV text with the full header.
pub fn to_csv(samples: &[Sample]) -> String {
    let mut s = COLUMNS.join(",");
    s.push('\n');
    for x in samples {
        s.push_str(&format!(
            "{},{:?},{:?},{:?},{:?},{:?},{:?}\n",
            x.test, x.t, x.x, x.v, x.a, x.current, x.force
        ));
    }
    s
}
