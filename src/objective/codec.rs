//! Codec: genes ↔ controller parameters (radiate's word). Any subset of a family's parameters
//! is tuned; the rest are frozen at the base controller's values. Ordered parameters (fuzzy
//! output constants S ≤ M ≤ B, interior membership breakpoints) form ordered gene groups.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::config::{
    ConfigError, ControllerConfig, ForceTrackingConfig, FuzzyPidConfig, PidConfig,
};
use crate::ga::{Gene, GeneKind, GeneSet, Scale};

/// The controller family a tuning run evolves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Family {
    Pid,
    FuzzyPid,
}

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

/// The parameters of a family, in genome order, with spec §4.5 default ranges.
pub fn params(f: Family) -> Vec<ParamDef> {
    let mut v = match f {
        Family::Pid => vec![
            p(
                "kp",
                "kg",
                0.0,
                30.0,
                Scale::Linear,
                "proportional gain on −z̈ (virtual mass)",
            ),
            p(
                "ki",
                "N·s/m",
                0.0,
                5000.0,
                Scale::Linear,
                "integral gain (skyhook damping)",
            ),
            p(
                "kd",
                "kg·s",
                0.0,
                0.05,
                Scale::Linear,
                "filtered derivative gain",
            ),
        ],
        Family::FuzzyPid => vec![
            p(
                "kp_s",
                "kg",
                0.0,
                30.0,
                Scale::Linear,
                "Kp output constant S",
            ),
            p(
                "kp_m",
                "kg",
                0.0,
                30.0,
                Scale::Linear,
                "Kp output constant M",
            ),
            p(
                "kp_b",
                "kg",
                0.0,
                30.0,
                Scale::Linear,
                "Kp output constant B",
            ),
            p(
                "ki_s",
                "N·s/m",
                0.0,
                5000.0,
                Scale::Linear,
                "Ki output constant S",
            ),
            p(
                "ki_m",
                "N·s/m",
                0.0,
                5000.0,
                Scale::Linear,
                "Ki output constant M",
            ),
            p(
                "ki_b",
                "N·s/m",
                0.0,
                5000.0,
                Scale::Linear,
                "Ki output constant B",
            ),
            p(
                "accel_norm",
                "m/s²",
                0.5,
                20.0,
                Scale::Log,
                "input normalisation A_n",
            ),
            p(
                "vel_norm",
                "m/s",
                0.005,
                0.15,
                Scale::Log,
                "input normalisation V_n",
            ),
            p(
                "accel_bp1",
                "-",
                -0.95,
                0.95,
                Scale::Linear,
                "acceleration breakpoint NS",
            ),
            p(
                "accel_bp2",
                "-",
                -0.95,
                0.95,
                Scale::Linear,
                "acceleration breakpoint Z",
            ),
            p(
                "accel_bp3",
                "-",
                -0.95,
                0.95,
                Scale::Linear,
                "acceleration breakpoint PS",
            ),
            p(
                "vel_bp1",
                "-",
                -0.95,
                0.95,
                Scale::Linear,
                "velocity breakpoint NS",
            ),
            p(
                "vel_bp2",
                "-",
                -0.95,
                0.95,
                Scale::Linear,
                "velocity breakpoint Z",
            ),
            p(
                "vel_bp3",
                "-",
                -0.95,
                0.95,
                Scale::Linear,
                "velocity breakpoint PS",
            ),
            p(
                "kd",
                "kg·s",
                0.0,
                0.05,
                Scale::Linear,
                "fixed derivative gain",
            ),
        ],
    };
    v.extend(COMMON);
    v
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
            (Family::Pid, c @ ControllerConfig::Pid(_)) => c.clone(),
            (Family::Pid, _) => ControllerConfig::Pid(PidConfig::default()),
            (Family::FuzzyPid, c @ ControllerConfig::FuzzyPid(_)) => c.clone(),
            (Family::FuzzyPid, _) => ControllerConfig::FuzzyPid(FuzzyPidConfig::default()),
        };
        if let ControllerConfig::FuzzyPid(z) = &base {
            if z.accel_breakpoints.len() != 5 || z.vel_breakpoints.len() != 5 {
                return Err(ConfigError::range(
                    "controller.accel_breakpoints",
                    "not 5 sets",
                    "tuning the fuzzy PID needs 5 membership functions per input",
                ));
            }
        }
        let defs = params(family);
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
            Family::Pid => vec![],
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
                ControllerConfig::FuzzyPid(z)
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
        for fam in [Family::Pid, Family::FuzzyPid] {
            let base = match fam {
                Family::Pid => ControllerConfig::Pid(PidConfig::default()),
                Family::FuzzyPid => ControllerConfig::FuzzyPid(FuzzyPidConfig::default()),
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
