//! Scenarios that exercise the car, not the test: speed ramps through the band in either
//! direction (`[[ramps]]`), and frequencies drawn between the grid points (`[jitter]`).
//!
//! The grid of `frequencies_hz` is scored from rest at constant speed, as the thesis does. A
//! ramp scores each frequency again after the engine has come there from another speed
//! (a run-down from 30 Hz reaches 8 Hz with the state and the controller's memory of 30 Hz),
//! or one whole sweep when it names its end (`to_hz`). Jitter adds, per grid point, frequencies
//! drawn log-uniformly from that point's cell (between the geometric midpoints to its
//! neighbours), from a seeded stream, so a schedule cannot fit seven points and the
//! objective stays deterministic. The speeds where the best constant current changes are
//! scored on either side (`[crossings]`, `super::crossings`).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::config::{non_negative, ConfigError};

/// A speed ramp: the engine starts at `from_hz` and moves linearly to each scored frequency
/// (or to `to_hz`) over `ramp_s`, then holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ramp {
    /// Label prefix of its scenarios (`run-down@8Hz`).
    pub name: String,
    /// Speed at t = 0 \[Hz\].
    pub from_hz: f64,
    /// Ramp duration \[s\].
    pub ramp_s: f64,
    /// One sweep from `from_hz` to this speed instead of one ramp per frequency \[Hz\].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub to_hz: Option<f64>,
    /// Weight of each of its scenarios (× the frequency's weight).
    #[serde(default = "unit")]
    pub weight: f64,
}

fn unit() -> f64 {
    1.0
}

/// Frequencies drawn between the grid points.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Jitter {
    /// Frequencies drawn per grid point.
    pub draws: usize,
    /// Seed of the draws.
    #[serde(default)]
    pub seed: u64,
    /// Weight of each drawn frequency (× its grid point's weight).
    #[serde(default = "unit")]
    pub weight: f64,
}

/// One frequency the objective scores, before the plant variants multiply it.
#[derive(Debug, Clone, PartialEq)]
pub struct Point {
    /// Label prefix (empty for the grid, `jitter`, or a ramp's name).
    pub kind: String,
    pub frequency_hz: f64,
    /// Start speed and ramp duration, for a ramp.
    pub ramp: Option<(f64, f64)>,
    pub weight: f64,
}

impl Ramp {
    pub fn validate(&self, key: &str) -> Result<(), ConfigError> {
        if self.name.trim().is_empty() {
            return Err(ConfigError::range(
                format!("{key}.name"),
                "\"\"",
                "needs a name (it labels the scenarios)",
            ));
        }
        let pos = |k: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(ConfigError::range(
                    format!("{key}.{k}"),
                    v,
                    "must be finite and > 0 (an engine speed below 0 Hz turns backwards)",
                ))
            }
        };
        if !(self.from_hz.is_finite() && self.from_hz >= 0.0) {
            return Err(ConfigError::range(
                format!("{key}.from_hz"),
                self.from_hz,
                "must be finite and >= 0 Hz",
            ));
        }
        pos("ramp_s", self.ramp_s)?;
        if let Some(t) = self.to_hz {
            pos("to_hz", t)?;
        }
        non_negative(&format!("{key}.weight"), self.weight)
    }
}

impl Jitter {
    pub fn validate(&self, key: &str) -> Result<(), ConfigError> {
        if !(1..=64).contains(&self.draws) {
            return Err(ConfigError::range(
                format!("{key}.draws"),
                self.draws,
                "must be in [1, 64] (each draw is one more simulation per candidate)",
            ));
        }
        non_negative(&format!("{key}.weight"), self.weight)
    }

    /// The cell of grid point `k` in log frequency: between the geometric midpoints to its
    /// neighbours, mirrored at the ends (±10 % for a lone point).
    pub fn cell(grid: &[f64], k: usize) -> (f64, f64) {
        let f = grid[k];
        let mut sorted: Vec<f64> = grid.to_vec();
        sorted.sort_by(f64::total_cmp);
        let i = sorted.iter().position(|&x| x == f).unwrap_or(0);
        let below = (i > 0).then(|| (sorted[i - 1] * f).sqrt());
        let above = (i + 1 < sorted.len()).then(|| (sorted[i + 1] * f).sqrt());
        match (below, above) {
            (Some(b), Some(a)) => (b, a),
            (Some(b), None) => (b, f * f / b),
            (None, Some(a)) => (f * f / a, a),
            (None, None) => (f / 1.1, f * 1.1),
        }
    }
}

/// Every scored frequency of an objective: the grid, its jittered draws, each ramp's
/// scenarios, then the crossing speeds' scenarios (`crossings`: the settings and the
/// speeds f*; each f* is scored at f* ± each of its offsets, from rest and, with
/// `ramps = true`, after each ramp that has no `to_hz`), in that order.
pub fn points(
    grid: &[f64],
    weights: Option<&[f64]>,
    jitter: Option<&Jitter>,
    ramps: &[Ramp],
    crossings: Option<(&super::crossings::Crossings, &[f64])>,
) -> Vec<Point> {
    let w = |k: usize| weights.map_or(1.0, |w| w[k]);
    let mut out: Vec<Point> = grid
        .iter()
        .enumerate()
        .map(|(k, &f)| Point {
            kind: String::new(),
            frequency_hz: f,
            ramp: None,
            weight: w(k),
        })
        .collect();
    if let Some(j) = jitter {
        let mut rng = ChaCha8Rng::seed_from_u64(j.seed);
        for k in 0..grid.len() {
            let (lo, hi) = Jitter::cell(grid, k);
            for _ in 0..j.draws {
                let u: f64 = rng.gen();
                // log-uniform in the cell, rounded to 1e-6 Hz so that labels stay readable
                let f = lo * libm::pow(hi / lo, u);
                let f = (f * 1e6).round() / 1e6;
                out.push(Point {
                    kind: "jitter".into(),
                    frequency_hz: f,
                    ramp: None,
                    weight: w(k) * j.weight,
                });
            }
        }
    }
    for r in ramps {
        match r.to_hz {
            Some(to) => out.push(Point {
                kind: r.name.clone(),
                frequency_hz: to,
                ramp: Some((r.from_hz, r.ramp_s)),
                weight: r.weight,
            }),
            None => {
                for (k, &f) in grid.iter().enumerate() {
                    if f == r.from_hz {
                        continue; // a ramp to its own start is the constant-speed case
                    }
                    out.push(Point {
                        kind: r.name.clone(),
                        frequency_hz: f,
                        ramp: Some((r.from_hz, r.ramp_s)),
                        weight: w(k) * r.weight,
                    });
                }
            }
        }
    }
    if let Some((c, at)) = crossings {
        let speeds: Vec<f64> = at.iter().flat_map(|&f| c.around(f)).collect();
        for &f in &speeds {
            out.push(Point {
                kind: "crossing".into(),
                frequency_hz: f,
                ramp: None,
                weight: c.weight,
            });
        }
        if c.ramps {
            for r in ramps.iter().filter(|r| r.to_hz.is_none()) {
                for &f in &speeds {
                    out.push(Point {
                        kind: format!("{}-crossing", r.name),
                        frequency_hz: f,
                        ramp: Some((r.from_hz, r.ramp_s)),
                        weight: c.weight * r.weight,
                    });
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jitter_draws_stay_in_their_cells_and_repeat_with_the_seed() {
        let grid = [3.0, 5.0, 7.0, 10.0, 15.0, 20.0, 30.0];
        let j = Jitter {
            draws: 3,
            seed: 4,
            weight: 1.0,
        };
        let a = points(&grid, None, Some(&j), &[], None);
        assert_eq!(a.len(), 7 + 21);
        assert_eq!(a, points(&grid, None, Some(&j), &[], None));
        for (k, &f) in grid.iter().enumerate() {
            let (lo, hi) = Jitter::cell(&grid, k);
            assert!(lo < f && f < hi);
            for p in &a[7 + 3 * k..7 + 3 * k + 3] {
                assert!(
                    p.frequency_hz >= lo - 1e-6 && p.frequency_hz <= hi + 1e-6,
                    "{p:?}"
                );
            }
        }
        let b = points(&grid, None, Some(&Jitter { seed: 5, ..j }), &[], None);
        assert_ne!(a, b);
    }

    #[test]
    fn a_ramp_scores_every_other_frequency_or_one_sweep() {
        let grid = [3.0, 10.0, 30.0];
        let down = Ramp {
            name: "run-down".into(),
            from_hz: 30.0,
            ramp_s: 2.0,
            to_hz: None,
            weight: 0.5,
        };
        let p = points(&grid, None, None, std::slice::from_ref(&down), None);
        let ramps: Vec<f64> = p
            .iter()
            .filter(|p| p.ramp.is_some())
            .map(|p| p.frequency_hz)
            .collect();
        assert_eq!(ramps, vec![3.0, 10.0]);
        let sweep = Ramp {
            to_hz: Some(3.0),
            ..down
        };
        let p = points(&grid, None, None, &[sweep], None);
        assert_eq!(p.len(), 4);
        assert_eq!(p[3].ramp, Some((30.0, 2.0)));
        let bad = Ramp {
            to_hz: Some(-1.0),
            ..Ramp::clone(&p_ramp())
        };
        let e = bad.validate("ramps[0]").unwrap_err().to_string();
        assert!(e.contains("ramps[0].to_hz"), "{e}");
    }

    fn p_ramp() -> Ramp {
        Ramp {
            name: "r".into(),
            from_hz: 30.0,
            ramp_s: 1.0,
            to_hz: None,
            weight: 1.0,
        }
    }
}
