//! Scenarios where the choice of a passive setting changes (`[crossings]`).
//!
//! At each speed of the band one constant current is best; between two speeds where the
//! best constant differs there is a crossing speed f* where the two cost the same. A
//! controller that switches between those settings (a speed schedule) can only lose to the
//! best constant near f*, and only if it switches at the wrong speed: on the SD-1000 mount the
//! cost of a constant current is not convex in the current (at 13 Hz 0.25 A is worse than
//! both 0 A and 1.5 A), so the right switch is a step at f*, and a step 0.3 Hz off costs 3–5 %
//! there. A grid of seven speeds, even jittered, cannot see where f* is: any switch between
//! two scored speeds scores the same.
//!
//! `[crossings]` finds every f* once, when the run is resolved: the constant currents are
//! scored on a log grid of the band, and each change of the best one is bisected to
//! `resolution_hz`. The objective then scores a ladder of speeds either side of each f*
//! (f* ± each of `offsets_hz`), from rest and after each of its `[[ramps]]`. One pair alone
//! is not enough: J is a step function of where a schedule switches, and with one pair the
//! right switch is a basin 0.2 Hz wide between plateaus that score almost as well, which a
//! GA does not find; each rung of the ladder rewards a switch that comes closer. The speeds found are written to `config.resolved.toml`
//! (`at_hz`), so a resumed run, `verify` and the dt check score the same scenarios without
//! searching again.

use serde::{Deserialize, Serialize};

use super::{Evaluator, ObjectiveConfig, ObjectiveError};
use crate::config::{non_negative, ConfigError, ControllerConfig, ForceTrackingConfig, RigConfig};

/// The `[crossings]` table of an objective (every key optional).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Crossings {
    /// Constant currents compared: this many levels from 0 to I_max.
    pub levels: usize,
    /// Speeds of the search grid, log-spaced over the band.
    pub search_points: usize,
    /// Bisection stops when the bracket is this narrow \[Hz\].
    pub resolution_hz: f64,
    /// Scored at f* − d and f* + d for each d \[Hz\].
    pub offsets_hz: Vec<f64>,
    /// Weight of each crossing scenario.
    pub weight: f64,
    /// Score each crossing speed after each `[[ramps]]` entry too.
    pub ramps: bool,
    /// The crossing speeds \[Hz\]: found when the run is resolved; give them to skip the
    /// search.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub at_hz: Option<Vec<f64>>,
}

impl Default for Crossings {
    fn default() -> Self {
        Crossings {
            levels: 7,
            search_points: 28,
            resolution_hz: 0.02,
            offsets_hz: vec![0.1, 0.3, 0.6],
            weight: 1.0,
            ramps: true,
            at_hz: None,
        }
    }
}

impl Crossings {
    pub fn validate(&self, key: &str) -> Result<(), ConfigError> {
        if !(2..=21).contains(&self.levels) {
            return Err(ConfigError::range(
                format!("{key}.levels"),
                self.levels,
                "must be in [2, 21]",
            ));
        }
        if !(2..=200).contains(&self.search_points) {
            return Err(ConfigError::range(
                format!("{key}.search_points"),
                self.search_points,
                "must be in [2, 200]",
            ));
        }
        let offsets = self
            .offsets_hz
            .iter()
            .enumerate()
            .map(|(i, &v)| (format!("offsets_hz[{i}]"), v));
        for (k, v) in
            std::iter::once(("resolution_hz".to_string(), self.resolution_hz)).chain(offsets)
        {
            if !(v.is_finite() && v > 0.0 && v <= 10.0) {
                return Err(ConfigError::range(
                    format!("{key}.{k}"),
                    v,
                    "must be in (0, 10] Hz",
                ));
            }
        }
        if !(1..=8).contains(&self.offsets_hz.len()) {
            return Err(ConfigError::range(
                format!("{key}.offsets_hz"),
                self.offsets_hz.len(),
                "needs 1 to 8 offsets",
            ));
        }
        non_negative(&format!("{key}.weight"), self.weight)?;
        let widest = self.offsets_hz.iter().copied().fold(0.0, f64::max);
        if let Some(at) = &self.at_hz {
            for (i, &f) in at.iter().enumerate() {
                if !(f.is_finite() && f > widest) {
                    return Err(ConfigError::range(
                        format!("{key}.at_hz[{i}]"),
                        f,
                        format!("must be finite and > the widest offset ({widest} Hz)"),
                    ));
                }
            }
        }
        Ok(())
    }

    /// The scored speeds of crossing f*: f* − d, then f* + d, for each offset d.
    pub fn around(&self, f: f64) -> Vec<f64> {
        self.offsets_hz
            .iter()
            .flat_map(|&d| [f - d, f + d])
            .map(|x| (x * 1e6).round() / 1e6)
            .collect()
    }
}

/// Finds the crossing speeds of `o`'s band on `rig` (its `[crossings]` settings, or the
/// defaults): the speeds where the best of the constant currents changes, bisected.
pub fn find(rig: &RigConfig, o: &ObjectiveConfig) -> Result<Vec<f64>, ObjectiveError> {
    let c = o.crossings.clone().unwrap_or_default();
    c.validate("crossings")?;
    let ft = rig.force_tracking;
    let i_max = rig.damper.i_max_a;
    let levels: Vec<ControllerConfig> = (0..c.levels)
        .map(|k| ControllerConfig::Constant {
            current_a: i_max * k as f64 / (c.levels - 1) as f64,
        })
        .collect();
    let (lo, hi) = super::robustness::band(o);
    let grid = super::robustness::log_grid(lo, hi, c.search_points);
    // constant speed from rest, nominal plant: what the constants are compared on
    let base = super::robustness::plain(o);
    // costs[level][speed] on the search grid
    let costs = scores(rig, &base, &grid, &levels, &ft)?;
    let best: Vec<usize> = (0..grid.len())
        .map(|j| {
            (0..levels.len())
                .min_by(|&a, &b| costs[a][j].total_cmp(&costs[b][j]))
                .expect("at least two levels")
        })
        .collect();
    let mut out = Vec::new();
    for j in 0..grid.len().saturating_sub(1) {
        let (a, b) = (best[j], best[j + 1]);
        if a == b {
            continue;
        }
        // d(f) = J_a(f) − J_b(f): ≤ 0 at grid[j], > 0 at grid[j + 1]
        let pair = [levels[a].clone(), levels[b].clone()];
        let (mut l, mut h) = (grid[j], grid[j + 1]);
        while h - l > c.resolution_hz {
            let m = 0.5 * (l + h);
            let s = scores(rig, &base, &[m], &pair, &ft)?;
            if s[0][0] <= s[1][0] {
                l = m;
            } else {
                h = m;
            }
        }
        out.push((0.5 * (l + h) * 1e3).round() / 1e3);
    }
    Ok(out)
}

/// Per-candidate, per-speed costs of `candidates` on `base` at `speeds`.
fn scores(
    rig: &RigConfig,
    base: &ObjectiveConfig,
    speeds: &[f64],
    candidates: &[ControllerConfig],
    ft: &ForceTrackingConfig,
) -> Result<Vec<Vec<f64>>, ObjectiveError> {
    let mut o = base.clone();
    o.frequencies_hz = speeds.to_vec();
    let ev = Evaluator::new(rig, &o)?;
    let pairs: Vec<(ControllerConfig, ForceTrackingConfig)> =
        candidates.iter().map(|c| (c.clone(), *ft)).collect();
    Ok(ev
        .score_batch(&pairs)
        .into_iter()
        .map(|s| s.scenario_costs)
        .collect())
}

/// Searches the crossing speeds of `o` on `rig` once and writes them into `o` (`at_hz`), if
/// `o` has a `[crossings]` table without them. Run configs call this when they are resolved.
pub fn pin(o: &mut ObjectiveConfig, rig: &RigConfig) -> Result<(), ObjectiveError> {
    if o.crossings.as_ref().is_some_and(|c| c.at_hz.is_none()) {
        let at = find(rig, o)?;
        if let Some(c) = o.crossings.as_mut() {
            c.at_hz = Some(at);
        }
    }
    Ok(())
}
