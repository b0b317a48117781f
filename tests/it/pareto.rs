//! NSGA-II: known fronts (ZDT1, ZDT2, constrained BNH), thread independence and exact resume.

use mrtune::ga::checkpoint;
use mrtune::ga::nsga2::{hypervolume, Nsga2Config};
use mrtune::ga::samples::{MultiFunction, MultiProblem};
use mrtune::ga::*;

fn config(population: usize, generations: u64) -> GaConfig {
    GaConfig {
        population,
        algorithm: Algorithm::Nsga2(Nsga2Config::default()),
        termination: Termination {
            max_generations: Some(generations),
            ..Default::default()
        },
        ..Default::default()
    }
}

fn run(f: MultiFunction, dim: usize, cfg: GaConfig, seed: u64, threads: usize) -> Engine {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        let p = MultiProblem::new(f, dim);
        let mut e = Engine::new(cfg, p.genes().clone(), seed, &[]).unwrap();
        e.run(&p, &mut Quiet, None);
        e
    })
}

fn front_hv(e: &Engine, p: &MultiProblem) -> f64 {
    let pts: Vec<Vec<f64>> = e
        .pareto_front()
        .into_iter()
        .map(|i| i.eval.objectives)
        .collect();
    hypervolume(&pts, &p.reference())
}

fn front_bits(e: &Engine) -> Vec<u64> {
    e.pareto_front()
        .iter()
        .flat_map(|i| {
            i.genes
                .iter()
                .chain(&i.eval.objectives)
                .map(|x| x.to_bits())
        })
        .collect()
}

fn hv_history(e: &Engine) -> Vec<u64> {
    e.state
        .history
        .iter()
        .map(|h| h.hypervolume.to_bits())
        .collect()
}

/// Population 100, 100 generations (10 000 evaluations), seeds 0..10. Measured fractions of the
/// optimal hypervolume (README, "Pareto fronts"): ZDT1 0.954–0.971, BNH 0.9945–0.9957, ZDT2
/// 0.875–0.919 on seven seeds, while three seeds (1, 2 and 8) lose the front's extent early and
/// end at 0.23–0.43, NSGA-II's known weakness on ZDT2's concave front. The bounds sit below
/// the measured worst cases.
#[test]
fn nsga2_reaches_known_hypervolume_fractions() {
    for (f, dim, worst, good_seeds) in [
        (MultiFunction::Zdt1, 30, 0.94, 10),
        (MultiFunction::Bnh, 2, 0.99, 10),
        (MultiFunction::Zdt2, 30, 0.85, 7),
    ] {
        let p = MultiProblem::new(f, dim);
        let opt = p.optimal_hypervolume();
        let fractions: Vec<f64> = (0..10)
            .map(|seed| front_hv(&run(f, dim, config(100, 100), seed, 2), &p) / opt)
            .collect();
        let good = fractions.iter().filter(|&&x| x >= worst).count();
        assert!(good >= good_seeds, "{f:?}: {fractions:.4?}");
        assert!(
            fractions.iter().all(|&x| x <= 1.0 + 1e-12),
            "{f:?}: {fractions:?}"
        );
    }
    // the front of a constrained problem is feasible
    let p = MultiProblem::new(MultiFunction::Bnh, 2);
    let e = run(MultiFunction::Bnh, 2, config(40, 30), 3, 1);
    assert!(e.pareto_front().iter().all(|i| p.value(&i.genes).1 == 0.0));
}

/// The history's hypervolume never falls (NSGA-II is elitist and the set is non-dominated
/// over parents and offspring), and it is NaN for the single-objective algorithms.
#[test]
fn hypervolume_history_is_monotone() {
    let e = run(MultiFunction::Zdt1, 10, config(40, 40), 1, 2);
    let hv: Vec<f64> = e.state.history.iter().map(|h| h.hypervolume).collect();
    assert_eq!(hv.len(), 40);
    // the random first population lies beyond the reference point (g ≈ 5.5)
    assert!(hv[39] > 0.5, "{hv:?}");
    for w in hv.windows(2) {
        assert!(w[1] >= w[0], "{hv:?}");
    }
    let mut ga = config(40, 3);
    ga.algorithm = Algorithm::Ga;
    let e = run(MultiFunction::Zdt1, 10, ga, 1, 2);
    assert!(e.state.history.iter().all(|h| h.hypervolume.is_nan()));
}

#[test]
fn identical_fronts_at_1_2_and_8_threads() {
    let runs: Vec<Engine> = [1, 2, 8]
        .iter()
        .map(|&t| run(MultiFunction::Bnh, 2, config(40, 25), 9, t))
        .collect();
    for e in &runs[1..] {
        assert_eq!(front_bits(e), front_bits(&runs[0]));
        assert_eq!(hv_history(e), hv_history(&runs[0]));
    }
    assert!(!runs[0].pareto_front().is_empty());
}

struct SnapAt(u64, Option<Vec<u8>>);
impl Observer for SnapAt {
    fn on_generation(&mut self, s: &GenerationStats, e: &Engine, _: &Timing) -> Control {
        if s.generation == self.0 {
            self.1 = Some(checkpoint::to_bytes(e, "fp"));
        }
        Control::Continue
    }
}

#[test]
fn resume_from_a_checkpoint_ends_with_the_same_front() {
    let p = MultiProblem::new(MultiFunction::Zdt1, 8);
    let cfg = config(24, 30);
    let mut full = Engine::new(cfg.clone(), p.genes().clone(), 4, &[]).unwrap();
    let rf = full.run(&p, &mut Quiet, None);
    for k in [0, 1, 13, 29] {
        let mut e = Engine::new(cfg.clone(), p.genes().clone(), 4, &[]).unwrap();
        let mut snap = SnapAt(k, None);
        e.run(&p, &mut snap, None);
        let mut resumed = checkpoint::from_bytes(&snap.1.unwrap(), "fp").unwrap();
        let rr = resumed.run(&p, &mut Quiet, None);
        assert_eq!(rf, rr, "resume at {k}");
        assert_eq!(
            front_bits(&full),
            front_bits(&resumed),
            "front after resume at {k}"
        );
        assert_eq!(
            hv_history(&full),
            hv_history(&resumed),
            "history after resume at {k}"
        );
    }
}

#[test]
fn nsga2_refuses_a_polish_and_restarts() {
    let mut c = config(20, 5);
    c.polish = Some(Polish::NelderMead {
        max_evaluations: 10,
        step: 0.05,
    });
    assert!(c.validate().unwrap_err().to_string().contains("polish"));
    let mut c = config(3, 5);
    c.polish = None;
    assert!(c.validate().unwrap_err().to_string().contains("population"));
}
