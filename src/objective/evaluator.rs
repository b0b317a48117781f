//! The [`Evaluator`]: a rig and an objective prepared once (scenarios, passive baselines),
//! scoring controllers scalar or in lanes into a [`Score`].

use super::*;
use crate::config::{ConfigError, ControllerConfig, ForceTrackingConfig, RigConfig};
use crate::control::ForcePi;
use crate::sim::report::ScenarioReport;
use crate::sim::{
    batch_width, DriveTable, LaneParams, MetricSet, Metrics, RunResult, Scenario, Simulator,
};

/// One scenario ready to score: the variant's simulator, excitation, passive metrics, weight.
#[derive(Debug, Clone)]
pub struct Prepared {
    /// `5Hz` for the nominal rig, `stiff+20%@5Hz` for a variant.
    pub label: String,
    pub frequency_hz: f64,
    pub weight: f64,
    pub sim: Simulator,
    pub scenario: Scenario,
    pub passive: Metrics,
    /// The scenario's excitation table for the lane batches (constant speeds), made by the
    /// first batch that needs it, so an evaluator that only scores one at a time never
    /// makes it. A batch ignores it where it no longer matches the scenario.
    pub drive: std::sync::OnceLock<Option<std::sync::Arc<DriveTable>>>,
}

/// A candidate's full score.
#[derive(Debug, Clone, PartialEq)]
pub struct Score {
    pub cost: f64,
    pub violation: f64,
    pub failure: Option<String>,
    /// Per-scenario cost J_s.
    pub scenario_costs: Vec<f64>,
    /// The `[pareto]` terms (scenario-weighted means; +∞ for a diverged candidate), empty
    /// without a `[pareto]` table.
    pub objectives: Vec<f64>,
    pub reports: Vec<ScenarioReport>,
}

/// Scores controllers of one family on one rig against one objective.
#[derive(Debug, Clone)]
pub struct Evaluator {
    pub objective: ObjectiveConfig,
    pub prepared: Vec<Prepared>,
    pub i_max: f64,
}

/// The objective cannot be set up (the passive rig itself diverges, or a variant is invalid).
#[derive(Debug, thiserror::Error)]
pub enum ObjectiveError {
    #[error("scenario {label}: the passive rig diverges ({why}); check the plant and excitation")]
    PassiveDiverged { label: String, why: String },
    #[error(transparent)]
    Config(#[from] ConfigError),
}

impl Evaluator {
    /// Prepares every scenario (runs the passive baselines once).
    pub fn new(rig: &RigConfig, objective: &ObjectiveConfig) -> Result<Self, ObjectiveError> {
        objective.validate()?;
        let mut prepared = Vec::new();
        let variants = objective.variants_or_nominal();
        let nominal_only = objective.variants.is_empty();
        let crossing_hz = match &objective.crossings {
            Some(c) => match &c.at_hz {
                Some(at) => at.clone(),
                None => crossings::find(rig, objective)?,
            },
            None => Vec::new(),
        };
        let points = scenarios::points(
            &objective.frequencies_hz,
            objective.frequency_weights.as_deref(),
            objective.jitter.as_ref(),
            &objective.ramps,
            objective
                .crossings
                .as_ref()
                .map(|c| (c, crossing_hz.as_slice())),
        );
        for v in &variants {
            let r = objective.rig_of(rig, v)?;
            let sim = Simulator::from(&r);
            let passive = sim.passive();
            // the grid comes first, in order, so a grid point's index is its position
            for (i, pt) in points.iter().enumerate() {
                let f = pt.frequency_hz * v.speed_scale;
                let key = if pt.kind.is_empty() {
                    format!("frequencies_hz[{i}]")
                } else {
                    format!("{} frequency {f} Hz", pt.kind)
                };
                crate::config::check_sampling(
                    &format!("{key} (variant {})", v.name),
                    f,
                    r.simulation.dt_s,
                )?;
                let what = if pt.kind.is_empty() {
                    format!("{}Hz", fmt_num(f))
                } else {
                    format!("{}@{}Hz", pt.kind, fmt_num(f))
                };
                let label = match (nominal_only, pt.kind.is_empty()) {
                    (true, _) => what,
                    (false, true) => format!("{}@{what}", v.name),
                    (false, false) => format!("{}:{what}", v.name),
                };
                let mut sc = sim.scenario(f);
                if let Some((from, ramp)) = pt.ramp {
                    let from = from * v.speed_scale;
                    crate::config::check_sampling(
                        &format!("{} from_hz (variant {})", pt.kind, v.name),
                        from,
                        r.simulation.dt_s,
                    )?;
                    let mut ex = sc.excitation;
                    ex.omega0 = 2.0 * std::f64::consts::PI * from;
                    ex.ramp_s = ramp;
                    sc = sc.with_excitation(ex, r.sensors.seed);
                }
                let p = passive.run(&sc, &mut passive.workspace()).map_err(|d| {
                    ObjectiveError::PassiveDiverged {
                        label: label.clone(),
                        why: d.to_string(),
                    }
                })?;
                prepared.push(Prepared {
                    label,
                    frequency_hz: f,
                    weight: pt.weight * v.weight,
                    drive: std::sync::OnceLock::new(),
                    sim: sim.clone(),
                    scenario: sc,
                    passive: p,
                });
            }
        }
        Ok(Evaluator {
            objective: objective.clone(),
            prepared,
            i_max: rig.damper.i_max_a,
        })
    }

    /// The control law and force loop of one candidate on scenario `p`'s rig.
    fn lane(p: &Prepared, controller: &ControllerConfig, ft: &ForceTrackingConfig) -> LaneParams {
        LaneParams {
            outer: controller.outer(p.sim.i_max),
            force_pi: ForcePi {
                kp: ft.kp_a_per_n,
                ki: ft.ki_a_per_n_s,
                i_max: p.sim.i_max,
            },
        }
    }

    /// Scores one controller (with its force-loop gains) on every scenario. The scenarios run
    /// on rayon's threads (each is independent and deterministic, and the results are taken in
    /// scenario order, so the score does not depend on the thread count).
    pub fn score(&self, controller: &ControllerConfig, ft: &ForceTrackingConfig) -> Score {
        use rayon::prelude::*;
        let runs: Vec<RunResult> = self
            .prepared
            .par_iter()
            .map(|p| {
                let sim = p.sim.with_lane(&Self::lane(p, controller, ft));
                sim.run(&p.scenario, &mut sim.workspace())
            })
            .collect();
        self.score_runs(controller, &runs)
    }

    /// Scores many candidates, bit for bit as [`Evaluator::score`] on each: every scenario's
    /// candidates run in lane batches of [`batch_width`] ([`Simulator::run_batch`]), and the
    /// batches of all scenarios are spread over rayon's threads. The output order matches the
    /// input.
    pub fn score_batch(
        &self,
        candidates: &[(ControllerConfig, ForceTrackingConfig)],
    ) -> Vec<Score> {
        self.score_batch_cancellable(candidates, None)
            .expect("a batch without a cancel flag runs to its end")
    }

    /// [`Evaluator::score_batch`], given up (`None`) once `cancel` is set: lane batches not
    /// yet started are skipped, so a signal ends a generation within one lane batch.
    pub fn score_batch_cancellable(
        &self,
        candidates: &[(ControllerConfig, ForceTrackingConfig)],
        cancel: Option<&std::sync::atomic::AtomicBool>,
    ) -> Option<Vec<Score>> {
        self.score_batch_with(candidates, cancel, MetricSet::ALL)
    }

    /// The optional metrics the score itself reads: the transmitted force where a weight or
    /// a Pareto term uses it, the force-tracking error where a constraint bounds it.
    pub fn scored_metrics(&self) -> MetricSet {
        let o = &self.objective;
        let pareto = |prefix: &str| {
            o.pareto
                .as_ref()
                .is_some_and(|p| p.terms.iter().any(|t| t.starts_with(prefix)))
        };
        MetricSet {
            transmitted: o.weights.transmitted_rms != 0.0
                || o.weights.transmitted_peak != 0.0
                || pareto("transmitted"),
            tracking: o.constraints.max_force_tracking_rms_n.is_some(),
        }
    }

    /// [`Evaluator::score_batch_cancellable`] for the tuning path: the same costs,
    /// violations, objectives and report lines ([`report_of`](super::report_of)) bit for
    /// bit, but the batched loop accumulates only [`Evaluator::scored_metrics`], so the
    /// scenario reports' other metrics (transmitted force, tracking error, largest current)
    /// read 0 where no score term needs them.
    pub fn score_batch_for_tuning(
        &self,
        candidates: &[(ControllerConfig, ForceTrackingConfig)],
        cancel: Option<&std::sync::atomic::AtomicBool>,
    ) -> Option<Vec<Score>> {
        self.score_batch_with(candidates, cancel, self.scored_metrics())
    }

    fn score_batch_with(
        &self,
        candidates: &[(ControllerConfig, ForceTrackingConfig)],
        cancel: Option<&std::sync::atomic::AtomicBool>,
        needs: MetricSet,
    ) -> Option<Vec<Score>> {
        use rayon::prelude::*;
        use std::sync::atomic::Ordering;
        let cancelled = || cancel.is_some_and(|c| c.load(Ordering::SeqCst));
        let n = candidates.len();
        // the widest batch that still gives every thread a job (batches of 8 where 16 would
        // leave a thread idle); the results do not depend on it, every lane has the scalar bits
        let mut width = batch_width();
        while width > 8 && self.prepared.len() * n.div_ceil(width) < rayon::current_num_threads() {
            width /= 2;
        }
        let jobs: Vec<(usize, usize)> = (0..self.prepared.len())
            .flat_map(|s| (0..n).step_by(width).map(move |start| (s, start)))
            .collect();
        let done: Vec<Vec<RunResult>> = jobs
            .par_iter()
            .map(|&(s, start)| {
                if cancelled() {
                    return Vec::new();
                }
                let p = &self.prepared[s];
                let lanes: Vec<LaneParams> = candidates[start..(start + width).min(n)]
                    .iter()
                    .map(|(c, ft)| Self::lane(p, c, ft))
                    .collect();
                let drive = p
                    .drive
                    .get_or_init(|| p.sim.drive_table(&p.scenario).map(std::sync::Arc::new));
                p.sim
                    .run_batch_for(&p.scenario, &lanes, needs, drive.as_deref())
            })
            .collect();
        // regroup per candidate, scenarios in order
        let mut runs: Vec<Vec<RunResult>> = (0..n)
            .map(|_| Vec::with_capacity(self.prepared.len()))
            .collect();
        for (&(_, start), batch) in jobs.iter().zip(done) {
            for (k, r) in batch.into_iter().enumerate() {
                runs[start + k].push(r);
            }
        }
        if cancelled() {
            return None;
        }
        Some(
            candidates
                .par_iter()
                .zip(runs)
                .map(|((c, _), r)| self.score_runs(c, &r))
                .collect(),
        )
    }

    /// The score of one controller from its run on each scenario, in order.
    fn score_runs(&self, controller: &ControllerConfig, runs: &[RunResult]) -> Score {
        let w = &self.objective.weights;
        let hc = &self.objective.constraints;
        let mut costs = Vec::with_capacity(self.prepared.len());
        let mut reports = Vec::with_capacity(self.prepared.len());
        let mut violation = 0.0;
        let mut failure = None;
        for (p, out) in self.prepared.iter().zip(runs) {
            let mut r = ScenarioReport::new(
                p.frequency_hz,
                controller.name(),
                out,
                &p.passive,
                &p.sim.mount_names(),
            );
            r.label = p.label.clone();
            match out {
                Ok(m) => {
                    let mut j = 0.0;
                    for d in 0..3 {
                        let rr = ratio(m.rms[d], p.passive.rms[d]);
                        let pr = ratio(m.peak[d], p.passive.peak[d]);
                        j += w.rms[d] * rr + w.peak[d] * pr;
                        if hc.no_worse_than_passive {
                            violation += (rr - 1.0).max(0.0) + (pr - 1.0).max(0.0);
                        }
                    }
                    j += w.current * m.mean_current_a / self.i_max;
                    if w.transmitted_rms != 0.0 {
                        j += w.transmitted_rms
                            * ratio(m.transmitted_rms_n, p.passive.transmitted_rms_n);
                    }
                    if w.transmitted_peak != 0.0 {
                        j += w.transmitted_peak
                            * ratio(m.transmitted_peak_n, p.passive.transmitted_peak_n);
                    }
                    j += w.over_v_lim * m.over_v_lim_fraction;
                    if let Some(b) = hc.max_force_tracking_rms_n {
                        violation += ((m.force_tracking_rms_n - b) / b).max(0.0);
                    }
                    costs.push(j);
                }
                Err(d) => {
                    let t_end = p.sim.sim.duration_s;
                    violation += 1000.0 * (2.0 - d.t / t_end);
                    failure.get_or_insert_with(|| format!("{}: {}", p.label, d));
                    costs.push(f64::INFINITY);
                }
            }
            reports.push(r);
        }
        let cost = if failure.is_some() {
            f64::INFINITY
        } else {
            self.aggregate(&costs)
        };
        let objectives = match &self.objective.pareto {
            None => Vec::new(),
            Some(_) if failure.is_some() => vec![f64::INFINITY; self.pareto_terms().len()],
            Some(pc) => pc
                .terms
                .iter()
                .map(|t| {
                    let (mut num, mut den) = (0.0, 0.0);
                    for (p, out) in self.prepared.iter().zip(runs) {
                        if let Ok(m) = out {
                            num += p.weight * term_value(t, m, &p.passive, self.i_max);
                            den += p.weight;
                        }
                    }
                    num / den
                })
                .collect(),
        };
        Score {
            cost,
            violation,
            failure,
            scenario_costs: costs,
            objectives,
            reports,
        }
    }

    /// J from the per-scenario costs J_s, by the objective's aggregate (in scenario order).
    pub fn aggregate(&self, costs: &[f64]) -> f64 {
        match self.objective.aggregate {
            Aggregate::WeightedSum => costs
                .iter()
                .zip(&self.prepared)
                .map(|(c, p)| c * p.weight)
                .sum(),
            Aggregate::WorstCase => costs.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            Aggregate::Mean => {
                let (mut num, mut den) = (0.0, 0.0);
                for (c, p) in costs.iter().zip(&self.prepared) {
                    num += c * p.weight;
                    den += p.weight;
                }
                num / den
            }
        }
    }

    /// The `[pareto]` terms (empty without the table).
    pub fn pareto_terms(&self) -> &[String] {
        self.objective.pareto.as_ref().map_or(&[], |p| &p.terms)
    }

    /// Labels of the scenarios, in order.
    pub fn labels(&self) -> Vec<String> {
        self.prepared.iter().map(|p| p.label.clone()).collect()
    }
}

/// The best constant coil current on this objective: a 17-point grid over [0, I_max], then a
/// golden-section search between the best point's neighbours (J of a constant current is
/// smooth in I) until the bracket is narrower than [`CONSTANT_CURRENT_TOLERANCE`] × I_max.
/// Deterministic; 30–31 evaluations (the grid's 17 as one batch), where a fixed 20 steps took
/// 39. Returns the current and its score.
pub fn best_constant_current(ev: &Evaluator, ft: &ForceTrackingConfig) -> (f64, Score) {
    let i_max = ev.i_max;
    let constant = |i: f64| ControllerConfig::Constant { current_a: i };
    let score = |i: f64| ev.score(&constant(i), ft);
    let better = |a: &Score, b: &Score| {
        (a.violation, a.cost)
            .partial_cmp(&(b.violation, b.cost))
            .is_some_and(|o| o.is_lt())
    };
    let n = 16;
    let grid: Vec<f64> = (0..=n).map(|k| i_max * k as f64 / n as f64).collect();
    let scores = ev.score_batch(&grid.iter().map(|&i| (constant(i), *ft)).collect::<Vec<_>>());
    let mut bk = 0;
    for k in 1..=n {
        if better(&scores[k], &scores[bk]) {
            bk = k;
        }
    }
    let mut best = (grid[bk], scores[bk].clone());
    let (mut lo, mut hi) = (grid[bk.saturating_sub(1)], grid[(bk + 1).min(n)]);
    let g = (5f64.sqrt() - 1.0) / 2.0;
    let (mut a, mut b) = (hi - g * (hi - lo), lo + g * (hi - lo));
    let (mut sa, mut sb) = (score(a), score(b));
    // the tolerance is reached within 12 steps; the cap ends a bracket that became NaN
    for _ in 0..60 {
        if b - a <= CONSTANT_CURRENT_TOLERANCE * i_max {
            break;
        }
        if better(&sa, &sb) {
            hi = b;
            (b, sb) = (a, sa);
            a = hi - g * (hi - lo);
            sa = score(a);
        } else {
            lo = a;
            (a, sa) = (b, sb);
            b = lo + g * (hi - lo);
            sb = score(b);
        }
    }
    for (i, s) in [(a, sa), (b, sb)] {
        if better(&s, &best.1) {
            best = (i, s);
        }
    }
    best
}

/// Where [`best_constant_current`] stops: its last two points lie closer than this fraction of
/// I_max (0.15 mA at 1.5 A: the fourth decimal of the ampere figure that reports print).
pub const CONSTANT_CURRENT_TOLERANCE: f64 = 1e-4;

/// The "oracle schedule" of spec §4.6: in each scenario the better of 0 A and I_max, chosen
/// with hindsight, aggregated as the objective does. A causal controller can approach it
/// but has to find out where it is in the band; it is a reference, not a hard bound.
pub fn oracle_schedule(ev: &Evaluator, ft: &ForceTrackingConfig) -> f64 {
    let off = ev.score(&ControllerConfig::PassiveOff, ft);
    let on = ev.score(&ControllerConfig::PassiveOn, ft);
    let best: Vec<f64> = off
        .scenario_costs
        .iter()
        .zip(&on.scenario_costs)
        .map(|(a, b)| a.min(*b))
        .collect();
    ev.aggregate(&best)
}

pub(super) fn ratio(x: f64, passive: f64) -> f64 {
    if passive > 0.0 {
        x / passive
    } else {
        1.0
    }
}

pub(super) fn fmt_num(f: f64) -> String {
    if f.fract() == 0.0 {
        format!("{f:.0}")
    } else {
        format!("{f}")
    }
}
