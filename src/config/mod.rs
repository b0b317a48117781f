//! Serde types for the rig description (`configs/rig.toml`) and damper files, with `validate()`.
//!
//! Every thesis-specific number is a default here and nowhere else in the code; the commented
//! `configs/rig.toml` is embedded and a test checks that it parses to exactly these defaults.
//! Parsing rejects unknown keys; [`RigConfig::validate`] rejects non-physical values and names
//! the offending key. This module never touches the filesystem.

use serde::{Deserialize, Serialize};
use thiserror::Error;

mod sensors;
pub use sensors::{ActuatorConfig, SensorNoise, SensorsConfig};

/// The commented default rig configuration, embedded in the binary.
pub const DEFAULT_RIG_TOML: &str = include_str!("../../configs/rig.toml");

/// A configuration problem, naming the key.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ConfigError {
    /// TOML syntax error, unknown key or wrong type (the message carries line and key).
    #[error("{0}")]
    Parse(String),
    /// A value outside its physical or logical range.
    #[error("`{key}` = {value}: {constraint}")]
    OutOfRange {
        key: String,
        value: String,
        constraint: String,
    },
    /// A setting that is wrong for a reason other than its range (the message says why).
    #[error("`{key}`: {what}")]
    Invalid { key: String, what: String },
}

impl ConfigError {
    pub(crate) fn range(
        key: impl Into<String>,
        value: impl ToString,
        constraint: impl AsRef<str>,
    ) -> Self {
        ConfigError::OutOfRange {
            key: key.into(),
            value: value.to_string(),
            constraint: constraint.as_ref().to_string(),
        }
    }
}

/// Most mounts (and so dampers) a rig may have.
pub const MAX_MOUNTS: usize = 16;

/// Fewest integration steps per excitation period that a scenario may have.
pub const MIN_STEPS_PER_PERIOD: f64 = 10.0;

/// Refuses an excitation frequency that the step cannot resolve: at or above the Nyquist
/// limit the sampled excitation aliases (at exactly 1/(2 dt) it is zero at every step), and
/// below 10 steps per period RK4's error is large (spec §6.1).
pub fn check_sampling(key: &str, f_hz: f64, dt_s: f64) -> Result<(), ConfigError> {
    if f_hz * dt_s * MIN_STEPS_PER_PERIOD > 1.0 {
        return Err(ConfigError::range(
            key,
            f_hz,
            format!(
                "must be <= {} Hz at dt_s = {dt_s}: at least {MIN_STEPS_PER_PERIOD} steps per period (Nyquist: {} Hz)",
                1.0 / (MIN_STEPS_PER_PERIOD * dt_s),
                0.5 / dt_s
            ),
        ));
    }
    Ok(())
}

/// Parses TOML text into `T`, mapping errors to [`ConfigError::Parse`].
pub fn parse_toml<T: for<'de> Deserialize<'de>>(text: &str) -> Result<T, ConfigError> {
    toml::from_str(text).map_err(|e| ConfigError::Parse(e.to_string().trim_end().to_string()))
}

fn positive(key: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(ConfigError::range(key, v, "must be finite and > 0"))
    }
}

pub(crate) fn non_negative(key: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(ConfigError::range(key, v, "must be finite and >= 0"))
    }
}

fn finite(key: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ConfigError::range(key, v, "must be finite"))
    }
}

/// Whole description of one rig: plant, damper, controllers and simulation settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigConfig {
    pub plant: PlantConfig,
    pub damper: DamperConfig,
    #[serde(default)]
    pub placement: Placement,
    #[serde(default)]
    pub force_tracking: ForceTrackingConfig,
    pub controller: ControllerConfig,
    #[serde(default)]
    pub simulation: SimulationConfig,
    #[serde(default)]
    pub excitation: ExcitationConfig,
    /// What the sensors add to the signals the controllers see (default: ideal sensors).
    #[serde(default, skip_serializing_if = "SensorsConfig::is_default")]
    pub sensors: SensorsConfig,
}

impl Default for RigConfig {
    /// The embedded `configs/rig.toml` (spec defaults).
    fn default() -> Self {
        parse_toml(DEFAULT_RIG_TOML).expect("embedded configs/rig.toml parses")
    }
}

impl RigConfig {
    /// Parses and validates TOML text.
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let c: RigConfig = parse_toml(text)?;
        c.validate()?;
        Ok(c)
    }

    /// Checks every physical and logical constraint; the error names the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.plant.validate()?;
        self.damper.validate("damper")?;
        self.force_tracking.validate()?;
        self.controller.check("controller", self.damper.i_max_a)?;
        self.simulation.validate()?;
        self.excitation.validate()?;
        self.sensors.validate("sensors")?;
        for (i, f) in self.excitation.frequencies().iter().enumerate() {
            check_sampling(
                &format!("excitation.frequencies_hz[{i}]"),
                *f,
                self.simulation.dt_s,
            )?;
        }
        let names: Vec<&str> = self.plant.mounts.iter().map(|m| m.name.as_str()).collect();
        for (i, n) in names.iter().enumerate() {
            if names[..i].contains(n) {
                return Err(ConfigError::range(
                    format!("plant.mounts[{i}].name"),
                    n,
                    "is used by another mount; mount names must be unique (they name trace columns and reports)",
                ));
            }
        }
        if let Placement::Single { position_m, .. } = self.placement {
            finite("placement.position_m[0]", position_m[0])?;
            finite("placement.position_m[1]", position_m[1])?;
        }
        Ok(())
    }
}

/// Rigid body, unbalance and mounts (spec §2, §5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantConfig {
    /// Engine (motor) + frame mass M_e \[kg\].
    pub engine_mass_kg: f64,
    /// Unbalance mass M_u \[kg\] (part of the moving body).
    pub unbalance_mass_kg: f64,
    /// Eccentricity e of the unbalance mass \[m\].
    pub eccentricity_m: f64,
    /// Pitch inertia I_θ about the lateral axis through the COG [kg·m²].
    pub pitch_inertia_kg_m2: f64,
    /// Roll inertia I_φ about the longitudinal axis through the COG [kg·m²].
    pub roll_inertia_kg_m2: f64,
    /// Unbalance location (a, b) from the COG \[m\].
    pub unbalance_offset_m: [f64; 2],
    /// Height of the shaft above the COG for the horizontal force component \[m\]; 0 = off.
    #[serde(default)]
    pub shaft_height_m: f64,
    /// Axis of the shaft: `x` gives a roll moment, `y` a pitch moment.
    #[serde(default)]
    pub shaft_axis: ShaftAxis,
    /// Set the rubber damping c_s to zero when MR dampers are fitted (semi-active only).
    #[serde(default)]
    pub replace_passive_damping: bool,
    /// Mounts at (x, y) with stiffness and damping each.
    pub mounts: Vec<MountConfig>,
}

impl PlantConfig {
    fn validate(&self) -> Result<(), ConfigError> {
        positive("plant.engine_mass_kg", self.engine_mass_kg)?;
        non_negative("plant.unbalance_mass_kg", self.unbalance_mass_kg)?;
        non_negative("plant.eccentricity_m", self.eccentricity_m)?;
        positive("plant.pitch_inertia_kg_m2", self.pitch_inertia_kg_m2)?;
        positive("plant.roll_inertia_kg_m2", self.roll_inertia_kg_m2)?;
        finite("plant.unbalance_offset_m[0]", self.unbalance_offset_m[0])?;
        finite("plant.unbalance_offset_m[1]", self.unbalance_offset_m[1])?;
        finite("plant.shaft_height_m", self.shaft_height_m)?;
        if self.mounts.is_empty() {
            return Err(ConfigError::range(
                "plant.mounts",
                "[]",
                "needs at least one mount",
            ));
        }
        if self.mounts.len() > MAX_MOUNTS {
            return Err(ConfigError::range(
                "plant.mounts",
                format!("{} mounts", self.mounts.len()),
                format!("at most {MAX_MOUNTS} mounts are supported"),
            ));
        }
        for (i, m) in self.mounts.iter().enumerate() {
            let k = format!("plant.mounts[{i}]");
            finite(&format!("{k}.position_m[0]"), m.position_m[0])?;
            finite(&format!("{k}.position_m[1]"), m.position_m[1])?;
            positive(&format!("{k}.stiffness_n_per_m"), m.stiffness_n_per_m)?;
            non_negative(&format!("{k}.damping_n_s_per_m"), m.damping_n_s_per_m)?;
        }
        // The three DOFs must be restrained: TᵀT must be non-singular.
        let mut t = nalgebra::Matrix3::<f64>::zeros();
        for m in &self.mounts {
            let v = nalgebra::Vector3::new(1.0, m.position_m[0], m.position_m[1]);
            t += v * v.transpose();
        }
        if t.determinant().abs() < 1e-12 {
            return Err(ConfigError::range(
                "plant.mounts",
                format!("{} mounts", self.mounts.len()),
                "mount positions must restrain bounce, pitch and roll (not all on one line)",
            ));
        }
        Ok(())
    }
}

/// Shaft axis of the unbalance rotor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ShaftAxis {
    #[default]
    X,
    Y,
}

/// One passive mount.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MountConfig {
    /// Name (`front`, `back`, `left`, `right`, ...).
    pub name: String,
    /// (x, y) from the COG \[m\]; x forward, y left.
    pub position_m: [f64; 2],
    /// Stiffness k_s [N/m].
    pub stiffness_n_per_m: f64,
    /// Damping c_s [N·s/m].
    pub damping_n_s_per_m: f64,
}

/// The MR damper: its drive (current range, coil lag) and its force model.
///
/// This is also the format of a damper model file (`--damper FILE`): the same keys at top level.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DamperConfig {
    /// Maximum coil current I_max \[A\].
    pub i_max_a: f64,
    /// First-order coil lag rate η [1/s]; `0` turns the lag off (I = I_cmd). This is also
    /// Spencer's command filter u̇ = −η(u − v) of a fitted damper: `fit` and `score` filter the
    /// record's command with it, the simulator its commanded current.
    pub coil_lag_per_s: f64,
    /// Fastest change of the current driver's output [A/s] (absent = no limit): the driver
    /// slews toward the commanded current, and the coil lag follows the driver.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slew_limit_a_per_s: Option<f64>,
    /// The terms of the test machine the damper was identified on (`fit`, `score`); the rig
    /// drops them.
    #[serde(default, skip_serializing_if = "TestMachine::is_none")]
    pub test_machine: TestMachine,
    /// The force model.
    pub model: DamperModelConfig,
}

/// What a damper test machine measures beside the damper's own force, F + F₀ + m·ẍ, and
/// how the record's acceleration was estimated for it. `fit` and `score` use these; the rig
/// drops them: a constant force only moves the static equilibrium that the equations of
/// motion are written about, and the fixture's kilograms are not part of the mount.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TestMachine {
    /// Static force offset \[N\]: a gas accumulator's preload, Spencer's −k1·x0.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub preload_n: f64,
    /// Mass between the load cell and the moving end \[kg\] (its m·ẍ is in the measured force).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub inertia_kg: f64,
    /// Cut-off of the zero-phase low-pass the acceleration was derived with \[Hz\]; `score`
    /// derives it the same way unless told otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cutoff_hz: Option<f64>,
}

impl TestMachine {
    fn is_none(&self) -> bool {
        *self == TestMachine::default()
    }

    fn validate(&self, key: &str) -> Result<(), ConfigError> {
        finite(&format!("{key}.preload_n"), self.preload_n)?;
        non_negative(&format!("{key}.inertia_kg"), self.inertia_kg)?;
        if let Some(c) = self.cutoff_hz {
            positive(&format!("{key}.cutoff_hz"), c)?;
        }
        Ok(())
    }
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

impl Default for DamperConfig {
    fn default() -> Self {
        RigConfig::default().damper
    }
}

impl DamperConfig {
    /// Parses and validates a damper model file.
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let d: DamperConfig = parse_toml(text)?;
        d.validate("")?;
        Ok(d)
    }

    /// Validates; `prefix` is the key path of this table (`damper` in a rig file).
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        let p = |k: &str| {
            if prefix.is_empty() {
                k.to_string()
            } else {
                format!("{prefix}.{k}")
            }
        };
        positive(&p("i_max_a"), self.i_max_a)?;
        non_negative(&p("coil_lag_per_s"), self.coil_lag_per_s)?;
        if let Some(s) = self.slew_limit_a_per_s {
            positive(&p("slew_limit_a_per_s"), s)?;
        }
        self.test_machine.validate(&p("test_machine"))?;
        self.model.validate(&p("model"))
    }
}

impl DamperModelConfig {
    /// Multiplies every force of the model by `k` (a weaker or stronger damper of the same
    /// shape, for robustness variants).
    pub fn scale_force(&mut self, k: f64) {
        match self {
            DamperModelConfig::Polynomial(p) => {
                for v in [&mut p.pos_b, &mut p.pos_c] {
                    v.iter_mut().for_each(|x| *x *= k);
                }
                for v in [&mut p.neg_b, &mut p.neg_c].into_iter().flatten() {
                    v.iter_mut().for_each(|x| *x *= k);
                }
                p.c_post = [p.c_post[0] * k, p.c_post[1] * k];
            }
            DamperModelConfig::HardPoint(h) => {
                for rows in std::iter::once(&mut h.pos_forces_n).chain(h.neg_forces_n.as_mut()) {
                    rows.iter_mut().flatten().for_each(|x| *x *= k);
                }
                h.c_post = [h.c_post[0] * k, h.c_post[1] * k];
            }
            DamperModelConfig::BoucWen(b) => b.force_scale *= k,
        }
    }
}

/// Damper force models (spec §3), tagged by `kind`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum DamperModelConfig {
    Polynomial(PolynomialConfig),
    HardPoint(HardPointConfig),
    BoucWen(BoucWenConfig),
}

impl DamperModelConfig {
    fn validate(&self, key: &str) -> Result<(), ConfigError> {
        match self {
            DamperModelConfig::Polynomial(p) => p.validate(key),
            DamperModelConfig::HardPoint(h) => h.validate(key),
            DamperModelConfig::BoucWen(b) => b.validate(key),
        }
    }

    /// Branch mode the simulator uses with this model.
    pub fn branch_mode(&self) -> crate::model::BranchMode {
        let (mode, a_s, band) = match self {
            DamperModelConfig::Polynomial(p) => (p.branch, p.accel_scale_m_s2, p.dead_band_m_s2),
            DamperModelConfig::HardPoint(h) => (h.branch, h.accel_scale_m_s2, h.dead_band_m_s2),
            DamperModelConfig::BoucWen(_) => (BranchKind::Mean, 1.0, 0.0),
        };
        match mode {
            BranchKind::Hard => crate::model::BranchMode::Hard { dead_band: band },
            BranchKind::Tanh => crate::model::BranchMode::Tanh { accel_scale: a_s },
            BranchKind::Mean => crate::model::BranchMode::Mean,
        }
    }
}

/// Branch selection (spec §3.1.6).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BranchKind {
    /// Sign of the previous-step acceleration with a dead band (the thesis form).
    Hard,
    /// tanh blend of the branches with scale `accel_scale_m_s2` (default).
    #[default]
    Tanh,
    /// Mean of both branches: no hysteresis.
    Mean,
}

fn default_accel_scale() -> f64 {
    2.0
}
fn default_dead_band() -> f64 {
    1e-3
}

/// Sixth-order (any order ≤ 10) polynomial with current-dependent coefficients (spec §3.1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolynomialConfig {
    /// Branch selection mode.
    #[serde(default)]
    pub branch: BranchKind,
    /// a_s of the tanh blend [m/s²].
    #[serde(default = "default_accel_scale")]
    pub accel_scale_m_s2: f64,
    /// Dead band of the hard switch [m/s²].
    #[serde(default = "default_dead_band")]
    pub dead_band_m_s2: f64,
    /// Validity limit v_lim [m/s]; linear tail beyond.
    pub v_lim_m_s: f64,
    /// c_post(I) = c_post\[0\] + c_post\[1\]·I \[N·s/m, N·s/(m·A)\].
    pub c_post: [f64; 2],
    /// b_i of the positive-acceleration branch, i = 0..n [N/(m/s)^i].
    pub pos_b: Vec<f64>,
    /// c_i of the positive-acceleration branch [N/(m/s)^i/A].
    pub pos_c: Vec<f64>,
    /// Negative branch; omitted = antisymmetric, a_i^neg = (−1)^(i+1) a_i^pos.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub neg_b: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub neg_c: Option<Vec<f64>>,
}

impl PolynomialConfig {
    fn validate(&self, key: &str) -> Result<(), ConfigError> {
        positive(&format!("{key}.v_lim_m_s"), self.v_lim_m_s)?;
        positive(&format!("{key}.accel_scale_m_s2"), self.accel_scale_m_s2)?;
        non_negative(&format!("{key}.dead_band_m_s2"), self.dead_band_m_s2)?;
        non_negative(&format!("{key}.c_post[0]"), self.c_post[0])?;
        finite(&format!("{key}.c_post[1]"), self.c_post[1])?;
        let n = self.pos_b.len();
        if n == 0 || n > crate::model::damper::MAX_COEFFS {
            return Err(ConfigError::range(
                format!("{key}.pos_b"),
                format!("{n} coefficients"),
                "needs 1 to 11 coefficients (order 0 to 10)",
            ));
        }
        let lens = [
            ("pos_c", Some(self.pos_c.len())),
            ("neg_b", self.neg_b.as_ref().map(Vec::len)),
            ("neg_c", self.neg_c.as_ref().map(Vec::len)),
        ];
        for (name, len) in lens {
            if let Some(l) = len {
                if l != n {
                    return Err(ConfigError::range(
                        format!("{key}.{name}"),
                        format!("{l} coefficients"),
                        format!("must have as many coefficients as pos_b ({n})"),
                    ));
                }
            }
        }
        if self.neg_b.is_some() != self.neg_c.is_some() {
            return Err(ConfigError::range(
                format!("{key}.neg_b"),
                "one of neg_b/neg_c",
                "give both neg_b and neg_c, or neither",
            ));
        }
        for (name, v) in [("pos_b", &self.pos_b), ("pos_c", &self.pos_c)] {
            for (i, x) in v.iter().enumerate() {
                finite(&format!("{key}.{name}[{i}]"), *x)?;
            }
        }
        for (name, v) in [("neg_b", &self.neg_b), ("neg_c", &self.neg_c)] {
            if let Some(v) = v {
                for (i, x) in v.iter().enumerate() {
                    finite(&format!("{key}.{name}[{i}]"), *x)?;
                }
            }
        }
        Ok(())
    }
}

/// Hard-point table (spec §3.1.5): forces at grid velocities, one row per current level.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HardPointConfig {
    #[serde(default)]
    pub branch: BranchKind,
    #[serde(default = "default_accel_scale")]
    pub accel_scale_m_s2: f64,
    #[serde(default = "default_dead_band")]
    pub dead_band_m_s2: f64,
    /// Ascending grid velocities [m/s].
    pub velocities_m_s: Vec<f64>,
    /// Ascending current levels \[A\].
    pub currents_a: Vec<f64>,
    /// Positive-branch forces, one row per current \[N\].
    pub pos_forces_n: Vec<Vec<f64>>,
    /// Negative branch; omitted = F_neg(v) = −F_pos(−v) (needs a symmetric velocity grid).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub neg_forces_n: Option<Vec<Vec<f64>>>,
    /// c_post(I) of the linear tail beyond the grid [N·s/m].
    pub c_post: [f64; 2],
}

impl Default for HardPointConfig {
    /// The table of spec §3.1.5.
    fn default() -> Self {
        HardPointConfig {
            branch: BranchKind::Tanh,
            accel_scale_m_s2: 2.0,
            dead_band_m_s2: 1e-3,
            velocities_m_s: vec![
                -0.15, -0.10, -0.05, -0.03, -0.02, -0.01, 0.0, 0.01, 0.02, 0.03, 0.05, 0.10, 0.15,
            ],
            currents_a: vec![0.0, 0.5, 1.0, 1.5],
            pos_forces_n: vec![
                vec![
                    -30.51, -24.53, -17.25, -14.22, -12.68, -11.13, -8.65, 0.50, 6.90, 8.61, 11.84,
                    20.21, 29.88,
                ],
                vec![
                    -57.95, -50.89, -42.62, -39.20, -37.47, -30.02, -9.36, 12.60, 28.57, 34.10,
                    37.77, 46.97, 57.37,
                ],
                vec![
                    -84.97, -76.84, -67.60, -63.79, -51.26, -28.57, -5.60, 17.10, 38.08, 54.38,
                    63.30, 73.31, 84.44,
                ],
                vec![
                    -111.58, -102.41, -92.21, -73.44, -50.34, -27.20, -4.04, 18.99, 41.44, 62.60,
                    88.04, 99.24, 111.10,
                ],
            ],
            neg_forces_n: None,
            c_post: [168.0, 42.0],
        }
    }
}

impl HardPointConfig {
    fn validate(&self, key: &str) -> Result<(), ConfigError> {
        positive(&format!("{key}.accel_scale_m_s2"), self.accel_scale_m_s2)?;
        non_negative(&format!("{key}.dead_band_m_s2"), self.dead_band_m_s2)?;
        let ascending = |name: &str, v: &[f64], min: usize| -> Result<(), ConfigError> {
            if v.len() < min {
                return Err(ConfigError::range(
                    format!("{key}.{name}"),
                    format!("{} values", v.len()),
                    format!("needs at least {min} values"),
                ));
            }
            for (i, w) in v.windows(2).enumerate() {
                if !(w[0].is_finite() && w[1].is_finite() && w[1] > w[0]) {
                    return Err(ConfigError::range(
                        format!("{key}.{name}[{}]", i + 1),
                        w[1],
                        "must be finite and strictly ascending",
                    ));
                }
            }
            Ok(())
        };
        ascending("velocities_m_s", &self.velocities_m_s, 2)?;
        ascending("currents_a", &self.currents_a, 1)?;
        let check_rows = |name: &str, rows: &[Vec<f64>]| -> Result<(), ConfigError> {
            if rows.len() != self.currents_a.len() {
                return Err(ConfigError::range(
                    format!("{key}.{name}"),
                    format!("{} rows", rows.len()),
                    "needs one row per current level",
                ));
            }
            for (r, row) in rows.iter().enumerate() {
                if row.len() != self.velocities_m_s.len() {
                    return Err(ConfigError::range(
                        format!("{key}.{name}[{r}]"),
                        format!("{} values", row.len()),
                        "needs one force per grid velocity",
                    ));
                }
                for (c, f) in row.iter().enumerate() {
                    finite(&format!("{key}.{name}[{r}][{c}]"), *f)?;
                }
            }
            Ok(())
        };
        check_rows("pos_forces_n", &self.pos_forces_n)?;
        match &self.neg_forces_n {
            Some(n) => check_rows("neg_forces_n", n)?,
            None => {
                let v = &self.velocities_m_s;
                let n = v.len();
                for i in 0..n {
                    if (v[i] + v[n - 1 - i]).abs() > 1e-12 {
                        return Err(ConfigError::range(
                            format!("{key}.velocities_m_s"),
                            v[i],
                            "an omitted neg_forces_n needs a velocity grid symmetric about 0",
                        ));
                    }
                }
            }
        }
        non_negative(&format!("{key}.c_post[0]"), self.c_post[0])?;
        finite(&format!("{key}.c_post[1]"), self.c_post[1])
    }
}

/// Spencer et al. (1997) modified Bouc–Wen model, parameters in SI before scaling (spec §3.2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoucWenConfig {
    /// Scale s_F applied to every force-type parameter (c0a, c0b, k0, c1a, c1b, k1, αa, αb).
    pub force_scale: f64,
    /// Command voltage per coil current [V/A].
    pub volts_per_amp: f64,
    /// [N·s/m]
    pub c0a: f64,
    /// [N·s/(m·V)]
    pub c0b: f64,
    /// [N/m]
    pub k0: f64,
    /// [N·s/m]
    pub c1a: f64,
    /// [N·s/(m·V)]
    pub c1b: f64,
    /// [N/m]
    pub k1: f64,
    /// [N/m]
    pub alpha_a: f64,
    /// [N/(m·V)]
    pub alpha_b: f64,
    /// [1/m²]
    pub gamma: f64,
    /// [1/m²]
    pub beta: f64,
    /// [-]
    pub a: f64,
    /// [-]
    pub n: f64,
}

impl Default for BoucWenConfig {
    /// Spencer's published parameters in SI, scaled as in spec §3.1.4.
    fn default() -> Self {
        BoucWenConfig {
            force_scale: 0.08,
            volts_per_amp: 1.5,
            c0a: 2.10e3,
            c0b: 3.50e2,
            k0: 4.69e3,
            c1a: 2.83e4,
            c1b: 2.95e2,
            k1: 5.00e2,
            alpha_a: 1.40e4,
            alpha_b: 6.95e4,
            gamma: 3.63e6,
            beta: 3.63e6,
            a: 301.0,
            n: 2.0,
        }
    }
}

impl BoucWenConfig {
    fn validate(&self, key: &str) -> Result<(), ConfigError> {
        positive(&format!("{key}.force_scale"), self.force_scale)?;
        non_negative(&format!("{key}.volts_per_amp"), self.volts_per_amp)?;
        for (n, v) in [("c0a", self.c0a), ("c1a", self.c1a), ("n", self.n)] {
            positive(&format!("{key}.{n}"), v)?;
        }
        for (n, v) in [
            ("c0b", self.c0b),
            ("k0", self.k0),
            ("c1b", self.c1b),
            ("k1", self.k1),
            ("alpha_a", self.alpha_a),
            ("alpha_b", self.alpha_b),
            ("gamma", self.gamma),
            ("a", self.a),
        ] {
            non_negative(&format!("{key}.{n}"), v)?;
        }
        finite(&format!("{key}.beta"), self.beta)
    }
}

/// Where the MR dampers sit and what their controllers see (spec §1, §2.6).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Placement {
    /// One damper in parallel with every mount, each with its own local controller (default).
    #[default]
    PerMount,
    /// One damper at `position_m`, driven by the body's vertical signals (z̈, ż) or by its own
    /// local signals.
    Single {
        /// (x, y) of the damper \[m\].
        position_m: [f64; 2],
        /// `body` (default) or `local`.
        #[serde(default)]
        feedback: Feedback,
    },
}

/// Feedback signals of a single damper.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Feedback {
    #[default]
    Body,
    Local,
}

/// Inner force-tracking PI (spec §4.2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ForceTrackingConfig {
    /// Proportional gain Kp_f [A/N].
    pub kp_a_per_n: f64,
    /// Integral gain Ki_f [A/(N·s)].
    pub ki_a_per_n_s: f64,
}

impl Default for ForceTrackingConfig {
    fn default() -> Self {
        ForceTrackingConfig {
            kp_a_per_n: 0.005,
            ki_a_per_n_s: 5.0,
        }
    }
}

impl ForceTrackingConfig {
    /// Non-negative gains, under the key `force_tracking`.
    pub fn validate(&self) -> Result<(), ConfigError> {
        non_negative("force_tracking.kp_a_per_n", self.kp_a_per_n)?;
        non_negative("force_tracking.ki_a_per_n_s", self.ki_a_per_n_s)
    }
}

fn default_tau_d() -> f64 {
    1e-3
}

/// Outer controllers (spec §4.3, §4.4), tagged by `kind`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum ControllerConfig {
    /// No MR damper force at all: the passive mount, the baseline of every reduction.
    Passive,
    /// Dampers fitted at 0 A.
    PassiveOff,
    /// Dampers fitted at I_max.
    PassiveOn,
    /// Dampers at a constant current \[A\].
    Constant { current_a: f64 },
    /// PID on mount acceleration with a filtered derivative.
    Pid(PidConfig),
    /// Fuzzy gain-scheduled PID (zero-order Sugeno on Kp and Ki).
    FuzzyPid(FuzzyPidConfig),
    /// Skyhook: continuous (desired force c_sky·v) or on-off (I_max when v_abs·v_rel > 0).
    Skyhook(SkyhookConfig),
    /// Balance logic (spec §4.6): the damper works only while z·ż < 0.
    Balance(BalanceConfig),
    /// Current or skyhook gain scheduled on a first-order envelope of a mount signal.
    Scheduled(ScheduledConfig),
}

impl ControllerConfig {
    /// Stable name used in reports and on the command line.
    pub fn name(&self) -> &'static str {
        match self {
            ControllerConfig::Passive => "passive",
            ControllerConfig::PassiveOff => "passive-off",
            ControllerConfig::PassiveOn => "passive-on",
            ControllerConfig::Constant { .. } => "constant",
            ControllerConfig::Pid(_) => "pid",
            ControllerConfig::FuzzyPid(_) => "fuzzy-pid",
            ControllerConfig::Skyhook(_) => "skyhook",
            ControllerConfig::Balance(_) => "balance",
            ControllerConfig::Scheduled(_) => "scheduled",
        }
    }

    /// The physical limits of a controller of any family, under the key `key` (the rig's
    /// `controller`, a run's `base`, a gain set's `controller_config`, a decoded genome):
    /// non-negative gains, positive time constants, ordered breakpoints, a balance gain in
    /// [0, 1], rule values in [0, 1], table shapes that match, and currents within
    /// [0, `i_max`]. Every way into mrtune goes through this one function.
    pub fn check(&self, key: &str, i_max: f64) -> Result<(), ConfigError> {
        self.validate(key)?;
        let over = |k: String, v: f64| {
            if v > i_max {
                Err(ConfigError::range(
                    k,
                    v,
                    format!("must be within the coil's range [0, {i_max}] A (damper.i_max_a)"),
                ))
            } else {
                Ok(())
            }
        };
        match self {
            ControllerConfig::Constant { current_a } => {
                over(format!("{key}.current_a"), *current_a)
            }
            ControllerConfig::Scheduled(c) if c.output == ScheduleKind::Current => {
                for (i, v) in c.values.iter().enumerate() {
                    over(format!("{key}.values[{i}]"), *v)?;
                }
                Ok(())
            }
            _ => Ok(()),
        }
    }

    fn validate(&self, key: &str) -> Result<(), ConfigError> {
        match self {
            ControllerConfig::Constant { current_a } => {
                non_negative(&format!("{key}.current_a"), *current_a)
            }
            ControllerConfig::Pid(p) => p.validate(key),
            ControllerConfig::FuzzyPid(f) => f.validate(key),
            ControllerConfig::Skyhook(s) => {
                non_negative(&format!("{key}.c_sky_n_s_per_m"), s.c_sky_n_s_per_m)
            }
            ControllerConfig::Balance(b) => {
                non_negative(&format!("{key}.gain"), b.gain)?;
                if b.gain > 1.0 {
                    return Err(ConfigError::range(
                        format!("{key}.gain"),
                        b.gain,
                        "must be in [0, 1] (the fraction of the spring force cancelled)",
                    ));
                }
                Ok(())
            }
            ControllerConfig::Scheduled(c) => c.validate(key),
            _ => Ok(()),
        }
    }
}

/// PID gains on e = −z̈_i (spec §4.3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PidConfig {
    /// Kp \[kg\].
    pub kp: f64,
    /// Ki [N·s/m].
    pub ki: f64,
    /// Kd [kg·s].
    pub kd: f64,
    /// Derivative filter time constant τ_d \[s\].
    #[serde(default = "default_tau_d")]
    pub derivative_filter_s: f64,
    /// Leak time constant of the integrator \[s\]; absent = pure integrator.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub integrator_leak_s: Option<f64>,
    /// Anti-windup: the integrator ∫e dt (a velocity) is clamped to ± this [m/s]; absent =
    /// unclamped.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub integral_limit_m_s: Option<f64>,
    /// Washout of the acceleration input: a first-order high-pass with this time constant
    /// \[s\] removes an accelerometer's offset before the law sees it; absent = none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input_washout_s: Option<f64>,
}

impl Default for PidConfig {
    fn default() -> Self {
        PidConfig {
            kp: 10.0,
            ki: 2000.0,
            kd: 0.0,
            derivative_filter_s: 1e-3,
            integrator_leak_s: None,
            integral_limit_m_s: None,
            input_washout_s: None,
        }
    }
}

/// The integrator and input settings every integrating controller shares, checked under
/// `key`.
fn check_integrator(
    key: &str,
    leak_s: Option<f64>,
    limit_m_s: Option<f64>,
    washout_s: Option<f64>,
) -> Result<(), ConfigError> {
    if let Some(t) = leak_s {
        positive(&format!("{key}.integrator_leak_s"), t)?;
    }
    if let Some(l) = limit_m_s {
        positive(&format!("{key}.integral_limit_m_s"), l)?;
    }
    if let Some(w) = washout_s {
        positive(&format!("{key}.input_washout_s"), w)?;
    }
    Ok(())
}

impl PidConfig {
    fn validate(&self, key: &str) -> Result<(), ConfigError> {
        non_negative(&format!("{key}.kp"), self.kp)?;
        non_negative(&format!("{key}.ki"), self.ki)?;
        non_negative(&format!("{key}.kd"), self.kd)?;
        non_negative(
            &format!("{key}.derivative_filter_s"),
            self.derivative_filter_s,
        )?;
        check_integrator(
            key,
            self.integrator_leak_s,
            self.integral_limit_m_s,
            self.input_washout_s,
        )
    }
}

/// Sugeno output label of a rule.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Label {
    S,
    M,
    B,
}

impl Label {
    /// Index into the output constants [S, M, B].
    pub fn index(self) -> usize {
        match self {
            Label::S => 0,
            Label::M => 1,
            Label::B => 2,
        }
    }
}

/// The consequent of one rule: a label of the output constants, or a number λ in [0, 1] that
/// places the output between S and B (K = K_S + (K_B − K_S)·λ), which is what a tuned rule
/// table holds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(untagged)]
pub enum Rule {
    Label(Label),
    Value(f64),
}

impl<'de> Deserialize<'de> for Rule {
    /// `"S"`, `"M"`, `"B"` or a number, with a message that says so (serde's untagged enums
    /// only say "did not match any variant").
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl serde::de::Visitor<'_> for V {
            type Value = Rule;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str(
                    "a rule consequent: the label \"S\", \"M\" or \"B\", or a number λ in [0, 1]",
                )
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<Rule, E> {
                match v {
                    "S" => Ok(Rule::Label(Label::S)),
                    "M" => Ok(Rule::Label(Label::M)),
                    "B" => Ok(Rule::Label(Label::B)),
                    _ => Err(E::custom(format!(
                        "unknown rule label `{v}`: expected \"S\", \"M\" or \"B\", or a number λ in [0, 1]"
                    ))),
                }
            }
            fn visit_f64<E: serde::de::Error>(self, v: f64) -> Result<Rule, E> {
                Ok(Rule::Value(v))
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<Rule, E> {
                Ok(Rule::Value(v as f64))
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<Rule, E> {
                Ok(Rule::Value(v as f64))
            }
        }
        d.deserialize_any(V)
    }
}

impl Rule {
    /// The output this rule gives with the constants [S, M, B].
    pub fn output(self, out: &[f64; 3]) -> f64 {
        match self {
            Rule::Label(l) => out[l.index()],
            Rule::Value(x) => out[0] + (out[2] - out[0]) * x,
        }
    }

    /// λ of the rule: S = 0, M = 0.5, B = 1 for labels.
    pub fn lambda(self) -> f64 {
        match self {
            Rule::Label(Label::S) => 0.0,
            Rule::Label(Label::M) => 0.5,
            Rule::Label(Label::B) => 1.0,
            Rule::Value(x) => x,
        }
    }
}

/// What the fuzzy PID schedules on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FuzzyInputs {
    /// The signed mount acceleration and velocity (spec §4.4).
    #[default]
    Signed,
    /// First-order envelopes of |z̈_i| and |ż_i| (spec §4.6): where the engine is in its band.
    Envelope,
}

fn is_default<T: Default + PartialEq>(x: &T) -> bool {
    *x == T::default()
}

fn default_envelope_tau() -> f64 {
    0.05
}

fn is_default_envelope_tau(x: &f64) -> bool {
    *x == default_envelope_tau()
}

/// Fuzzy gain-scheduled PID (spec §4.4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FuzzyPidConfig {
    /// Normalisation A_n of the acceleration input [m/s²].
    pub accel_norm_m_s2: f64,
    /// Normalisation V_n of the velocity input [m/s].
    pub vel_norm_m_s: f64,
    /// Centres of the triangular membership functions of the normalised acceleration, ascending
    /// in [−1, 1] (neighbours define the feet; the outer ones saturate).
    pub accel_breakpoints: Vec<f64>,
    /// Centres of the membership functions of the normalised velocity.
    pub vel_breakpoints: Vec<f64>,
    /// Output constants of Kp for labels \[S, M, B\] \[kg\].
    pub kp_out: [f64; 3],
    /// Output constants of Ki for labels [S, M, B] [N·s/m].
    pub ki_out: [f64; 3],
    /// Fixed Kd [kg·s].
    #[serde(default)]
    pub kd: f64,
    /// Derivative filter τ_d \[s\].
    #[serde(default = "default_tau_d")]
    pub derivative_filter_s: f64,
    /// Kp rule table: row per acceleration set, column per velocity set; each entry a label
    /// (`"S"`, `"M"`, `"B"`) or a number λ in [0, 1].
    pub kp_rules: Vec<Vec<Rule>>,
    /// Ki rule table.
    pub ki_rules: Vec<Vec<Rule>>,
    /// Signed inputs (default) or envelopes of |z̈| and |ż|.
    #[serde(default, skip_serializing_if = "is_default")]
    pub inputs: FuzzyInputs,
    /// Time constant of the input envelopes \[s\] (with `inputs = "envelope"`).
    #[serde(
        default = "default_envelope_tau",
        skip_serializing_if = "is_default_envelope_tau"
    )]
    pub envelope_tau_s: f64,
    /// Leak time constant of the integrator \[s\]; absent = pure integrator (spec §4's
    /// pitfall: a pure integrator of a measured acceleration drifts with any offset).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub integrator_leak_s: Option<f64>,
    /// Anti-windup clamp of the integrator [m/s]; absent = unclamped.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub integral_limit_m_s: Option<f64>,
    /// Washout (first-order high-pass) of the acceleration input \[s\]; absent = none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input_washout_s: Option<f64>,
}

impl Default for FuzzyPidConfig {
    fn default() -> Self {
        const S: Rule = Rule::Label(Label::S);
        const M: Rule = Rule::Label(Label::M);
        const B: Rule = Rule::Label(Label::B);
        FuzzyPidConfig {
            accel_norm_m_s2: 5.0,
            vel_norm_m_s: 0.05,
            accel_breakpoints: vec![-1.0, -0.5, 0.0, 0.5, 1.0],
            vel_breakpoints: vec![-1.0, -0.5, 0.0, 0.5, 1.0],
            kp_out: [2.0, 6.0, 10.0],
            ki_out: [500.0, 1250.0, 2000.0],
            kd: 0.0,
            derivative_filter_s: 1e-3,
            kp_rules: vec![
                vec![B, B, M, S, S],
                vec![B, M, S, S, S],
                vec![M, S, S, S, M],
                vec![S, S, S, M, B],
                vec![S, S, M, B, B],
            ],
            ki_rules: vec![
                vec![B, M, S, M, B],
                vec![B, M, S, M, B],
                vec![B, M, M, M, B],
                vec![B, M, S, M, B],
                vec![B, M, S, M, B],
            ],
            inputs: FuzzyInputs::Signed,
            envelope_tau_s: default_envelope_tau(),
            integrator_leak_s: None,
            integral_limit_m_s: None,
            input_washout_s: None,
        }
    }
}

impl FuzzyPidConfig {
    fn validate(&self, key: &str) -> Result<(), ConfigError> {
        positive(&format!("{key}.accel_norm_m_s2"), self.accel_norm_m_s2)?;
        positive(&format!("{key}.vel_norm_m_s"), self.vel_norm_m_s)?;
        non_negative(&format!("{key}.kd"), self.kd)?;
        non_negative(
            &format!("{key}.derivative_filter_s"),
            self.derivative_filter_s,
        )?;
        check_integrator(
            key,
            self.integrator_leak_s,
            self.integral_limit_m_s,
            self.input_washout_s,
        )?;
        for (name, bp) in [
            ("accel_breakpoints", &self.accel_breakpoints),
            ("vel_breakpoints", &self.vel_breakpoints),
        ] {
            if bp.len() < 2 || bp.len() > crate::control::fuzzy::MAX_SETS {
                return Err(ConfigError::range(
                    format!("{key}.{name}"),
                    format!("{} values", bp.len()),
                    "needs 2 to 9 membership functions",
                ));
            }
            for (i, w) in bp.windows(2).enumerate() {
                if !(w[0].is_finite() && w[1].is_finite() && w[1] >= w[0]) {
                    return Err(ConfigError::range(
                        format!("{key}.{name}[{}]", i + 1),
                        w[1],
                        "breakpoints must be finite and non-decreasing",
                    ));
                }
            }
            if bp[0] >= bp[bp.len() - 1] {
                return Err(ConfigError::range(
                    format!("{key}.{name}"),
                    format!("[{}, {}]", bp[0], bp[bp.len() - 1]),
                    "the first breakpoint must be below the last",
                ));
            }
            if bp[0] < -1.0 || bp[bp.len() - 1] > 1.0 {
                return Err(ConfigError::range(
                    format!("{key}.{name}"),
                    format!("[{}, {}]", bp[0], bp[bp.len() - 1]),
                    "breakpoints must lie in [-1, 1] (inputs are normalised and clipped)",
                ));
            }
        }
        for (name, o) in [("kp_out", &self.kp_out), ("ki_out", &self.ki_out)] {
            for (i, v) in o.iter().enumerate() {
                non_negative(&format!("{key}.{name}[{i}]"), *v)?;
            }
        }
        for (name, r) in [("kp_rules", &self.kp_rules), ("ki_rules", &self.ki_rules)] {
            if r.len() != self.accel_breakpoints.len()
                || r.iter().any(|row| row.len() != self.vel_breakpoints.len())
            {
                return Err(ConfigError::range(
                    format!("{key}.{name}"),
                    format!("{} rows", r.len()),
                    "needs one row per acceleration set and one column per velocity set",
                ));
            }
            for (j, row) in r.iter().enumerate() {
                for (k, x) in row.iter().enumerate() {
                    if let Rule::Value(v) = x {
                        if !(0.0..=1.0).contains(v) {
                            return Err(ConfigError::range(
                                format!("{key}.{name}[{j}][{k}]"),
                                v,
                                "a numeric consequent must lie in [0, 1] (0 = S, 1 = B)",
                            ));
                        }
                    }
                }
            }
        }
        positive(&format!("{key}.envelope_tau_s"), self.envelope_tau_s)?;
        Ok(())
    }
}

/// Skyhook variants.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SkyhookMode {
    #[default]
    Continuous,
    OnOff,
}

/// Skyhook settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SkyhookConfig {
    /// Sky damping c_sky [N·s/m] (continuous mode).
    pub c_sky_n_s_per_m: f64,
    #[serde(default)]
    pub mode: SkyhookMode,
}

impl Default for SkyhookConfig {
    fn default() -> Self {
        SkyhookConfig {
            c_sky_n_s_per_m: 2000.0,
            mode: SkyhookMode::Continuous,
        }
    }
}

/// Most breakpoints of a scheduled controller (`control::scheduled::MAX_BREAKPOINTS`).
pub const MAX_SCHEDULE_BREAKPOINTS: usize = 8;

/// Balance-logic form.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BalanceMode {
    /// I_max while z·ż < 0, else 0.
    #[default]
    OnOff,
    /// F_mr,d = −g·k·z while z·ż < 0, tracked by the force PI.
    Continuous,
}

fn unit_gain() -> f64 {
    1.0
}

/// Balance logic settings (spec §4.6).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BalanceConfig {
    #[serde(default)]
    pub mode: BalanceMode,
    /// Fraction g of the spring force cancelled in the continuous form [-], in [0, 1].
    #[serde(default = "unit_gain")]
    pub gain: f64,
}

impl Default for BalanceConfig {
    fn default() -> Self {
        BalanceConfig {
            mode: BalanceMode::OnOff,
            gain: 1.0,
        }
    }
}

/// The mount signal a scheduled controller's envelope follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EnvelopeSignal {
    /// |z̈_i| [m/s²].
    #[default]
    Accel,
    /// |ż_i| [m/s].
    Velocity,
    /// |z_i| \[m\].
    Displacement,
    /// The engine speed \[Hz\], an ECU signal: the schedule knows where the engine is in
    /// its band without looking at the response it shapes, so it has one state at each
    /// speed, whether the engine runs up or down.
    Speed,
}

/// What a schedule's values mean.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ScheduleKind {
    /// Coil current \[A\].
    #[default]
    Current,
    /// Skyhook coefficient [N·s/m] (F_mr,d = value·ż, tracked by the force PI).
    Skyhook,
}

/// Envelope-scheduled controller (spec §4.6).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScheduledConfig {
    /// Signal whose first-order envelope schedules the output.
    #[serde(default)]
    pub input: EnvelopeSignal,
    /// What the values are (current or skyhook gain).
    #[serde(default)]
    pub output: ScheduleKind,
    /// Envelope time constant τ \[s\], > 0.
    pub envelope_tau_s: f64,
    /// Breakpoints of the envelope, non-decreasing, in the input's unit (1 to 8).
    pub breakpoints: Vec<f64>,
    /// Schedule value at each breakpoint (A or N·s/m); linear in between, held beyond.
    pub values: Vec<f64>,
    /// Width of the hysteresis band on the (filtered) input, in its unit (0 = none): a
    /// rising input is read h/2 low and a falling one h/2 high (a play operator), so that a
    /// step at b switches up at b + h/2 and back at b − h/2.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub hysteresis: f64,
}

impl Default for ScheduledConfig {
    /// The causal scheduler of spec §4.6: I_max while the |z̈| envelope (τ = 0.05 s) is below
    /// 1 m/s², else 0, as four breakpoints so that the tuner has room to shape it.
    fn default() -> Self {
        ScheduledConfig {
            input: EnvelopeSignal::Accel,
            output: ScheduleKind::Current,
            envelope_tau_s: 0.05,
            breakpoints: vec![0.5, 1.0, 1.0, 2.0],
            values: vec![1.5, 1.5, 0.0, 0.0],
            hysteresis: 0.0,
        }
    }
}

impl ScheduledConfig {
    /// The speed-scheduled default: the current as a function of engine speed, full current
    /// up to 8 Hz (through the rig's resonance), falling to 0 A by 12 Hz (isolation above).
    pub fn speed_default() -> Self {
        ScheduledConfig {
            input: EnvelopeSignal::Speed,
            output: ScheduleKind::Current,
            envelope_tau_s: 0.01,
            breakpoints: vec![6.0, 8.0, 10.0, 12.0],
            values: vec![1.5, 1.5, 0.5, 0.0],
            hysteresis: 0.0,
        }
    }
}

impl ScheduledConfig {
    fn validate(&self, key: &str) -> Result<(), ConfigError> {
        positive(&format!("{key}.envelope_tau_s"), self.envelope_tau_s)?;
        let n = self.breakpoints.len();
        if !(1..=MAX_SCHEDULE_BREAKPOINTS).contains(&n) {
            return Err(ConfigError::range(
                format!("{key}.breakpoints"),
                format!("{n} values"),
                format!("needs 1 to {} breakpoints", MAX_SCHEDULE_BREAKPOINTS),
            ));
        }
        if self.values.len() != n {
            return Err(ConfigError::range(
                format!("{key}.values"),
                format!("{} values", self.values.len()),
                format!("needs one value per breakpoint ({n})"),
            ));
        }
        for (i, b) in self.breakpoints.iter().enumerate() {
            non_negative(&format!("{key}.breakpoints[{i}]"), *b)?;
            if i > 0 && *b < self.breakpoints[i - 1] {
                return Err(ConfigError::range(
                    format!("{key}.breakpoints[{i}]"),
                    b,
                    "breakpoints must not decrease",
                ));
            }
        }
        for (i, v) in self.values.iter().enumerate() {
            non_negative(&format!("{key}.values[{i}]"), *v)?;
        }
        non_negative(&format!("{key}.hysteresis"), self.hysteresis)?;
        let last = self.breakpoints[n - 1];
        if self.hysteresis > last {
            return Err(ConfigError::range(
                format!("{key}.hysteresis"),
                self.hysteresis,
                format!(
                    "is wider than the schedule's range [0, {last}] (its last breakpoint): the band would hide the whole schedule"
                ),
            ));
        }
        Ok(())
    }
}

/// Integrator, run length, metric window and divergence bounds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulationConfig {
    /// Fixed RK4 step \[s\].
    pub dt_s: f64,
    /// Controller period as a whole number of steps (zero-order hold in between).
    #[serde(default = "one")]
    pub control_every_steps: u32,
    /// Controller sample rate \[Hz\] with a zero-order hold in between, independent of the
    /// step (so a halved step keeps the controller): each sample is taken at the first step at
    /// or after k/rate. At most 1/dt; not together with `control_every_steps`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub control_rate_hz: Option<f64>,
    /// Simulated time from rest \[s\].
    pub duration_s: f64,
    /// Metric window (t0, t1]: samples with t0 < t ≤ t1 \[s\].
    pub window_s: [f64; 2],
    /// A run whose |bounce| exceeds this is infeasible \[m\].
    pub max_displacement_m: f64,
    /// A run whose |pitch| or |roll| exceeds this is infeasible \[rad\].
    pub max_angle_rad: f64,
}

fn one() -> u32 {
    1
}

impl Default for SimulationConfig {
    fn default() -> Self {
        SimulationConfig {
            dt_s: 1e-4,
            control_every_steps: 1,
            control_rate_hz: None,
            duration_s: 3.0,
            window_s: [1.0, 3.0],
            max_displacement_m: 0.05,
            max_angle_rad: 0.5,
        }
    }
}

impl SimulationConfig {
    /// Validates with the key prefix `simulation`.
    pub fn validate(&self) -> Result<(), ConfigError> {
        positive("simulation.dt_s", self.dt_s)?;
        if self.dt_s > 1e-2 {
            return Err(ConfigError::range(
                "simulation.dt_s",
                self.dt_s,
                "must be <= 0.01 s (RK4 on this rig needs small steps, see spec §6)",
            ));
        }
        if self.control_every_steps == 0 {
            return Err(ConfigError::range(
                "simulation.control_every_steps",
                0,
                "must be >= 1",
            ));
        }
        if let Some(r) = self.control_rate_hz {
            positive("simulation.control_rate_hz", r)?;
            if r * self.dt_s > 1.0 + 1e-9 {
                return Err(ConfigError::range(
                    "simulation.control_rate_hz",
                    r,
                    format!(
                        "is above the simulation's step rate 1/dt = {} Hz: a controller cannot sample faster than the plant is integrated",
                        1.0 / self.dt_s
                    ),
                ));
            }
            if self.control_every_steps != 1 {
                return Err(ConfigError::range(
                    "simulation.control_rate_hz",
                    r,
                    "sets the controller period; remove simulation.control_every_steps",
                ));
            }
        }
        positive("simulation.duration_s", self.duration_s)?;
        let [t0, t1] = self.window_s;
        if !(t0.is_finite()
            && t1.is_finite()
            && t0 >= 0.0
            && t1 > t0
            && t1 <= self.duration_s + 1e-12)
        {
            return Err(ConfigError::range(
                "simulation.window_s",
                format!("[{t0}, {t1}]"),
                format!(
                    "window must satisfy 0 <= t0 < t1 <= duration_s ({})",
                    self.duration_s
                ),
            ));
        }
        if (t1 - t0) < self.dt_s {
            return Err(ConfigError::range(
                "simulation.window_s",
                format!("[{t0}, {t1}]"),
                "window must hold at least one step",
            ));
        }
        if self.duration_s / self.dt_s > 1e9 {
            return Err(ConfigError::range(
                "simulation.dt_s",
                self.dt_s,
                format!(
                    "gives more than 1e9 steps over duration_s = {} s",
                    self.duration_s
                ),
            ));
        }
        positive("simulation.max_displacement_m", self.max_displacement_m)?;
        positive("simulation.max_angle_rad", self.max_angle_rad)
    }

    /// Number of steps of a run.
    pub fn steps(&self) -> usize {
        (self.duration_s / self.dt_s).round() as usize
    }
}

/// Excitation frequencies: a list, a sweep, and an optional run-up.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExcitationConfig {
    /// Excitation frequencies \[Hz\], each a scenario.
    pub frequencies_hz: Vec<f64>,
    /// A stepped sweep appended to `frequencies_hz` (transmissibility curves).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sweep: Option<SweepConfig>,
    /// Linear frequency ramp from `from_hz` to each scenario frequency over `ramp_s`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub run_up: Option<RunUpConfig>,
}

impl Default for ExcitationConfig {
    fn default() -> Self {
        ExcitationConfig {
            frequencies_hz: vec![5.0, 10.0],
            sweep: None,
            run_up: None,
        }
    }
}

/// Stepped frequency sweep.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepConfig {
    pub start_hz: f64,
    pub stop_hz: f64,
    pub count: usize,
    /// `linear` (default) or `log` spacing.
    #[serde(default)]
    pub log: bool,
}

/// Linear run-up of the rotor speed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunUpConfig {
    /// Start frequency \[Hz\].
    pub from_hz: f64,
    /// Ramp duration \[s\].
    pub ramp_s: f64,
}

impl RunUpConfig {
    /// A start frequency ≥ 0 and a ramp that takes time (> 0 s: a ramp of 0 s is a jump, and
    /// scored nothing); `key` is the table's path.
    pub fn validate(&self, key: &str) -> Result<(), ConfigError> {
        non_negative(&format!("{key}.from_hz"), self.from_hz)?;
        positive(&format!("{key}.ramp_s"), self.ramp_s)
    }
}

impl ExcitationConfig {
    fn validate(&self) -> Result<(), ConfigError> {
        for (i, f) in self.frequencies_hz.iter().enumerate() {
            positive(&format!("excitation.frequencies_hz[{i}]"), *f)?;
        }
        if let Some(s) = &self.sweep {
            positive("excitation.sweep.start_hz", s.start_hz)?;
            positive("excitation.sweep.stop_hz", s.stop_hz)?;
            if s.count == 0 {
                return Err(ConfigError::range(
                    "excitation.sweep.count",
                    0,
                    "must be >= 1",
                ));
            }
        }
        if self.frequencies().is_empty() {
            return Err(ConfigError::range(
                "excitation.frequencies_hz",
                "[]",
                "needs at least one frequency (or a sweep)",
            ));
        }
        if let Some(r) = &self.run_up {
            r.validate("excitation.run_up")?;
        }
        Ok(())
    }

    /// All scenario frequencies in order: the list, then the sweep.
    pub fn frequencies(&self) -> Vec<f64> {
        let mut f = self.frequencies_hz.clone();
        if let Some(s) = &self.sweep {
            for k in 0..s.count {
                let u = if s.count == 1 {
                    0.0
                } else {
                    k as f64 / (s.count - 1) as f64
                };
                f.push(if s.log {
                    s.start_hz * libm::pow(s.stop_hz / s.start_hz, u)
                } else {
                    s.start_hz + u * (s.stop_hz - s.start_hz)
                });
            }
        }
        f
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_rig_toml_parses_validates_and_matches_library_defaults() {
        let c = RigConfig::default();
        c.validate().unwrap();
        assert_eq!(c.force_tracking, ForceTrackingConfig::default());
        assert_eq!(c.simulation, SimulationConfig::default());
        assert_eq!(c.excitation, ExcitationConfig::default());
        assert_eq!(c.controller, ControllerConfig::Pid(PidConfig::default()));
        assert_eq!(c.plant.mounts.len(), 4);
    }

    #[test]
    fn unknown_key_is_rejected_with_its_name() {
        let text = DEFAULT_RIG_TOML.replace("engine_mass_kg", "engine_mass_kgg");
        let e = RigConfig::from_toml(&text).unwrap_err().to_string();
        assert!(e.contains("engine_mass_kgg"), "{e}");
    }

    #[test]
    fn negative_mass_names_the_key() {
        let mut c = RigConfig::default();
        c.plant.engine_mass_kg = -1.0;
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains("plant.engine_mass_kg"), "{e}");
    }

    #[test]
    fn collinear_mounts_are_rejected() {
        let mut c = RigConfig::default();
        for m in &mut c.plant.mounts {
            m.position_m[1] = 0.0;
        }
        assert!(c.validate().is_err());
    }
}
