//! Scenario reports: a controlled run next to the passive baseline, with percent reductions.
//! These are the records behind `simulate --format json`, `best.json` and `verify`.

use serde::{Deserialize, Serialize};

use super::{reduction_pct, Metrics, Scenario, Simulator, Workspace};

/// JSON has no NaN: a missing metric (infeasible run) is written as `null` and read back as
/// NaN, so reports round-trip.
pub mod nan_as_null {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(x: &f64, s: S) -> Result<S::Ok, S::Error> {
        if x.is_finite() {
            s.serialize_f64(*x)
        } else {
            s.serialize_none()
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }
}

fn nan() -> f64 {
    f64::NAN
}

/// The force one mount transmits to the base (spec §4.6), against the passive mount.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MountForce {
    pub mount: String,
    #[serde(with = "nan_as_null")]
    pub rms_n: f64,
    #[serde(with = "nan_as_null")]
    pub peak_n: f64,
    #[serde(with = "nan_as_null")]
    pub passive_rms_n: f64,
    #[serde(with = "nan_as_null")]
    pub passive_peak_n: f64,
    #[serde(with = "nan_as_null")]
    pub rms_reduction_pct: f64,
}

/// Bounce, pitch and roll values of one quantity.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Dof {
    #[serde(with = "nan_as_null")]
    pub bounce: f64,
    #[serde(with = "nan_as_null")]
    pub pitch: f64,
    #[serde(with = "nan_as_null")]
    pub roll: f64,
}

impl From<[f64; 3]> for Dof {
    fn from(a: [f64; 3]) -> Self {
        Dof {
            bounce: a[0],
            pitch: a[1],
            roll: a[2],
        }
    }
}

impl Dof {
    /// As an array [bounce, pitch, roll].
    pub fn to_array(self) -> [f64; 3] {
        [self.bounce, self.pitch, self.roll]
    }

    /// All NaN (an infeasible run has no metrics).
    pub fn nan() -> Self {
        [f64::NAN; 3].into()
    }
}

/// One scenario of one controller against the passive rig. Units: m/s² (bounce) and rad/s²
/// (pitch, roll). The key names are a stable contract read by scripts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScenarioReport {
    /// Scenario name in an objective (`5Hz`, `stiff@5Hz`); empty in `simulate`.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub label: String,
    pub frequency_hz: f64,
    pub controller: String,
    pub feasible: bool,
    /// Why the run diverged (absent when feasible).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failure: Option<String>,
    pub rms: Dof,
    pub peak: Dof,
    pub passive_rms: Dof,
    pub passive_peak: Dof,
    pub rms_reduction_pct: Dof,
    pub peak_reduction_pct: Dof,
    #[serde(with = "nan_as_null")]
    pub mean_current_a: f64,
    #[serde(with = "nan_as_null")]
    pub max_current_a: f64,
    #[serde(with = "nan_as_null")]
    pub force_tracking_rms_n: f64,
    #[serde(with = "nan_as_null")]
    pub over_v_lim_fraction: f64,
    /// RMS of the total force into the base F_T (spec §4.6) \[N\]. Gain sets written before
    /// mrtune recorded it read back NaN, and `verify` then skips it.
    #[serde(default = "nan", with = "nan_as_null")]
    pub transmitted_force_rms_n: f64,
    #[serde(default = "nan", with = "nan_as_null")]
    pub transmitted_force_peak_n: f64,
    #[serde(default = "nan", with = "nan_as_null")]
    pub passive_transmitted_force_rms_n: f64,
    #[serde(default = "nan", with = "nan_as_null")]
    pub passive_transmitted_force_peak_n: f64,
    /// 100·(passive − controlled)/passive; negative when the damper transmits more.
    #[serde(default = "nan", with = "nan_as_null")]
    pub transmitted_force_rms_reduction_pct: f64,
    #[serde(default = "nan", with = "nan_as_null")]
    pub transmitted_force_peak_reduction_pct: f64,
    /// The same per mount (with its damper, in per-mount placement).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub transmitted_force_per_mount: Vec<MountForce>,
}

fn pct(passive: f64, x: f64) -> f64 {
    if passive > 0.0 {
        100.0 * (passive - x) / passive
    } else if passive == 0.0 {
        0.0
    } else {
        f64::NAN
    }
}

impl ScenarioReport {
    /// Builds the report from a controlled outcome and the passive metrics.
    pub fn new(
        frequency_hz: f64,
        controller: &str,
        outcome: &Result<Metrics, super::Diverged>,
        passive: &Metrics,
        mounts: &[String],
    ) -> Self {
        let per_mount = |m: Option<&Metrics>| -> Vec<MountForce> {
            mounts
                .iter()
                .enumerate()
                .take(passive.mounts.min(super::MAX_DAMPERS))
                .map(|(j, name)| {
                    let (r, p) = m.map_or((f64::NAN, f64::NAN), |m| {
                        (m.mount_transmitted_rms_n[j], m.mount_transmitted_peak_n[j])
                    });
                    MountForce {
                        mount: name.clone(),
                        rms_n: r,
                        peak_n: p,
                        passive_rms_n: passive.mount_transmitted_rms_n[j],
                        passive_peak_n: passive.mount_transmitted_peak_n[j],
                        rms_reduction_pct: pct(passive.mount_transmitted_rms_n[j], r),
                    }
                })
                .collect()
        };
        match outcome {
            Ok(m) => ScenarioReport {
                transmitted_force_rms_n: m.transmitted_rms_n,
                transmitted_force_peak_n: m.transmitted_peak_n,
                passive_transmitted_force_rms_n: passive.transmitted_rms_n,
                passive_transmitted_force_peak_n: passive.transmitted_peak_n,
                transmitted_force_rms_reduction_pct: pct(
                    passive.transmitted_rms_n,
                    m.transmitted_rms_n,
                ),
                transmitted_force_peak_reduction_pct: pct(
                    passive.transmitted_peak_n,
                    m.transmitted_peak_n,
                ),
                transmitted_force_per_mount: per_mount(Some(m)),
                label: String::new(),
                frequency_hz,
                controller: controller.to_string(),
                feasible: true,
                failure: None,
                rms: m.rms.into(),
                peak: m.peak.into(),
                passive_rms: passive.rms.into(),
                passive_peak: passive.peak.into(),
                rms_reduction_pct: reduction_pct(&passive.rms, &m.rms).into(),
                peak_reduction_pct: reduction_pct(&passive.peak, &m.peak).into(),
                mean_current_a: m.mean_current_a,
                max_current_a: m.max_current_a,
                force_tracking_rms_n: m.force_tracking_rms_n,
                over_v_lim_fraction: m.over_v_lim_fraction,
            },
            Err(d) => ScenarioReport {
                transmitted_force_rms_n: f64::NAN,
                transmitted_force_peak_n: f64::NAN,
                passive_transmitted_force_rms_n: passive.transmitted_rms_n,
                passive_transmitted_force_peak_n: passive.transmitted_peak_n,
                transmitted_force_rms_reduction_pct: f64::NAN,
                transmitted_force_peak_reduction_pct: f64::NAN,
                transmitted_force_per_mount: per_mount(None),
                label: String::new(),
                frequency_hz,
                controller: controller.to_string(),
                feasible: false,
                failure: Some(d.to_string()),
                rms: Dof::nan(),
                peak: Dof::nan(),
                passive_rms: passive.rms.into(),
                passive_peak: passive.peak.into(),
                rms_reduction_pct: Dof::nan(),
                peak_reduction_pct: Dof::nan(),
                mean_current_a: f64::NAN,
                max_current_a: f64::NAN,
                force_tracking_rms_n: f64::NAN,
                over_v_lim_fraction: f64::NAN,
            },
        }
    }
}

/// Runs `sim` and its passive baseline on `sc` and compares them. A diverging passive rig
/// (possible only with extreme excitation or tight bounds) leaves the baseline and the
/// reductions NaN (`null` in JSON) rather than comparing against zeros.
pub fn compare(sim: &Simulator, controller: &str, sc: &Scenario) -> ScenarioReport {
    let passive = sim.passive();
    let p = passive
        .run(sc, &mut passive.workspace())
        .unwrap_or(Metrics {
            rms: [f64::NAN; 3],
            peak: [f64::NAN; 3],
            transmitted_rms_n: f64::NAN,
            transmitted_peak_n: f64::NAN,
            mount_transmitted_rms_n: [f64::NAN; super::MAX_DAMPERS],
            mount_transmitted_peak_n: [f64::NAN; super::MAX_DAMPERS],
            mounts: sim.plant.mounts.len(),
            ..Metrics::default()
        });
    let mut ws: Workspace = sim.workspace();
    ScenarioReport::new(
        sc.frequency_hz,
        controller,
        &sim.run(sc, &mut ws),
        &p,
        &sim.mount_names(),
    )
}
