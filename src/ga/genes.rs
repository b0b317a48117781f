//! Gene definitions: named, with units, bounded real (linear or log), integer or frozen; and
//! ordered groups that stay sorted under every operator (by repair).
//!
//! Genomes are stored as phenotype values (what the problem sees). Operators work in the unit
//! cube of the free genes: `u = (x − lo)/(hi − lo)` (linear), `(ln x − ln lo)/(ln hi − ln lo)`
//! (log) or the integer's stratum. A gene an operator leaves alone keeps its value bit for bit.

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Mapping between a real gene's value and its unit coordinate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Scale {
    #[default]
    Linear,
    /// Logarithmic: for gains that span decades (needs lo > 0).
    Log,
}

/// What values a gene may take.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum GeneKind {
    Real {
        lo: f64,
        hi: f64,
        scale: Scale,
    },
    Integer {
        lo: i64,
        hi: i64,
    },
    /// Fixed at a value; never changed by an operator.
    Frozen {
        value: f64,
    },
}

/// One named gene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Gene {
    pub name: String,
    /// Unit for display (`kg`, `N·s/m`, `-`).
    pub unit: String,
    pub kind: GeneKind,
}

/// A problem with the gene definitions.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum GeneError {
    #[error("gene `{name}`: {what}")]
    Invalid { name: String, what: String },
    #[error("ordered group {group}: {what}")]
    Group { group: usize, what: String },
    #[error("genome has {got} genes, expected {expected}")]
    Length { got: usize, expected: usize },
}

/// The genome layout: genes plus ordered groups (lists of gene indices whose values must be
/// non-decreasing in the listed order).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct GeneSet {
    pub genes: Vec<Gene>,
    #[serde(default)]
    pub ordered: Vec<Vec<usize>>,
}

impl Gene {
    /// Bounded real gene.
    pub fn real(name: &str, unit: &str, lo: f64, hi: f64, scale: Scale) -> Self {
        Gene {
            name: name.into(),
            unit: unit.into(),
            kind: GeneKind::Real { lo, hi, scale },
        }
    }

    /// Integer gene in [lo, hi].
    pub fn integer(name: &str, unit: &str, lo: i64, hi: i64) -> Self {
        Gene {
            name: name.into(),
            unit: unit.into(),
            kind: GeneKind::Integer { lo, hi },
        }
    }

    /// Frozen gene.
    pub fn frozen(name: &str, unit: &str, value: f64) -> Self {
        Gene {
            name: name.into(),
            unit: unit.into(),
            kind: GeneKind::Frozen { value },
        }
    }

    /// True unless frozen.
    pub fn is_free(&self) -> bool {
        !matches!(self.kind, GeneKind::Frozen { .. })
    }

    /// Unit coordinate of value `x` (clamped to [0, 1]).
    pub fn to_unit(&self, x: f64) -> f64 {
        let u = match self.kind {
            GeneKind::Real { lo, hi, scale } => {
                if hi == lo {
                    return 0.5;
                }
                match scale {
                    Scale::Linear => (x - lo) / (hi - lo),
                    Scale::Log => (libm::log(x) - libm::log(lo)) / (libm::log(hi) - libm::log(lo)),
                }
            }
            GeneKind::Integer { lo, hi } => (x - lo as f64 + 0.5) / ((hi - lo + 1) as f64),
            GeneKind::Frozen { .. } => 0.5,
        };
        if u.is_nan() {
            0.5
        } else {
            u.clamp(0.0, 1.0)
        }
    }

    /// Value at unit coordinate `u` (clamped to the bounds).
    pub fn from_unit(&self, u: f64) -> f64 {
        let u = if u.is_nan() { 0.5 } else { u.clamp(0.0, 1.0) };
        match self.kind {
            GeneKind::Real { lo, hi, scale } => {
                let x = match scale {
                    Scale::Linear => lo + u * (hi - lo),
                    Scale::Log => libm::exp(libm::log(lo) + u * (libm::log(hi) - libm::log(lo))),
                };
                x.clamp(lo, hi)
            }
            GeneKind::Integer { lo, hi } => {
                let k = (lo as f64 + (u * (hi - lo + 1) as f64).floor()).min(hi as f64);
                k.max(lo as f64)
            }
            GeneKind::Frozen { value } => value,
        }
    }

    /// Clamps (and for integers rounds) a value into the gene's domain.
    pub fn clamp(&self, x: f64) -> f64 {
        match self.kind {
            GeneKind::Real { lo, hi, .. } => {
                if x.is_nan() {
                    lo
                } else {
                    x.clamp(lo, hi)
                }
            }
            GeneKind::Integer { lo, hi } => {
                if x.is_nan() {
                    lo as f64
                } else {
                    x.round().clamp(lo as f64, hi as f64)
                }
            }
            GeneKind::Frozen { value } => value,
        }
    }

    /// True when `x` lies in the domain.
    pub fn contains(&self, x: f64) -> bool {
        match self.kind {
            GeneKind::Real { lo, hi, .. } => x >= lo && x <= hi,
            GeneKind::Integer { lo, hi } => x.fract() == 0.0 && x >= lo as f64 && x <= hi as f64,
            GeneKind::Frozen { value } => x == value,
        }
    }

    /// Midpoint of the domain in unit space (a sane default value).
    pub fn midpoint(&self) -> f64 {
        self.from_unit(0.5)
    }

    fn validate(&self) -> Result<(), GeneError> {
        let bad = |what: &str| {
            Err(GeneError::Invalid {
                name: self.name.clone(),
                what: what.into(),
            })
        };
        match self.kind {
            GeneKind::Real { lo, hi, scale } => {
                if !(lo.is_finite() && hi.is_finite()) {
                    return bad("bounds must be finite");
                }
                if lo > hi {
                    return bad(&format!("lower bound {lo} > upper bound {hi}"));
                }
                if scale == Scale::Log && lo <= 0.0 {
                    return bad(&format!("log scale needs a lower bound > 0, got {lo}"));
                }
            }
            GeneKind::Integer { lo, hi } => {
                if lo > hi {
                    return bad(&format!("lower bound {lo} > upper bound {hi}"));
                }
            }
            GeneKind::Frozen { value } => {
                if !value.is_finite() {
                    return bad("frozen value must be finite");
                }
            }
        }
        Ok(())
    }
}

impl GeneSet {
    /// Number of genes.
    pub fn len(&self) -> usize {
        self.genes.len()
    }

    /// True without genes.
    pub fn is_empty(&self) -> bool {
        self.genes.is_empty()
    }

    /// Indices of the free (non-frozen) genes.
    pub fn free(&self) -> Vec<usize> {
        (0..self.genes.len())
            .filter(|&i| self.genes[i].is_free())
            .collect()
    }

    /// Checks bounds and ordered groups (each group's genes share one domain).
    pub fn validate(&self) -> Result<(), GeneError> {
        for g in &self.genes {
            g.validate()?;
        }
        for (k, grp) in self.ordered.iter().enumerate() {
            for &i in grp {
                if i >= self.genes.len() {
                    return Err(GeneError::Group {
                        group: k,
                        what: format!("gene index {i} out of range"),
                    });
                }
            }
            let kinds: Vec<_> = grp
                .iter()
                .map(|&i| &self.genes[i].kind)
                .filter(|k| !matches!(k, GeneKind::Frozen { .. }))
                .collect();
            if kinds.windows(2).any(|w| w[0] != w[1]) {
                return Err(GeneError::Group {
                    group: k,
                    what: "free genes of an ordered group must share bounds and scale".into(),
                });
            }
        }
        Ok(())
    }

    /// Clamps every gene into its domain and sorts every ordered group.
    pub fn repair(&self, x: &mut [f64]) {
        for (g, v) in self.genes.iter().zip(x.iter_mut()) {
            *v = g.clamp(*v);
        }
        for grp in &self.ordered {
            // insertion sort on the group's free genes: groups are short
            let free: Vec<usize> = grp
                .iter()
                .copied()
                .filter(|&i| self.genes[i].is_free())
                .collect();
            for a in 1..free.len() {
                let mut b = a;
                while b > 0 && x[free[b - 1]] > x[free[b]] {
                    x.swap(free[b - 1], free[b]);
                    b -= 1;
                }
            }
        }
    }

    /// True when every gene is in its domain and every group is ordered.
    pub fn is_valid(&self, x: &[f64]) -> bool {
        x.len() == self.genes.len()
            && self.genes.iter().zip(x).all(|(g, &v)| g.contains(v))
            && self
                .ordered
                .iter()
                .all(|grp| grp.windows(2).all(|w| x[w[0]] <= x[w[1]]))
    }

    /// Checks the length of a genome.
    pub fn check_len(&self, x: &[f64]) -> Result<(), GeneError> {
        if x.len() != self.genes.len() {
            return Err(GeneError::Length {
                got: x.len(),
                expected: self.genes.len(),
            });
        }
        Ok(())
    }

    /// `name = value unit` for each gene, for log lines.
    pub fn describe(&self, x: &[f64]) -> String {
        self.genes
            .iter()
            .zip(x)
            .map(|(g, v)| format!("{} = {:.6} {}", g.name, v, g.unit))
            .collect::<Vec<_>>()
            .join(", ")
    }
}
