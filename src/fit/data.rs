//! Damper test data: the CSV format shared by `characterize` (writes it), `fit` and `score`
//! (read it), with validation that names the line and column of every bad value.
//!
//! The header is the units contract. A column is named `<quantity>_<unit>`:
//!
//! | quantity | names (unit) | needed |
//! |---|---|---|
//! | test | `test_id` | no (one test) |
//! | time | `time_s`, `time_ms` | yes |
//! | displacement | `displacement_m`, `displacement_cm`, `displacement_mm` | yes |
//! | velocity | `velocity_m_s`, `velocity_cm_s`, `velocity_mm_s` | no (derived) |
//! | acceleration | `acceleration_m_s2`, `acceleration_cm_s2`, `acceleration_mm_s2` | no (derived) |
//! | coil current | `current_a`, `current_ma` | one of the two |
//! | command voltage | `command_v` (÷ `volts_per_amp` gives the current) | one of the two |
//! | force | `force_n`, `force_kn` | yes |
//! | sampling rate | `sample_rate_hz` (first row; the time axis is then `t₀ + k/fs`) | no |
//!
//! The layout of the NEES/DesignSafe damper records (Dyke's SD-1000 tests, header
//! `t,A,D,Y,fs,V,F`) is recognised as well: `t` s, `D` cm, `V` cm/s, `F` N, `Y` the command in
//! V, `fs` the sampling rate, `A` (the actuator's acceleration) ignored. Other columns whose
//! names are not a quantity are ignored; a quantity with an unknown unit is an error.
//!
//! A current or command below 0 or above the driver's range is clamped, and counted
//! ([`Dataset::clamped`]): measured command channels carry noise around 0 V.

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
    /// True when velocity or acceleration was derived from the record.
    pub derived: bool,
    /// Samples whose current (or command) was clamped into `[0, i_max]`.
    pub clamped: usize,
    /// The columns read, as `quantity ← header name (unit)`, for logs.
    pub columns: Vec<String>,
    /// 1-based file line of each sample (the header is line 1).
    pub lines: Vec<usize>,
}

/// How to read a record: the knobs a header cannot carry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReadOptions {
    /// Cut-off of the zero-phase low-pass used when velocity or acceleration is derived \[Hz\].
    pub cutoff_hz: f64,
    /// Command voltage per coil current [V/A] (for a `command_v` column).
    pub volts_per_amp: f64,
    /// The driver's range: currents above it are clamped \[A\] (`None`: no upper clamp).
    pub i_max_a: Option<f64>,
}

impl Default for ReadOptions {
    fn default() -> Self {
        ReadOptions {
            cutoff_hz: 50.0,
            volts_per_amp: 1.0,
            i_max_a: None,
        }
    }
}

/// A problem with a data file; `line` is 1-based and counts the header.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum DataError {
    #[error("header: missing column `{0}` (need time_s, displacement_m, force_n and current_a or command_v, in any of the units the format lists; test_id, velocity and acceleration optional)")]
    MissingColumn(String),
    #[error("header: column `{column}`: unknown unit `{unit}` (known: {known})")]
    Unit {
        column: String,
        unit: String,
        known: String,
    },
    #[error("header: columns `{0}` and `{1}` hold the same quantity")]
    Duplicate(String, String),
    #[error(
        "header: columns `{0}` and `{1}`: give the coil current or the command voltage, not both"
    )]
    Both(String, String),
    #[error("line {line}: column `{column}`: {what}")]
    Bad {
        line: usize,
        column: String,
        what: String,
    },
    #[error("line {line}: column `{column}`: time goes backwards or repeats in test {test} ({t} s after {prev} s)")]
    TimeBackwards {
        line: usize,
        column: String,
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

/// Minimum samples per current level and acceleration branch (level-wise fits only).
pub const MIN_SAMPLES: usize = 50;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Quantity {
    Test,
    Time,
    Displacement,
    Velocity,
    Acceleration,
    Current,
    Command,
    Force,
    SampleRate,
}

/// A unit's name in a header and its factor to SI.
type Unit = (&'static str, f64);

/// Quantity prefixes and their units with the factor to SI.
const UNITS: [(&str, Quantity, &[Unit]); 8] = [
    ("time", Quantity::Time, &[("s", 1.0), ("ms", 1e-3)]),
    (
        "displacement",
        Quantity::Displacement,
        &[("m", 1.0), ("cm", 1e-2), ("mm", 1e-3)],
    ),
    (
        "velocity",
        Quantity::Velocity,
        &[("m_s", 1.0), ("cm_s", 1e-2), ("mm_s", 1e-3)],
    ),
    (
        "acceleration",
        Quantity::Acceleration,
        &[("m_s2", 1.0), ("cm_s2", 1e-2), ("mm_s2", 1e-3)],
    ),
    ("current", Quantity::Current, &[("a", 1.0), ("ma", 1e-3)]),
    ("command", Quantity::Command, &[("v", 1.0), ("mv", 1e-3)]),
    ("force", Quantity::Force, &[("n", 1.0), ("kn", 1e3)]),
    ("sample_rate", Quantity::SampleRate, &[("hz", 1.0)]),
];

/// The NEES/DesignSafe layout: name, quantity, factor to SI.
const NEES: [(&str, Quantity, f64); 6] = [
    ("t", Quantity::Time, 1.0),
    ("D", Quantity::Displacement, 1e-2),
    ("V", Quantity::Velocity, 1e-2),
    ("F", Quantity::Force, 1.0),
    ("Y", Quantity::Command, 1.0),
    ("fs", Quantity::SampleRate, 1.0),
];

/// The resolved header: for each quantity, its column and factor to SI.
struct Header {
    cols: Vec<(Quantity, usize, f64)>,
}

impl Header {
    fn resolve(names: &csv::StringRecord) -> Result<Header, DataError> {
        let nees = ["t", "D", "F", "Y"]
            .iter()
            .all(|n| names.iter().any(|h| h == *n));
        let mut cols: Vec<(Quantity, usize, f64)> = Vec::new();
        let mut push = |q: Quantity, c: usize, f: f64| {
            if let Some(&(_, other, _)) = cols.iter().find(|(p, _, _)| *p == q) {
                return Err(DataError::Duplicate(names[other].into(), names[c].into()));
            }
            cols.push((q, c, f));
            Ok(())
        };
        for (c, name) in names.iter().enumerate() {
            if nees {
                if let Some(&(_, q, f)) = NEES.iter().find(|(n, _, _)| *n == name) {
                    push(q, c, f)?;
                    continue;
                }
            }
            if name == "test_id" {
                push(Quantity::Test, c, 1.0)?;
                continue;
            }
            let lower = name.to_ascii_lowercase();
            for (prefix, q, units) in UNITS {
                let Some(rest) = lower.strip_prefix(prefix) else {
                    continue;
                };
                let Some(unit) = rest.strip_prefix('_') else {
                    if rest.is_empty() {
                        return Err(unit_error(name, "", units));
                    }
                    continue;
                };
                match units.iter().find(|(u, _)| *u == unit) {
                    Some(&(_, f)) => push(q, c, f)?,
                    None => return Err(unit_error(name, unit, units)),
                }
                break;
            }
        }
        Ok(Header { cols })
    }

    fn get(&self, q: Quantity) -> Option<(usize, f64)> {
        self.cols
            .iter()
            .find(|(p, _, _)| *p == q)
            .map(|&(_, c, f)| (c, f))
    }

    fn need(&self, q: Quantity, name: &str) -> Result<(usize, f64), DataError> {
        self.get(q)
            .ok_or_else(|| DataError::MissingColumn(name.into()))
    }
}

fn unit_error(column: &str, unit: &str, units: &[Unit]) -> DataError {
    DataError::Unit {
        column: column.into(),
        unit: unit.into(),
        known: units
            .iter()
            .map(|(u, _)| format!("`{u}`"))
            .collect::<Vec<_>>()
            .join(", "),
    }
}

/// Parses and validates CSV text with the default options and this derivation cut-off.
pub fn parse_csv(text: &str, cutoff_hz: f64) -> Result<Dataset, DataError> {
    let ds = parse_record(
        text,
        &ReadOptions {
            cutoff_hz,
            ..ReadOptions::default()
        },
    )?;
    check_levels(&ds)?;
    Ok(ds)
}

/// Parses and validates a record (see the module doc for the columns).
pub fn parse_record(text: &str, opt: &ReadOptions) -> Result<Dataset, DataError> {
    let mut rdr = csv::ReaderBuilder::new()
        .has_headers(true)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    let names = rdr
        .headers()
        .map_err(|e| DataError::Csv(e.to_string()))?
        .clone();
    let h = Header::resolve(&names)?;
    let ct = h.need(Quantity::Time, "time_s")?;
    let cx = h.need(Quantity::Displacement, "displacement_m")?;
    let cf = h.need(Quantity::Force, "force_n")?;
    let ci = match (h.get(Quantity::Current), h.get(Quantity::Command)) {
        (Some(c), None) => c,
        (None, Some((c, f))) => (c, f / opt.volts_per_amp),
        (Some(_), Some(_)) => {
            let (a, b) = (
                h.get(Quantity::Current).map_or(0, |c| c.0),
                h.get(Quantity::Command).map_or(0, |c| c.0),
            );
            return Err(DataError::Both(names[a].into(), names[b].into()));
        }
        (None, None) => return Err(DataError::MissingColumn("current_a".into())),
    };
    let (cv, ca) = (h.get(Quantity::Velocity), h.get(Quantity::Acceleration));
    let ctest = h.get(Quantity::Test).map(|c| c.0);
    let cfs = h.get(Quantity::SampleRate).map(|c| c.0);
    let mut columns = Vec::new();
    for (q, c, _) in &h.cols {
        columns.push(format!("{q:?} ← `{}`", &names[*c]).to_lowercase());
    }
    let i_max = opt.i_max_a.unwrap_or(f64::INFINITY);
    let mut samples = Vec::new();
    let mut lines = Vec::new();
    let mut clamped = 0;
    let mut fs: Option<f64> = None;
    let mut tres: Vec<f64> = Vec::new();
    for (k, rec) in rdr.records().enumerate() {
        let line = k + 2;
        let rec = rec.map_err(|e| DataError::Csv(format!("line {line}: {e}")))?;
        if rec.len() != names.len() {
            return Err(DataError::Width {
                line,
                got: rec.len(),
                expected: names.len(),
            });
        }
        let num = |(c, f): (usize, f64)| -> Result<f64, DataError> {
            let s = &rec[c];
            let v: f64 = s.parse().map_err(|_| DataError::Bad {
                line,
                column: names[c].to_string(),
                what: format!("{s:?} is not a number"),
            })?;
            if !v.is_finite() {
                return Err(DataError::Bad {
                    line,
                    column: names[c].to_string(),
                    what: format!("{s} is not finite"),
                });
            }
            Ok(v * f)
        };
        let test = match ctest {
            Some(c) => rec[c].parse::<u32>().map_err(|_| DataError::Bad {
                line,
                column: names[c].to_string(),
                what: format!("{:?} is not a non-negative integer", &rec[c]),
            })?,
            None => 0,
        };
        if let (Some(c), 0) = (cfs, k) {
            if rec[c].is_empty() {
                // a part cut from a record keeps the column but not the rate
            } else {
                let r = num((c, 1.0))?;
                if r <= 0.0 {
                    return Err(DataError::Bad {
                        line,
                        column: names[c].to_string(),
                        what: format!("sampling rate {r} must be > 0"),
                    });
                }
                fs = Some(r);
            }
        }
        let mut current = num(ci)?;
        if current < 0.0 || current > i_max {
            current = current.clamp(0.0, i_max);
            clamped += 1;
        }
        tres.push(resolution_of(&rec[ct.0]));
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
    snap_to_grid(&mut samples, &tres, fs);
    check_time_order(&samples, &lines, &names[ct.0])?;
    let mut ds = Dataset {
        samples,
        derived: false,
        clamped,
        columns,
        lines,
    };
    derive_missing(&mut ds, opt.cutoff_hz, cv.is_none(), ca.is_none());
    Ok(ds)
}

/// Puts each test's times on their uniform grid where they are within rounding of one.
fn snap_to_grid(samples: &mut [Sample], tres: &[f64], fs: Option<f64>) {
    // A stated sampling rate is exact and the time column may be rounded: t = t₀ + j/fs per
    // test. Without one, a time column within a quarter step (plus half its last printed
    // digit) of a uniform grid is taken as that grid, fitted by least squares: rounding the
    // time to 4–5 digits must neither jitter the step nor repeat a time. Rows out of order
    // stay off any grid, and the check below names them.
    let mut at = 0;
    for seg in split_tests_mut(samples) {
        let res = &tres[at..at + seg.len()];
        at += seg.len();
        match fs {
            Some(fs) => {
                if on_grid(seg, res, seg[0].t, 1.0 / fs, 0.0).is_some() {
                    let t0 = seg[0].t;
                    for (j, s) in seg.iter_mut().enumerate() {
                        s.t = t0 + j as f64 / fs;
                    }
                }
            }
            None => {
                if let Some((t0, step, j0)) = uniform_grid(seg, res) {
                    for (j, s) in seg.iter_mut().enumerate() {
                        s.t = t0 + (j as f64 - j0) * step;
                    }
                }
            }
        }
    }
}

/// Refuses a test whose time does not strictly increase, naming the line.
fn check_time_order(samples: &[Sample], lines: &[usize], column: &str) -> Result<(), DataError> {
    let mut last: std::collections::HashMap<u32, f64> = Default::default();
    for (s, &line) in samples.iter().zip(lines) {
        if let Some(&prev) = last.get(&s.test) {
            if s.t <= prev {
                return Err(DataError::TimeBackwards {
                    line,
                    column: column.to_string(),
                    test: s.test,
                    t: s.t,
                    prev,
                });
            }
        }
        last.insert(s.test, s.t);
    }
    Ok(())
}

/// Whether a test's times lie within Δ/4 plus half their last printed digit (`res`, per
/// sample) of t = t₀ + (j − j₀)·Δ at every sample, and are not exactly that already:
/// `(t₀, Δ, j₀)`.
fn on_grid(seg: &[Sample], res: &[f64], t0: f64, step: f64, j0: f64) -> Option<(f64, f64, f64)> {
    if !(step.is_finite() && step > 0.0) {
        return None;
    }
    let mut worst: f64 = 0.0;
    let mut exact = true;
    for (j, s) in seg.iter().enumerate() {
        // a last digit coarser than the step cannot hide more than the step: rows out of
        // order (one step off) must stay off the grid
        let off = (s.t - (t0 + (j as f64 - j0) * step)).abs() - 0.55 * res[j].min(step);
        worst = worst.max(off);
        if j > 0 && ((s.t - seg[j - 1].t) - step).abs() > 1e-9 * step {
            exact = false;
        }
    }
    (!exact && worst <= 0.25 * step).then_some((t0, step, j0))
}

/// The least-squares uniform grid of a test's time column, if the column follows it
/// ([`on_grid`]).
fn uniform_grid(seg: &[Sample], res: &[f64]) -> Option<(f64, f64, f64)> {
    let n = seg.len();
    if n < 3 {
        return None;
    }
    let kbar = (n - 1) as f64 / 2.0;
    let tbar = seg.iter().map(|s| s.t).sum::<f64>() / n as f64;
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for (j, s) in seg.iter().enumerate() {
        let dk = j as f64 - kbar;
        sxy += dk * (s.t - tbar);
        sxx += dk * dk;
    }
    on_grid(seg, res, tbar, sxy / sxx, kbar)
}

/// The unit of the last printed digit of a number as written (0 for exponent notation,
/// which `characterize` and full-precision writers use).
fn resolution_of(s: &str) -> f64 {
    if s.contains(['e', 'E']) {
        return 0.0;
    }
    let d = s.split_once('.').map_or(0, |(_, d)| d.len());
    if d >= 15 {
        0.0
    } else {
        10f64.powi(-(d as i32))
    }
}

/// Contiguous runs of one test id.
fn split_tests_mut(s: &mut [Sample]) -> Vec<&mut [Sample]> {
    let mut out = Vec::new();
    let mut rest = s;
    while !rest.is_empty() {
        let id = rest[0].test;
        let n = rest.iter().take_while(|x| x.test == id).count();
        let (a, b) = rest.split_at_mut(n);
        out.push(a);
        rest = b;
    }
    out
}

/// True when every test holds one current level (a characterisation matrix), as the
/// level-wise least-squares fits need; false for a varying command.
pub fn is_levelled(s: &[Sample]) -> bool {
    let mut start = 0;
    while start < s.len() {
        let id = s[start].test;
        let c = s[start].current;
        let mut k = start;
        while k < s.len() && s[k].test == id {
            if !same_level(s[k].current, c) {
                return false;
            }
            k += 1;
        }
        start = k;
    }
    true
}

/// Enough samples per current level and acceleration branch for the level-wise fits; only
/// checked on levelled data ([`is_levelled`]).
pub fn check_levels(ds: &Dataset) -> Result<(), DataError> {
    if !is_levelled(&ds.samples) {
        return Ok(());
    }
    for (level, first) in current_levels_with_lines(&ds.samples, &ds.lines) {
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
    Ok(())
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

/// The levels a varying command dwells at: currents rounded to 2 % of the range, kept where
/// at least 5 % of the samples sit (at most 8). Levelled data gives its levels.
pub fn dwell_levels(s: &[Sample]) -> Vec<f64> {
    if is_levelled(s) {
        return current_levels(s);
    }
    let hi = s.iter().map(|x| x.current).fold(0.0, f64::max);
    if hi <= 0.0 {
        return vec![0.0];
    }
    let q = 0.02 * hi;
    let mut bins: std::collections::BTreeMap<i64, (usize, f64)> = Default::default();
    for x in s {
        let e = bins.entry((x.current / q).round() as i64).or_default();
        e.0 += 1;
        e.1 += x.current;
    }
    let mut lv: Vec<(usize, f64)> = bins
        .values()
        .filter(|(n, _)| *n * 20 >= s.len())
        .map(|&(n, sum)| (n, sum / n as f64))
        .collect();
    lv.sort_by_key(|l| std::cmp::Reverse(l.0));
    lv.truncate(8);
    let mut out: Vec<f64> = lv.into_iter().map(|(_, c)| c).collect();
    out.sort_by(f64::total_cmp);
    out
}

/// Derives velocity and acceleration from displacement, per test: the displacement is smoothed
/// by a zero-phase (forward–backward) first-order low-pass at `cutoff_hz`, then differentiated
/// by central differences (one-sided at the ends), twice. Zero phase keeps the force–velocity
/// loops undistorted; the cut-off should sit well above the test frequency (default 50 Hz for
/// tests at a few Hz).
pub fn derive_kinematics(ds: &mut Dataset, cutoff_hz: f64) {
    derive_missing(ds, cutoff_hz, true, true);
}

/// Derives what the record lacks: velocity from the smoothed displacement, acceleration from
/// the smoothed velocity (the recorded one where there is one).
fn derive_missing(ds: &mut Dataset, cutoff_hz: f64, velocity: bool, acceleration: bool) {
    if !velocity && !acceleration {
        return;
    }
    for seg in split_tests_mut(&mut ds.samples) {
        let t: Vec<f64> = seg.iter().map(|s| s.t).collect();
        let v = if velocity {
            let x: Vec<f64> = seg.iter().map(|s| s.x).collect();
            central_diff(&t, &zero_phase_lowpass(&t, &x, cutoff_hz))
        } else {
            seg.iter().map(|s| s.v).collect()
        };
        let a = if acceleration {
            let vs = if velocity {
                v.clone()
            } else {
                zero_phase_lowpass(&t, &v, cutoff_hz)
            };
            central_diff(&t, &vs)
        } else {
            seg.iter().map(|s| s.a).collect()
        };
        for (k, s) in seg.iter_mut().enumerate() {
            s.v = v[k];
            s.a = a[k];
        }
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
