//! The one bridge between physics and optimiser: objectives (`objectives/*.toml`), the codec
//! from genes to controller parameters, and the tuning [`Problem`].
//!
//! A candidate is scored on every scenario (frequency × plant variant) against the passive rig
//! of that scenario, computed once at construction:
//!
//! ```text
//! J_s = Σ_d w_rms,d · RMS_d/RMS_d,passive + Σ_d w_pk,d · Peak_d/Peak_d,passive
//!       + w_I · mean(I)/I_max + w_v · (fraction of time with |v| > v_lim)
//!       + w_FT · RMS(F_T)/RMS(F_T)_passive + w_FT,pk · Peak(F_T)/Peak(F_T)_passive
//! J   = Σ_s w_s J_s (weighted-sum),  max_s J_s (worst-case),  Σ_s w_s J_s / Σ_s w_s (mean)
//! ```
//! Hard requirements are constraints (Deb's rules in the GA), not terms of J: a metric worse
//! than passive (`no_worse_than_passive`), a force-tracking RMS error above a bound, and a
//! diverged run (violation ≥ 1000, earlier divergence worse).

pub mod codec;
pub mod convergence;
pub mod crossings;
mod evaluator;
mod gain_set;
mod pareto_set;
pub mod robustness;
pub mod run;
pub mod scenarios;
pub mod sensitivity;
mod settings;

use crate::ga::{Evaluation, GeneSet, Problem, Report};
pub use codec::{Codec, Family, GeneSpec};
pub use evaluator::*;
pub use scenarios::{Jitter, Ramp};
pub use settings::*;

/// The tuning problem: genes from the codec, cost from the evaluator.
#[derive(Debug, Clone)]
pub struct TuningProblem {
    pub codec: Codec,
    pub evaluator: Evaluator,
    /// Identifies rig + objective + genome for checkpoints.
    pub fingerprint: String,
}

impl TuningProblem {
    /// Scores a genome with full per-scenario reports.
    pub fn score(&self, genome: &[f64]) -> Score {
        let (c, ft) = self.codec.decode(genome);
        self.evaluator.score(&c, &ft)
    }
}

/// Flattens a score into the engine's report map: per scenario RMS/peak reductions and current,
/// plus the mean RMS reduction per DOF over scenarios (for progress lines).
pub fn report_of(score: &Score, labels: &[String]) -> Report {
    let mut r = Report::new();
    let mut mean = [0.0; 3];
    for (s, label) in score.reports.iter().zip(labels) {
        let red = s.rms_reduction_pct.to_array();
        for (d, name) in ["bounce", "pitch", "roll"].iter().enumerate() {
            r.insert(format!("{label}.rms_reduction_pct.{name}"), red[d]);
            r.insert(
                format!("{label}.peak_reduction_pct.{name}"),
                s.peak_reduction_pct.to_array()[d],
            );
            mean[d] += red[d] / score.reports.len() as f64;
        }
        r.insert(format!("{label}.mean_current_a"), s.mean_current_a);
    }
    for (d, name) in ["bounce", "pitch", "roll"].iter().enumerate() {
        r.insert(format!("mean.rms_reduction_pct.{name}"), mean[d]);
    }
    r
}

fn evaluation_of(s: Score, labels: &[String]) -> Evaluation {
    let report = report_of(&s, labels);
    Evaluation {
        cost: s.cost,
        objectives: s.objectives,
        violation: s.violation,
        report,
        failure: s.failure,
    }
}

impl Problem for TuningProblem {
    fn genes(&self) -> &GeneSet {
        &self.codec.genes
    }

    fn evaluate(&self, genome: &[f64]) -> Evaluation {
        evaluation_of(self.score(genome), &self.evaluator.labels())
    }

    /// The generation in lane batches per scenario ([`Evaluator::score_batch`]): the same
    /// evaluations, bit for bit, as [`Problem::evaluate`] on each genome.
    fn evaluate_batch(&self, genomes: &[Vec<f64>]) -> Vec<Evaluation> {
        let candidates: Vec<_> = genomes.iter().map(|g| self.codec.decode(g)).collect();
        let labels = self.evaluator.labels();
        self.evaluator
            .score_batch_for_tuning(&candidates, None)
            .expect("a batch without a cancel flag runs to its end")
            .into_iter()
            .map(|s| evaluation_of(s, &labels))
            .collect()
    }

    /// As [`TuningProblem::evaluate_batch`], given up when `cancel` is set (a signal): the
    /// engine then keeps the generation unevaluated, and a resume evaluates it again.
    fn evaluate_batch_cancellable(
        &self,
        genomes: &[Vec<f64>],
        cancel: &std::sync::atomic::AtomicBool,
    ) -> Option<Vec<Evaluation>> {
        let candidates: Vec<_> = genomes.iter().map(|g| self.codec.decode(g)).collect();
        let labels = self.evaluator.labels();
        Some(
            self.evaluator
                .score_batch_for_tuning(&candidates, Some(cancel))?
                .into_iter()
                .map(|s| evaluation_of(s, &labels))
                .collect(),
        )
    }

    fn reference_point(&self) -> Option<Vec<f64>> {
        self.evaluator
            .objective
            .pareto
            .as_ref()
            .map(ParetoConfig::reference_point)
    }

    fn fingerprint(&self) -> String {
        self.fingerprint.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{ControllerConfig, RigConfig, SimulationConfig};

    const ROBUST: &str = include_str!("../../objectives/robust_variants.toml");
    const THESIS: &str = include_str!("../../objectives/thesis_rms_peak.toml");

    /// The robust objective: 7 variants × 2 frequencies, scored by the worst scenario.
    #[test]
    fn robust_objective_is_the_worst_case_over_variants() {
        let o = ObjectiveConfig::from_toml(ROBUST).unwrap();
        let ev = Evaluator::new(&RigConfig::default(), &o).unwrap();
        assert_eq!(ev.prepared.len(), 14);
        assert!(ev.labels().contains(&"stiff+20%@5Hz".to_string()));
        assert!(ev.labels().contains(&"fast+10%@11Hz".to_string()));
        let c = RigConfig::default().controller;
        let s = ev.score(&c, &RigConfig::default().force_tracking);
        let worst = s
            .scenario_costs
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        assert_eq!(s.cost, worst);
        // the nominal scenarios score like the thesis objective's
        let t = Evaluator::new(
            &RigConfig::default(),
            &ObjectiveConfig::from_toml(THESIS).unwrap(),
        )
        .unwrap();
        let st = t.score(&c, &RigConfig::default().force_tracking);
        assert_eq!(st.scenario_costs[..], s.scenario_costs[..2]);
        assert_eq!(st.cost, st.scenario_costs[0] + st.scenario_costs[1]);
    }

    /// Without the effort term, constant full current beats the default PID (spec §4.5); with
    /// the thesis weights the current term is what the PID saves.
    #[test]
    fn effort_term_changes_the_ranking_of_passive_on() {
        let mut o = ObjectiveConfig::from_toml(THESIS).unwrap();
        let rig = RigConfig::default();
        let ft = rig.force_tracking;
        o.weights.current = 0.0;
        let ev = Evaluator::new(&rig, &o).unwrap();
        let on = ev.score(&ControllerConfig::PassiveOn, &ft).cost;
        let pid = ev.score(&rig.controller, &ft).cost;
        assert!(on < pid, "passive-on {on} vs pid {pid}");
        o.weights.current = 5.0;
        let ev = Evaluator::new(&rig, &o).unwrap();
        assert!(
            ev.score(&ControllerConfig::PassiveOn, &ft).cost > ev.score(&rig.controller, &ft).cost
        );
    }

    /// A diverging candidate is infeasible with a reason, never a panic; a diverging passive
    /// baseline is a setup error naming the scenario.
    #[test]
    fn diverging_candidate_is_infeasible() {
        let mut rig = RigConfig::default();
        rig.simulation.max_displacement_m = 1e-4;
        let mut o = ObjectiveConfig::from_toml(THESIS).unwrap();
        let e = Evaluator::new(&rig, &o).unwrap_err().to_string();
        assert!(e.contains("5Hz") && e.contains("passive"), "{e}");
        // the stiff Bouc–Wen model overflows at a 5 ms step while the linear passive rig does not
        rig.simulation.max_displacement_m = 0.05;
        rig.damper.model = crate::config::DamperModelConfig::BoucWen(Default::default());
        o.simulation = Some(SimulationConfig {
            dt_s: 5e-3,
            ..SimulationConfig::default()
        });
        let ev = Evaluator::new(&rig, &o).unwrap();
        let s = ev.score(&ControllerConfig::PassiveOn, &rig.force_tracking);
        assert!(s.violation >= 1000.0 && s.cost.is_infinite(), "{s:?}");
        assert!(
            s.failure.as_deref().unwrap().contains("5Hz"),
            "{:?}",
            s.failure
        );
        assert!(!s.reports[0].feasible);
    }
}
