//! Where the dampers sit, the force-tracking loop, and the outer controllers but the fuzzy
//! PID (spec §4).

use super::*;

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

pub(super) fn default_tau_d() -> f64 {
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

    pub(super) fn validate(&self, key: &str) -> Result<(), ConfigError> {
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
pub(super) fn check_integrator(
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
    pub(super) fn validate(&self, key: &str) -> Result<(), ConfigError> {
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
pub const MAX_SCHEDULE_BREAKPOINTS: usize = crate::control::scheduled::MAX_BREAKPOINTS;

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
    pub(super) fn validate(&self, key: &str) -> Result<(), ConfigError> {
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
