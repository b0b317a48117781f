//! The front of a multi-objective run (`pareto.json`), its knee and the selection of its
//! members.

use serde::{Deserialize, Serialize};

use super::TuningProblem;
use crate::ga::GaResult;

/// Lower-case hex SHA-256 of a text.
use super::run::*;

impl ParetoSet<serde_json::Value> {
    /// Parses the `pareto.json` of an external objective.
    pub fn from_json(text: &str) -> Result<Self, serde_json::Error> {
        serde_json::from_str(text)
    }

    /// The pretty-printed JSON of an external objective's `pareto.json`.
    pub fn to_json_pretty(&self) -> String {
        serde_json::to_string_pretty(self).expect("a front serialises to JSON")
    }
}

/// Format tag of `pareto.json`.
pub const PARETO_FORMAT: u32 = 1;

/// The front of a multi-objective run (`pareto.json`): every feasible non-dominated gain set,
/// each a complete gain set that verifies and exports like `best.json`. Over an external
/// objective the members are that run's own `best.json` documents (`M` = a JSON value, kind
/// `"pareto-external"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParetoSet<M = GainSet> {
    pub format: u32,
    /// `"pareto"`, or `"pareto-external"` (tells the file from a `best.json`).
    pub kind: String,
    /// The objective file's `[pareto]` terms; member k's values are
    /// `members[k].objective.objectives`.
    pub terms: Vec<String>,
    /// The hypervolume's reference point and the front's hypervolume against it.
    pub reference: Vec<f64>,
    pub hypervolume: f64,
    /// Index of the knee point ([`knee`]).
    pub knee: usize,
    /// Size of the whole front found; `members` holds at most `[pareto] members` of it,
    /// thinned by crowding distance ([`crate::ga::nsga2::thin`]).
    pub front_size: usize,
    /// Ordered by the first term (then the next ones).
    pub members: Vec<M>,
}

impl<M> ParetoSet<M> {
    /// The front's own shape, whatever its members: members present, a knee among them, one
    /// finite reference value per term, a finite hypervolume, a front at least as large as
    /// the members kept. The message names the key.
    pub fn check_shape(&self) -> Result<(), String> {
        if self.members.is_empty() {
            return Err("the front has no members".into());
        }
        if self.knee >= self.members.len() {
            return Err(format!(
                "`knee` = {} but the front keeps {} members (0 to {})",
                self.knee,
                self.members.len(),
                self.members.len() - 1
            ));
        }
        if self.terms.len() < 2 {
            return Err(format!(
                "`terms` has {} entries; a front has at least 2",
                self.terms.len()
            ));
        }
        if self.reference.len() != self.terms.len() {
            return Err(format!(
                "`reference` has {} values for {} terms",
                self.reference.len(),
                self.terms.len()
            ));
        }
        if let Some(r) = self.reference.iter().find(|r| !r.is_finite()) {
            return Err(format!("`reference` holds {r}; it must be finite"));
        }
        if !(self.hypervolume.is_finite() && self.hypervolume >= 0.0) {
            return Err(format!(
                "`hypervolume` = {}: must be finite and >= 0",
                self.hypervolume
            ));
        }
        if self.front_size < self.members.len() {
            return Err(format!(
                "`front_size` = {} is smaller than the {} members kept",
                self.front_size,
                self.members.len()
            ));
        }
        Ok(())
    }
}

impl ParetoSet<GainSet> {
    /// Parses a `pareto.json`; concrete for the reason [`ResolvedExternal::from_toml`] gives.
    pub fn from_json(text: &str) -> Result<Self, serde_json::Error> {
        serde_json::from_str(text)
    }

    /// The pretty-printed JSON of a `pareto.json` (no trailing newline).
    pub fn to_json_pretty(&self) -> String {
        serde_json::to_string_pretty(self).expect("a front serialises to JSON")
    }

    /// A simulator front: its shape, terms the objective knows, and each member's objective
    /// vector one value per term, and its gains valid ([`GainSet::check_consistent`]).
    pub fn check(&self) -> Result<(), String> {
        self.check_shape()?;
        for t in &self.terms {
            if !super::PARETO_TERMS.contains(&t.as_str()) {
                return Err(format!(
                    "`terms` holds `{t}`; known terms: {}",
                    super::PARETO_TERMS.join(", ")
                ));
            }
        }
        for (k, m) in self.members.iter().enumerate() {
            if m.objective.objectives.len() != self.terms.len() {
                return Err(format!(
                    "member {k}: {} objective values for {} terms",
                    m.objective.objectives.len(),
                    self.terms.len()
                ));
            }
            m.check_consistent()
                .map_err(|e| format!("member {k}: {e}"))?;
        }
        Ok(())
    }
}

/// The knee of a front: objectives normalised to [0, 1] over the front (a constant objective
/// counts 0), then the member closest (Euclidean) to the ideal point, the origin; ties go to
/// the lower index. It is the balanced compromise when every term matters equally per unit of
/// its range on the front.
pub fn knee(objectives: &[Vec<f64>]) -> usize {
    let m = objectives.first().map_or(0, |o| o.len());
    let (mut lo, mut hi) = (vec![f64::INFINITY; m], vec![f64::NEG_INFINITY; m]);
    for o in objectives {
        for j in 0..m {
            lo[j] = lo[j].min(o[j]);
            hi[j] = hi[j].max(o[j]);
        }
    }
    let mut best = (0, f64::INFINITY);
    for (k, o) in objectives.iter().enumerate() {
        let d: f64 = (0..m)
            .map(|j| {
                let span = hi[j] - lo[j];
                let x = if span > 0.0 {
                    (o[j] - lo[j]) / span
                } else {
                    0.0
                };
                x * x
            })
            .sum();
        if d < best.1 {
            best = (k, d);
        }
    }
    best.0
}

/// The members a `pareto.json` keeps of `front`: at most `cap`, thinned by crowding
/// distance ([`crate::ga::nsga2::thin`]), with their hypervolume against `reference` and the
/// index of their [`knee`]. Shared by the simulator and the external-objective fronts.
pub fn select_front(
    front: &[crate::ga::Individual],
    cap: usize,
    reference: &[f64],
) -> (Vec<usize>, f64, usize) {
    let evals: Vec<crate::ga::Evaluation> = front.iter().map(|i| i.eval.clone()).collect();
    let keep = crate::ga::nsga2::thin(&evals, cap);
    let objs: Vec<Vec<f64>> = keep.iter().map(|&k| evals[k].objectives.clone()).collect();
    (
        keep,
        crate::ga::nsga2::hypervolume(&objs, reference),
        knee(&objs),
    )
}

impl<M> ParetoSet<M> {
    /// The members `member` renders of the front `front`, thinned to `cap` by crowding, with
    /// the hypervolume against `reference` and the knee.
    pub fn from_front(
        kind: &str,
        terms: Vec<String>,
        reference: Vec<f64>,
        cap: usize,
        front: &[crate::ga::Individual],
        member: impl Fn(&crate::ga::Individual) -> M,
    ) -> Self {
        let (keep, hypervolume, knee) = select_front(front, cap, &reference);
        ParetoSet {
            format: PARETO_FORMAT,
            kind: kind.into(),
            terms,
            reference,
            hypervolume,
            knee,
            front_size: front.len(),
            members: keep.iter().map(|&k| member(&front[k])).collect(),
        }
    }
}

impl ParetoSet {
    /// The gain sets of the front `front` (thinned to `[pareto] members`), with their
    /// hypervolume and knee.
    pub fn new(
        run: &ResolvedRun,
        problem: &TuningProblem,
        front: &[crate::ga::Individual],
        r: &GaResult,
    ) -> Self {
        let pc = run.objective.pareto.clone();
        let reference = pc.as_ref().map_or(Vec::new(), |p| p.reference_point());
        let cap = pc.as_ref().map_or(40, |p| p.members);
        ParetoSet::from_front(
            "pareto",
            pc.map_or(Vec::new(), |p| p.terms),
            reference,
            cap,
            front,
            |ind| GainSet::from_genome(run, problem, &ind.genes, r),
        )
    }
}
