//! The fuzzy gain-scheduled PID and its rule tables (spec §4.4).

use super::*;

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
    /// The engine-order (fundamental) component of the mount's velocity, demodulated at the
    /// phase of the engine speed the ECU reports, and its derivative for the acceleration:
    /// sensor offsets, noise and harmonics do not reach the law. Both the PID's error and
    /// the scheduler use them.
    EngineOrder,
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
    /// Time constant of the input filters \[s\]: the envelopes (`inputs = "envelope"`) or the
    /// engine-order estimator's LMS fit (`inputs = "engine-order"`).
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
    pub(super) fn validate(&self, key: &str) -> Result<(), ConfigError> {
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
