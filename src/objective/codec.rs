//! Codec: genes ↔ controller parameters (radiate's word). Any subset of a family's parameters
//! is tuned; the rest are frozen at the base controller's values. Ordered parameters (fuzzy
//! output constants S ≤ M ≤ B, interior membership breakpoints) form ordered gene groups.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::config::{
    BalanceConfig, BalanceMode, ConfigError, ControllerConfig, EnvelopeSignal, ForceTrackingConfig,
    FuzzyPidConfig, PidConfig, Rule, ScheduleKind, ScheduledConfig,
};
use crate::ga::{Gene, GeneKind, GeneSet, Scale};

/// The controller family a tuning run evolves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Family {
    Pid,
    FuzzyPid,
    /// The envelope-scheduled controller with 4 breakpoints (spec §4.6).
    Scheduled,
    /// Balance logic (spec §4.6); its gain matters in the continuous form only.
    Balance,
    /// The fuzzy PID with its 5×5 rule consequents as genes too (λ in [0, 1] each).
    FuzzyPidRules,
    /// The current (or skyhook gain) as a function of engine speed, with a hysteresis band:
    /// the scheduled controller on the ECU's speed signal.
    SpeedScheduled,
}

impl Family {
    /// The family's name in configs and reports.
    pub fn name(self) -> &'static str {
        match self {
            Family::Pid => "pid",
            Family::FuzzyPid => "fuzzy-pid",
            Family::Scheduled => "scheduled",
            Family::Balance => "balance",
            Family::FuzzyPidRules => "fuzzy-pid-rules",
            Family::SpeedScheduled => "speed-scheduled",
        }
    }

    /// A name for tables.
    pub fn label(self) -> &'static str {
        match self {
            Family::Pid => "PID",
            Family::FuzzyPid => "fuzzy-PID",
            Family::Scheduled => "scheduled",
            Family::Balance => "balance logic",
            Family::FuzzyPidRules => "fuzzy-PID (tuned rules)",
            Family::SpeedScheduled => "speed-scheduled",
        }
    }

    /// Whether `c` is a controller of this family.
    pub fn holds(self, c: &ControllerConfig) -> bool {
        matches!(
            (self, c),
            (Family::Pid, ControllerConfig::Pid(_))
                | (Family::FuzzyPid, ControllerConfig::FuzzyPid(_))
                | (Family::Scheduled, ControllerConfig::Scheduled(_))
                | (Family::Balance, ControllerConfig::Balance(_))
                | (Family::FuzzyPidRules, ControllerConfig::FuzzyPid(_))
        ) || matches!((self, c), (Family::SpeedScheduled, ControllerConfig::Scheduled(s)) if s.input == EnvelopeSignal::Speed)
    }
}

/// Breakpoints of a tuned scheduled controller.
pub const SCHEDULE_GENES: usize = 4;

/// How one parameter enters the genome: free within bounds, or frozen at a value.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(untagged, deny_unknown_fields)]
pub enum GeneSpec {
    Free {
        lo: f64,
        hi: f64,
        #[serde(default)]
        scale: Scale,
    },
    Frozen {
        value: f64,
    },
}

/// A tunable parameter of a family with its default search range.
#[derive(Debug, Clone, Copy)]
pub struct ParamDef {
    pub name: &'static str,
    pub unit: &'static str,
    pub lo: f64,
    pub hi: f64,
    pub scale: Scale,
    pub help: &'static str,
}

const fn p(
    name: &'static str,
    unit: &'static str,
    lo: f64,
    hi: f64,
    scale: Scale,
    help: &'static str,
) -> ParamDef {
    ParamDef {
        name,
        unit,
        lo,
        hi,
        scale,
        help,
    }
}

const COMMON: [ParamDef; 2] = [
    p(
        "force_kp",
        "A/N",
        0.0,
        0.015,
        Scale::Linear,
        "force-tracking PI proportional gain",
    ),
    p(
        "force_ki",
        "A/(N·s)",
        0.0,
        50.0,
        Scale::Linear,
        "force-tracking PI integral gain",
    ),
];

/// Rule genes of the fuzzy-pid-rules family, row (acceleration set) then column.
const KP_RULES: [&str; 25] = [
    "kp_r11", "kp_r12", "kp_r13", "kp_r14", "kp_r15", "kp_r21", "kp_r22", "kp_r23", "kp_r24",
    "kp_r25", "kp_r31", "kp_r32", "kp_r33", "kp_r34", "kp_r35", "kp_r41", "kp_r42", "kp_r43",
    "kp_r44", "kp_r45", "kp_r51", "kp_r52", "kp_r53", "kp_r54", "kp_r55",
];
const KI_RULES: [&str; 25] = [
    "ki_r11", "ki_r12", "ki_r13", "ki_r14", "ki_r15", "ki_r21", "ki_r22", "ki_r23", "ki_r24",
    "ki_r25", "ki_r31", "ki_r32", "ki_r33", "ki_r34", "ki_r35", "ki_r41", "ki_r42", "ki_r43",
    "ki_r44", "ki_r45", "ki_r51", "ki_r52", "ki_r53", "ki_r54", "ki_r55",
];

const BP: [&str; SCHEDULE_GENES] = ["bp1", "bp2", "bp3", "bp4"];
const VALUE: [&str; SCHEDULE_GENES] = ["value1", "value2", "value3", "value4"];

#[rustfmt::skip]
const PID: [ParamDef; 3] = [
    p("kp", "kg", 0.0, 30.0, Scale::Linear, "proportional gain on −z̈ (virtual mass)"),
    p("ki", "N·s/m", 0.0, 5000.0, Scale::Linear, "integral gain (skyhook damping)"),
    p("kd", "kg·s", 0.0, 0.05, Scale::Linear, "filtered derivative gain"),
];

#[rustfmt::skip]
const FUZZY_PID: [ParamDef; 15] = [
    p("kp_s", "kg", 0.0, 30.0, Scale::Linear, "Kp output constant S"),
    p("kp_m", "kg", 0.0, 30.0, Scale::Linear, "Kp output constant M"),
    p("kp_b", "kg", 0.0, 30.0, Scale::Linear, "Kp output constant B"),
    p("ki_s", "N·s/m", 0.0, 5000.0, Scale::Linear, "Ki output constant S"),
    p("ki_m", "N·s/m", 0.0, 5000.0, Scale::Linear, "Ki output constant M"),
    p("ki_b", "N·s/m", 0.0, 5000.0, Scale::Linear, "Ki output constant B"),
    p("accel_norm", "m/s²", 0.5, 20.0, Scale::Log, "input normalisation A_n"),
    p("vel_norm", "m/s", 0.005, 0.15, Scale::Log, "input normalisation V_n"),
    p("accel_bp1", "-", -0.95, 0.95, Scale::Linear, "acceleration breakpoint NS"),
    p("accel_bp2", "-", -0.95, 0.95, Scale::Linear, "acceleration breakpoint Z"),
    p("accel_bp3", "-", -0.95, 0.95, Scale::Linear, "acceleration breakpoint PS"),
    p("vel_bp1", "-", -0.95, 0.95, Scale::Linear, "velocity breakpoint NS"),
    p("vel_bp2", "-", -0.95, 0.95, Scale::Linear, "velocity breakpoint Z"),
    p("vel_bp3", "-", -0.95, 0.95, Scale::Linear, "velocity breakpoint PS"),
    p("kd", "kg·s", 0.0, 0.05, Scale::Linear, "fixed derivative gain"),
];

#[rustfmt::skip]
const BALANCE: [ParamDef; 1] = [
    p("gain", "-", 0.0, 1.0, Scale::Linear, "fraction of the spring force cancelled (continuous form)"),
];

/// The scheduled families' genes: the envelope's time constant, the breakpoints in the
/// input's unit and the values in the output's, and the speed schedule's hysteresis.
fn schedule_params(f: Family, base: &ControllerConfig) -> Vec<ParamDef> {
    let (input, output) = match base {
        ControllerConfig::Scheduled(c) => (c.input, c.output),
        _ if f == Family::SpeedScheduled => (EnvelopeSignal::Speed, ScheduleKind::Current),
        _ => (EnvelopeSignal::Accel, ScheduleKind::Current),
    };
    let (bu, bhi) = match input {
        EnvelopeSignal::Accel => ("m/s²", 20.0),
        EnvelopeSignal::Velocity => ("m/s", 0.2),
        EnvelopeSignal::Displacement => ("m", 0.005),
        EnvelopeSignal::Speed => ("Hz", 40.0),
    };
    let (vu, vhi) = match output {
        ScheduleKind::Current => ("A", 1.5),
        ScheduleKind::Skyhook => ("N·s/m", 5000.0),
    };
    let tau = "time constant of the envelope";
    let mut v = vec![p("envelope_tau", "s", 0.005, 0.5, Scale::Log, tau)];
    for name in BP {
        v.push(p(name, bu, 0.0, bhi, Scale::Linear, "envelope breakpoint"));
    }
    let at = "schedule value at the breakpoint";
    for name in VALUE {
        v.push(p(name, vu, 0.0, vhi, Scale::Linear, at));
    }
    if f == Family::SpeedScheduled {
        let band = "width of the hysteresis band on the speed";
        v.push(p("hysteresis", bu, 0.0, 0.1 * bhi, Scale::Linear, band));
    }
    v
}

/// The parameters of a family, in genome order, with spec §4.5 default ranges. The
/// scheduled controller's units and ranges follow its base's input and output.
pub fn params(f: Family, base: &ControllerConfig) -> Vec<ParamDef> {
    let mut v = match f {
        Family::Scheduled | Family::SpeedScheduled => schedule_params(f, base),
        Family::Balance => BALANCE.to_vec(),
        Family::Pid => PID.to_vec(),
        Family::FuzzyPid => FUZZY_PID.to_vec(),
        Family::FuzzyPidRules => {
            let (kp, ki) = (
                "Kp rule consequent λ (0 = S, 1 = B)",
                "Ki rule consequent λ (0 = S, 1 = B)",
            );
            let mut v = FUZZY_PID.to_vec();
            v.extend(KP_RULES.map(|n| p(n, "-", 0.0, 1.0, Scale::Linear, kp)));
            v.extend(KI_RULES.map(|n| p(n, "-", 0.0, 1.0, Scale::Linear, ki)));
            v
        }
    };
    v.extend(COMMON);
    v
}

/// The base controller's tables have the shape the family's genes map onto: 4 schedule
/// breakpoints, or 5 membership functions per input and 5 × 5 rules.
fn check_tunable_shape(base: &ControllerConfig) -> Result<(), ConfigError> {
    if let ControllerConfig::Scheduled(c) = base {
        if c.breakpoints.len() != SCHEDULE_GENES {
            return Err(ConfigError::range(
                "base.breakpoints",
                format!("{} breakpoints", c.breakpoints.len()),
                format!("tuning the scheduled controller needs {SCHEDULE_GENES} breakpoints"),
            ));
        }
    }
    if let ControllerConfig::FuzzyPid(z) = base {
        for (name, bp) in [
            ("accel_breakpoints", &z.accel_breakpoints),
            ("vel_breakpoints", &z.vel_breakpoints),
        ] {
            if bp.len() != 5 {
                return Err(ConfigError::range(
                    format!("base.{name}"),
                    format!("{} sets", bp.len()),
                    "tuning the fuzzy PID needs 5 membership functions per input",
                ));
            }
        }
        for (name, r) in [("kp_rules", &z.kp_rules), ("ki_rules", &z.ki_rules)] {
            if r.len() != 5 || r.iter().any(|row| row.len() != 5) {
                return Err(ConfigError::range(
                    format!("base.{name}"),
                    format!(
                        "{} rows of {}",
                        r.len(),
                        r.iter()
                            .map(|row| row.len().to_string())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                    "tuning the fuzzy PID needs a 5 × 5 rule table",
                ));
            }
        }
    }
    Ok(())
}

/// Genes ↔ (controller, force-loop gains).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Codec {
    pub family: Family,
    pub genes: GeneSet,
    /// The controller whose values frozen genes keep (rules, filters, ...).
    pub base: ControllerConfig,
    pub base_force: ForceTrackingConfig,
}

/// The values of a family's parameters (in [`params`] order) held by a controller and force-loop
/// config: the genome that decodes to them.
pub fn base_values(c: &ControllerConfig, ft: &ForceTrackingConfig, f: Family) -> Vec<f64> {
    let mut v = match (f, c) {
        (Family::Pid, ControllerConfig::Pid(p)) => vec![p.kp, p.ki, p.kd],
        (Family::FuzzyPid, ControllerConfig::FuzzyPid(z)) => {
            let mut v = z.kp_out.to_vec();
            v.extend(z.ki_out);
            v.push(z.accel_norm_m_s2);
            v.push(z.vel_norm_m_s);
            v.extend(&z.accel_breakpoints[1..4]);
            v.extend(&z.vel_breakpoints[1..4]);
            v.push(z.kd);
            v
        }
        (Family::Scheduled | Family::SpeedScheduled, ControllerConfig::Scheduled(c)) => {
            let mut v = vec![c.envelope_tau_s];
            v.extend(c.breakpoints.iter().take(SCHEDULE_GENES));
            v.extend(c.values.iter().take(SCHEDULE_GENES));
            if f == Family::SpeedScheduled {
                v.push(c.hysteresis);
            }
            v
        }
        (Family::Balance, ControllerConfig::Balance(b)) => vec![b.gain],
        (Family::FuzzyPidRules, ControllerConfig::FuzzyPid(z)) => {
            let mut v = base_values(c, ft, Family::FuzzyPid);
            v.truncate(v.len() - 2);
            for rules in [&z.kp_rules, &z.ki_rules] {
                for row in rules.iter().take(5) {
                    v.extend(row.iter().take(5).map(|r| r.lambda()));
                }
            }
            v
        }
        _ => unreachable!("base controller family checked in Codec::new"),
    };
    v.push(ft.kp_a_per_n);
    v.push(ft.ki_a_per_n_s);
    v
}

impl Codec {
    /// Builds the genome from `[genome]` specs; unknown names and bad bounds are errors naming
    /// `genome.<name>`. `base` must be of the family (else the family's defaults are used).
    pub fn new(
        family: Family,
        specs: &BTreeMap<String, GeneSpec>,
        base: &ControllerConfig,
        base_force: &ForceTrackingConfig,
    ) -> Result<Self, ConfigError> {
        let base = match (family, base) {
            (f, c) if f.holds(c) => c.clone(),
            (Family::Pid, _) => ControllerConfig::Pid(PidConfig::default()),
            (Family::FuzzyPid, _) => ControllerConfig::FuzzyPid(FuzzyPidConfig::default()),
            (Family::Scheduled, _) => ControllerConfig::Scheduled(ScheduledConfig::default()),
            (Family::Balance, _) => ControllerConfig::Balance(BalanceConfig {
                mode: BalanceMode::Continuous,
                gain: 1.0,
            }),
            (Family::FuzzyPidRules, _) => ControllerConfig::FuzzyPid(FuzzyPidConfig::default()),
            (Family::SpeedScheduled, _) => {
                ControllerConfig::Scheduled(ScheduledConfig::speed_default())
            }
        };
        check_tunable_shape(&base)?;
        let defs = params(family, &base);
        for k in specs.keys() {
            if !defs.iter().any(|d| d.name == k) {
                let names: Vec<&str> = defs.iter().map(|d| d.name).collect();
                return Err(ConfigError::range(
                    format!("genome.{k}"),
                    k,
                    format!("unknown parameter; {family:?} has: {}", names.join(", ")),
                ));
            }
        }
        let values = base_values(&base, base_force, family);
        let mut genes = Vec::new();
        for (d, v) in defs.iter().zip(values) {
            let kind = match specs.get(d.name) {
                Some(GeneSpec::Free { lo, hi, scale }) => GeneKind::Real {
                    lo: *lo,
                    hi: *hi,
                    scale: *scale,
                },
                Some(GeneSpec::Frozen { value }) => GeneKind::Frozen { value: *value },
                None => GeneKind::Frozen { value: v },
            };
            let g = Gene {
                name: d.name.into(),
                unit: d.unit.into(),
                kind,
            };
            if let GeneKind::Real { lo, hi, scale } = kind {
                let key = format!("genome.{}", d.name);
                if !(lo.is_finite() && hi.is_finite()) || lo > hi {
                    return Err(ConfigError::range(
                        key,
                        format!("[{lo}, {hi}]"),
                        "needs finite bounds with lo <= hi",
                    ));
                }
                if scale == Scale::Log && lo <= 0.0 {
                    return Err(ConfigError::range(key, lo, "log scale needs lo > 0"));
                }
                if d.lo >= 0.0 && lo < 0.0 {
                    return Err(ConfigError::range(
                        key,
                        lo,
                        "this parameter cannot be negative",
                    ));
                }
            }
            genes.push(g);
        }
        let ordered = match family {
            Family::Pid | Family::Balance => vec![],
            Family::Scheduled | Family::SpeedScheduled => vec![vec![1, 2, 3, 4]],
            Family::FuzzyPidRules => vec![
                vec![0, 1, 2],
                vec![3, 4, 5],
                vec![8, 9, 10],
                vec![11, 12, 13],
            ],
            Family::FuzzyPid => vec![
                vec![0, 1, 2],
                vec![3, 4, 5],
                vec![8, 9, 10],
                vec![11, 12, 13],
            ],
        };
        let set = GeneSet { genes, ordered };
        set.validate()
            .map_err(|e| ConfigError::range("genome", "ordered group", e.to_string()))?;
        Ok(Codec {
            family,
            genes: set,
            base,
            base_force: *base_force,
        })
    }

    /// Every gene range within the parameter's physical limits: each free gene at its lower
    /// and at its upper bound (the others at the base, ordered groups repaired) decodes to a
    /// controller that [`ControllerConfig::check`] accepts. The error names the gene.
    pub fn check_ranges(&self, i_max: f64) -> Result<(), ConfigError> {
        let base = self.base_genome();
        for i in self.genes.free() {
            let GeneKind::Real { lo, hi, .. } = self.genes.genes[i].kind else {
                continue;
            };
            for x in [lo, hi] {
                let mut g = base.clone();
                g[i] = x;
                self.genes.repair(&mut g);
                let (c, ft) = self.decode(&g);
                let bad = c
                    .check("controller", i_max)
                    .and_then(|_| ft.validate())
                    .err();
                if let Some(e) = bad {
                    return Err(ConfigError::range(
                        format!("genome.{}", self.genes.genes[i].name),
                        format!("[{lo}, {hi}]"),
                        format!(
                            "the range reaches {x}, outside the parameter's physical limits ({e})"
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    /// Controller and force-loop gains of a genome.
    pub fn decode(&self, x: &[f64]) -> (ControllerConfig, ForceTrackingConfig) {
        let n = x.len();
        let ft = ForceTrackingConfig {
            kp_a_per_n: x[n - 2],
            ki_a_per_n_s: x[n - 1],
        };
        let c = match &self.base {
            ControllerConfig::Pid(p) => ControllerConfig::Pid(PidConfig {
                kp: x[0],
                ki: x[1],
                kd: x[2],
                ..*p
            }),
            ControllerConfig::FuzzyPid(z) => {
                let mut z = z.clone();
                z.kp_out = [x[0], x[1], x[2]];
                z.ki_out = [x[3], x[4], x[5]];
                z.accel_norm_m_s2 = x[6];
                z.vel_norm_m_s = x[7];
                z.accel_breakpoints[1..4].copy_from_slice(&x[8..11]);
                z.vel_breakpoints[1..4].copy_from_slice(&x[11..14]);
                z.kd = x[14];
                if self.family == Family::FuzzyPidRules {
                    for j in 0..5 {
                        for k in 0..5 {
                            z.kp_rules[j][k] = Rule::Value(x[15 + 5 * j + k]);
                            z.ki_rules[j][k] = Rule::Value(x[40 + 5 * j + k]);
                        }
                    }
                }
                ControllerConfig::FuzzyPid(z)
            }
            ControllerConfig::Scheduled(c) => {
                let mut c = c.clone();
                c.envelope_tau_s = x[0];
                c.breakpoints = x[1..1 + SCHEDULE_GENES].to_vec();
                c.values = x[1 + SCHEDULE_GENES..1 + 2 * SCHEDULE_GENES].to_vec();
                if self.family == Family::SpeedScheduled {
                    c.hysteresis = x[1 + 2 * SCHEDULE_GENES];
                }
                ControllerConfig::Scheduled(c)
            }
            ControllerConfig::Balance(b) => {
                ControllerConfig::Balance(BalanceConfig { gain: x[0], ..*b })
            }
            other => other.clone(),
        };
        (c, ft)
    }

    /// Genome of a controller of this family (warm starts, the untuned baseline).
    pub fn encode(&self, c: &ControllerConfig, ft: &ForceTrackingConfig) -> Vec<f64> {
        base_values(c, ft, self.family)
    }

    /// The base controller's genome (the untuned defaults).
    pub fn base_genome(&self) -> Vec<f64> {
        self.encode(&self.base, &self.base_force)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decode_encode_round_trip_is_exact() {
        for fam in [
            Family::Pid,
            Family::FuzzyPid,
            Family::Scheduled,
            Family::Balance,
            Family::FuzzyPidRules,
            Family::SpeedScheduled,
        ] {
            let base = match fam {
                Family::FuzzyPidRules => {
                    let mut z = FuzzyPidConfig::default();
                    for rules in [&mut z.kp_rules, &mut z.ki_rules] {
                        for row in rules.iter_mut() {
                            for r in row.iter_mut() {
                                *r = Rule::Value(r.lambda());
                            }
                        }
                    }
                    ControllerConfig::FuzzyPid(z)
                }
                Family::Pid => ControllerConfig::Pid(PidConfig::default()),
                Family::FuzzyPid => ControllerConfig::FuzzyPid(FuzzyPidConfig::default()),
                Family::Scheduled => ControllerConfig::Scheduled(ScheduledConfig::default()),
                Family::Balance => ControllerConfig::Balance(BalanceConfig {
                    mode: BalanceMode::Continuous,
                    gain: 0.7,
                }),
                Family::SpeedScheduled => ControllerConfig::Scheduled(ScheduledConfig {
                    hysteresis: 0.5,
                    ..ScheduledConfig::speed_default()
                }),
            };
            let c = Codec::new(
                fam,
                &BTreeMap::new(),
                &base,
                &ForceTrackingConfig::default(),
            )
            .unwrap();
            let g = c.base_genome();
            let (dc, dft) = c.decode(&g);
            assert_eq!(dc, base);
            assert_eq!(dft, ForceTrackingConfig::default());
            assert_eq!(c.encode(&dc, &dft), g);
        }
    }

    #[test]
    fn unknown_genome_key_is_named() {
        let mut s = BTreeMap::new();
        s.insert("kq".to_string(), GeneSpec::Frozen { value: 1.0 });
        let e = Codec::new(
            Family::Pid,
            &s,
            &ControllerConfig::Passive,
            &ForceTrackingConfig::default(),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("genome.kq"), "{e}");
    }
}
