//! The improved GA: self-adaptive mutation, stall judged by relative improvement, and the
//! restarted local CMA-ES phase with a reserved share of the budget.

use mrtune::ga::checkpoint;
use mrtune::ga::samples::{Function, TestProblem};
use mrtune::ga::*;

use super::observers::{budget, in_pool, Events, SnapAt};

/// The settings of `examples/bbob/run.py`'s `ga-local`.
fn improved(evals: u64) -> GaConfig {
    GaConfig {
        mutation: Mutation::SelfAdaptive {
            sigma0: 0.1,
            rate: Some(0.1),
        },
        stall: Some(StallReseed {
            generations: 10,
            fraction: 0.3,
            sigma: 0.05,
            relative: Some(1e-3),
        }),
        polish: Some(Polish::Cmaes {
            share: Some(0.8),
            max_evaluations: None,
            sigma: 0.05,
        }),
        termination: budget(evals),
        ..Default::default()
    }
}

/// On the functions where the plain GA fails (rotated ellipsoid 8.6e3, Rosenbrock 6.9 worst
/// of 5 seeds at 20 000 evaluations, 10-D), the improved GA reaches the optimum. Bounds are
/// the measured worst cases of `cargo run --release --features dev --example algo_explore` (sphere 2.6e-22,
/// Rosenbrock 7.6e-12, rotated ellipsoid 8.8e-22) with orders of margin.
#[test]
fn the_local_phase_solves_what_the_ga_cannot() {
    for (f, bound) in [
        (Function::Sphere, 1e-15),
        (Function::Rosenbrock, 1e-8),
        (Function::RotatedEllipsoid, 1e-12),
    ] {
        for seed in 0..5 {
            let p = TestProblem::new(f, 10);
            let mut e = Engine::new(improved(20_000), p.genes().clone(), seed, &[]).unwrap();
            let r = e.run(&p, &mut Quiet, None);
            let gap = r.best.eval.cost - p.optimum();
            assert!(
                r.best.eval.is_feasible() && gap >= -1e-12 && gap < bound,
                "{f:?}, seed {seed}: gap {gap:e}"
            );
            // the last local generation is cut to the budget: never a single evaluation over
            assert!(r.evaluations <= 20_000, "{}", r.evaluations);
            assert_eq!(r.reason, TerminationReason::MaxEvaluations);
        }
    }
}

/// The share is reserved: the global phase stops at half the budget, the local phase gets
/// the other half and reports it, and its restarts are marked in the history.
#[test]
fn the_local_share_is_reserved_and_restarts_are_reported() {
    let p = TestProblem::new(Function::Rastrigin, 5);
    let mut e = Engine::new(improved(6_000), p.genes().clone(), 2, &[]).unwrap();
    let mut ev = Events::default();
    let r = e.run(&p, &mut ev, None);
    let budget = ev.0.iter().find_map(|e| match e {
        Event::LocalStarted { evaluations } => Some(*evaluations),
        _ => None,
    });
    let budget = budget.expect("the local phase ran");
    assert!((4_700..=4_800).contains(&budget), "local budget {budget}");
    assert_eq!(r.evaluations, 6_000);
    // Rastrigin's local minima make the local CMA-ES converge and restart, and the observer
    // hears it as a local restart (not as a GA re-seed)
    assert!(e.state.history.iter().any(|h| h.reseeded));
    assert!(ev
        .0
        .iter()
        .any(|e| matches!(e, Event::LocalRestarted { lambda, .. } if *lambda >= 16)));
    assert!(e.state.polished);
}

/// Self-adaptive steps, the relative stall rule and the local phase keep the engine's
/// promises: 1, 2 and 8 threads give the same bits, and a checkpoint taken in the global
/// phase, at the switch, or inside the local phase resumes to the same end.
#[test]
fn the_improved_ga_is_thread_independent_and_resumes_bit_identical() {
    let cfg = improved(4_000);
    let f = Function::Rastrigin;
    let run = |threads: usize, snap_at: Option<u64>| {
        in_pool(threads, || {
            let p = TestProblem::new(f, 10);
            let mut e = Engine::new(cfg.clone(), p.genes().clone(), 4, &[]).unwrap();
            let mut snap = SnapAt(snap_at, None);
            e.run(&p, &mut snap, None);
            (e, snap.1)
        })
    };
    let (full, _) = run(1, None);
    for t in [2, 8] {
        let (other, _) = run(t, None);
        assert_eq!(bits(&full), bits(&other), "{t} threads");
        assert_eq!(full.best(), other.best());
    }
    let switch = full
        .state
        .history
        .iter()
        .position(|h| h.evaluations >= 2_000)
        .expect("global phase ended") as u64;
    let last = full.state.generation;
    assert!(last > switch + 3, "the local phase ran several generations");
    let p = TestProblem::new(f, 10);
    for k in [3, switch - 1, switch, switch + 2, last - 1] {
        let (_, bytes) = run(1, Some(k));
        let mut resumed = checkpoint::from_bytes(&bytes.expect("snapshot"), "fp").unwrap();
        resumed.run(&p, &mut Quiet, None);
        assert_eq!(bits(&full), bits(&resumed), "resumed at {k}");
        assert_eq!(full.best(), resumed.best(), "resumed at {k}");
    }
}

/// The history's bits, with each generation's restart flag.
fn bits(e: &Engine) -> Vec<u64> {
    let mut v = super::ga::history_bits(e);
    v.extend(e.state.history.iter().map(|h| h.reseeded as u64));
    v
}

/// A slow trickle of improvements kept the old stall rule from ever firing (the fuzzy PID's
/// trap at J ≈ 2.079 improved by ~1e-4 a generation). Judged by relative improvement over the
/// window, the same run re-seeds.
#[test]
fn a_trickle_of_tiny_improvements_no_longer_hides_a_stall() {
    let count = |relative: Option<f64>| {
        let p = TestProblem::new(Function::Sphere, 10);
        let cfg = GaConfig {
            stall: Some(StallReseed {
                generations: 5,
                fraction: 0.3,
                sigma: 0.05,
                relative,
            }),
            termination: Termination {
                max_generations: Some(200),
                ..Default::default()
            },
            ..Default::default()
        };
        let mut e = Engine::new(cfg, p.genes().clone(), 0, &[]).unwrap();
        let mut ev = Events::default();
        e.run(&p, &mut ev, None);
        ev.0.iter()
            .filter(|e| matches!(e, Event::Reseeded { .. }))
            .count()
    };
    // the GA on the sphere improves its best almost every generation, by ever smaller amounts
    let absolute = count(None);
    let relative = count(Some(0.05));
    assert!(
        relative > absolute,
        "relative rule re-seeded {relative} times, absolute {absolute}"
    );
}

/// Bad local-phase and stall settings name their key.
#[test]
fn bad_local_and_stall_settings_are_refused() {
    let mut cfg = improved(1_000);
    cfg.polish = Some(Polish::Cmaes {
        share: Some(1.5),
        max_evaluations: None,
        sigma: 0.05,
    });
    assert!(cfg
        .validate()
        .unwrap_err()
        .to_string()
        .contains("polish.share"));
    cfg.polish = Some(Polish::Cmaes {
        share: Some(0.5),
        max_evaluations: None,
        sigma: 0.05,
    });
    cfg.termination.max_evaluations = None;
    let e = cfg.validate().unwrap_err().to_string();
    assert!(e.contains("max_evaluations"), "{e}");
    let mut cfg = improved(1_000);
    cfg.stall.as_mut().unwrap().relative = Some(-1.0);
    assert!(cfg
        .validate()
        .unwrap_err()
        .to_string()
        .contains("stall.relative"));
    let mut cfg = improved(1_000);
    cfg.mutation = Mutation::SelfAdaptive {
        sigma0: 0.0,
        rate: None,
    };
    assert!(cfg.validate().unwrap_err().to_string().contains("sigma0"));
}

/// Restarts: three independent runs share the budget (each of the first two stops at its
/// third), the best of all is kept, and the run is thread-independent and resumes
/// bit-identical across a restart.
#[test]
fn restarts_share_the_budget_keep_the_best_and_resume_exactly() {
    let cfg = GaConfig {
        algorithm: Algorithm::Shade(Default::default()),
        restarts: Some(restarts::Restarts { runs: 3 }),
        termination: Termination {
            max_evaluations: Some(3_000),
            ..Default::default()
        },
        ..Default::default()
    };
    let f = Function::Rastrigin;
    let run = |threads: usize, snap_at: Option<u64>| {
        in_pool(threads, || {
            let p = TestProblem::new(f, 5);
            let mut e = Engine::new(cfg.clone(), p.genes().clone(), 7, &[]).unwrap();
            let mut ev = Events::default();
            let mut snap = SnapAt(snap_at, None);
            struct Both<'a>(&'a mut Events, &'a mut SnapAt);
            impl Observer for Both<'_> {
                fn on_generation(
                    &mut self,
                    s: &GenerationStats,
                    e: &Engine,
                    t: &Timing,
                ) -> Control {
                    self.1.on_generation(s, e, t)
                }
                fn on_event(&mut self, e: &Event) {
                    self.0.on_event(e)
                }
            }
            let r = e.run(&p, &mut Both(&mut ev, &mut snap), None);
            (e, r, ev, snap.1)
        })
    };
    let (full, r, ev, _) = run(1, None);
    let starts: Vec<u64> =
        ev.0.iter()
            .filter_map(|e| match e {
                Event::Restarted { generation, .. } => Some(*generation),
                _ => None,
            })
            .collect();
    assert_eq!(starts.len(), 2, "two restarts for three runs");
    assert!(r.evaluations <= 3_000 + 20, "{}", r.evaluations);
    // each of the first two runs stopped near its third of the budget
    let at = |g: u64| full.state.history[g as usize - 1].evaluations;
    assert!((1_000..1_100).contains(&at(starts[0])), "{}", at(starts[0]));
    assert!((2_000..2_100).contains(&at(starts[1])), "{}", at(starts[1]));
    // the best is the best of every generation of every run
    let min = full
        .state
        .history
        .iter()
        .map(|h| h.gen_best)
        .fold(f64::INFINITY, f64::min);
    assert_eq!(r.best.eval.cost, min);
    for t in [2, 8] {
        let (other, ..) = run(t, None);
        assert_eq!(bits(&full), bits(&other), "{t} threads");
    }
    let p = TestProblem::new(f, 5);
    for k in [starts[0] - 1, starts[0], starts[1] + 1] {
        let (.., bytes) = run(1, Some(k));
        let mut resumed = checkpoint::from_bytes(&bytes.expect("snapshot"), "fp").unwrap();
        resumed.run(&p, &mut Quiet, None);
        assert_eq!(bits(&full), bits(&resumed), "resumed at {k}");
        assert_eq!(full.best(), resumed.best());
    }
    let mut bad = cfg.clone();
    bad.restarts = Some(restarts::Restarts { runs: 0 });
    assert!(bad
        .validate()
        .unwrap_err()
        .to_string()
        .contains("restarts.runs"));
}

/// Regression: a run bounded by generations with a local phase of its own budget ran the
/// local phase for one generation only, because the generation limit still applied to it.
#[test]
fn a_generation_bounded_run_gets_its_whole_local_budget() {
    let p = TestProblem::new(Function::RotatedEllipsoid, 5);
    let cfg = GaConfig {
        polish: Some(Polish::Cmaes {
            share: None,
            max_evaluations: Some(2_000),
            sigma: 0.05,
        }),
        termination: Termination {
            max_generations: Some(30),
            ..Default::default()
        },
        ..Default::default()
    };
    let mut e = Engine::new(cfg, p.genes().clone(), 1, &[]).unwrap();
    let r = e.run(&p, &mut Quiet, None);
    let global = e.state.history[29].evaluations;
    assert_eq!(r.reason, TerminationReason::MaxGenerations);
    assert!(
        r.evaluations >= global + 1_990,
        "{} after {global}",
        r.evaluations
    );
    assert!(r.evaluations <= global + 2_000);
}

/// Regression: once the local phase had restarted, every later generation was marked as a
/// restart too (the flag lingered). Only the first generation of each restart is marked.
#[test]
fn only_the_first_generation_of_a_local_restart_is_marked() {
    let p = TestProblem::new(Function::Rastrigin, 5);
    let mut e = Engine::new(improved(6_000), p.genes().clone(), 2, &[]).unwrap();
    let mut ev = Events::default();
    e.run(&p, &mut ev, None);
    let restarts =
        ev.0.iter()
            .filter(|e| matches!(e, Event::LocalRestarted { .. }))
            .count();
    let marked = e.state.history.iter().filter(|h| h.reseeded).count();
    let global_reseeds =
        ev.0.iter()
            .filter(|e| matches!(e, Event::Reseeded { .. }))
            .count();
    assert!(restarts >= 1);
    assert_eq!(marked, restarts + global_reseeds);
}
