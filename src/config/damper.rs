//! The MR damper: its drive, its force models (polynomial, hard-point table, Bouc–Wen) and
//! what a test machine measures beside it (spec §3).

use super::*;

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

    pub(super) fn validate(&self, key: &str) -> Result<(), ConfigError> {
        finite(&format!("{key}.preload_n"), self.preload_n)?;
        non_negative(&format!("{key}.inertia_kg"), self.inertia_kg)?;
        if let Some(c) = self.cutoff_hz {
            positive(&format!("{key}.cutoff_hz"), c)?;
        }
        Ok(())
    }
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
    pub(super) fn validate(&self, key: &str) -> Result<(), ConfigError> {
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
    pub(super) fn validate(&self, key: &str) -> Result<(), ConfigError> {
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
    pub(super) fn validate(&self, key: &str) -> Result<(), ConfigError> {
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
    pub(super) fn validate(&self, key: &str) -> Result<(), ConfigError> {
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
