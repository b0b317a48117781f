//! GA engine: known optima, determinism across threads, exact resume, checkpoint errors,
//! operator invariants.

use mrtune::ga::checkpoint::{self, CheckpointError};
use mrtune::ga::samples::{Function, TestProblem};
use mrtune::ga::*;

use super::observers::{budget, in_pool, Events, LogSaver, SnapAt};
use proptest::prelude::*;

fn config(gens: u64) -> GaConfig {
    GaConfig {
        termination: Termination {
            max_generations: Some(gens),
            ..Default::default()
        },
        ..Default::default()
    }
}

fn solve(f: Function, seed: u64, cfg: GaConfig) -> (GaResult, TestProblem) {
    let p = TestProblem::new(f, 10);
    let mut e = Engine::new(cfg, p.genes().clone(), seed, &[]).unwrap();
    (e.run(&p, &mut Quiet, None), p)
}

/// Default settings (population 40, 500 generations ≈ 18 000 evaluations after the cache),
/// 10-D, seeds 0..10: every seed reaches the stated target. Targets were chosen from measured
/// worst cases with a margin (docs/algorithms.md): sphere 1.3e-6, Rosenbrock 7.2, Rastrigin
/// 1.0e-4, Ackley 3.7e-3, bound optimum exact, constrained 8.1e-2.
#[test]
fn default_ga_reaches_stated_targets_on_ten_seeds() {
    let targets = [
        (Function::Sphere, 1e-5),
        (Function::Rosenbrock, 10.0),
        (Function::Rastrigin, 1e-3),
        (Function::Ackley, 1e-2),
        (Function::BoundOptimum, 1e-12),
        (Function::Constrained, 0.2),
    ];
    for (f, target) in targets {
        for seed in 0..10 {
            let (r, p) = solve(f, seed, config(500));
            assert!(r.best.eval.is_feasible(), "{f:?} seed {seed}: infeasible");
            let gap = r.best.eval.cost - p.optimum();
            assert!(
                gap >= -1e-9 && gap < target,
                "{f:?} seed {seed}: gap {gap} >= {target}"
            );
            assert!(r.evaluations <= 20_000);
        }
    }
}

/// The optimum on a bound is hit exactly (clamping keeps the bound value reachable).
#[test]
fn bound_optimum_is_exact() {
    let (r, _) = solve(Function::BoundOptimum, 3, config(300));
    assert!(r.best.genes.iter().all(|&x| x == 5.0), "{:?}", r.best.genes);
}

/// Nelder–Mead polish spends its own budget and never makes the best worse; on Rosenbrock
/// (a curved valley the GA crawls along) it improves every one of 5 seeds.
#[test]
fn polish_improves_rosenbrock_within_its_budget() {
    for seed in 0..5 {
        let (plain, _) = solve(Function::Rosenbrock, seed, config(200));
        let mut cfg = config(200);
        cfg.polish = Some(Polish::NelderMead {
            max_evaluations: 3000,
            step: 0.05,
        });
        let (pol, _) = solve(Function::Rosenbrock, seed, cfg);
        assert!(pol.best.eval.cost < plain.best.eval.cost, "seed {seed}");
        assert!(pol.evaluations <= plain.evaluations + 3000);
    }
}

#[test]
fn termination_reasons_are_named() {
    let mut cfg = config(10_000);
    cfg.termination.target_cost = Some(1e-3);
    assert_eq!(
        solve(Function::Sphere, 1, cfg).0.reason,
        TerminationReason::TargetCost
    );
    let mut cfg = config(10_000);
    cfg.termination.max_evaluations = Some(1000);
    let (r, _) = solve(Function::Sphere, 1, cfg);
    assert_eq!(r.reason, TerminationReason::MaxEvaluations);
    assert!(r.evaluations >= 1000 && r.evaluations < 1040);
    let mut cfg = config(10_000);
    cfg.termination.stall_generations = Some(15);
    cfg.termination.stall_tolerance = 1e-3;
    assert_eq!(
        solve(Function::Sphere, 1, cfg).0.reason,
        TerminationReason::Stalled
    );
    assert_eq!(solve(Function::Sphere, 1, config(7)).0.generations, 7);
    // an external cancel flag stops after the current generation
    let flag = std::sync::atomic::AtomicBool::new(true);
    let p = TestProblem::new(Function::Sphere, 10);
    let mut e = Engine::new(config(100), p.genes().clone(), 1, &[]).unwrap();
    assert_eq!(
        e.run(&p, &mut Quiet, Some(&flag)).reason,
        TerminationReason::Cancelled
    );
}

/// Elites and clones are never re-evaluated: the cache is hit and evaluations stay below
/// generations × population.
#[test]
fn cache_prevents_reevaluation() {
    let (r, _) = solve(Function::Sphere, 2, config(50));
    assert!(
        r.cache_hits >= 2 * 49,
        "elites alone give 2 hits per generation: {}",
        r.cache_hits
    );
    assert_eq!(r.evaluations + r.cache_hits, 50 * 40);
}

#[test]
fn stall_reseeding_is_reported() {
    let mut cfg = config(300);
    cfg.stall = Some(StallReseed {
        generations: 5,
        fraction: 0.5,
        sigma: 0.05,
        relative: None,
    });
    let p = TestProblem::new(Function::Rastrigin, 10);
    let mut e = Engine::new(cfg, p.genes().clone(), 4, &[]).unwrap();
    struct Count(usize);
    impl Observer for Count {
        fn on_event(&mut self, ev: &Event) {
            if matches!(ev, Event::Reseeded { .. }) {
                self.0 += 1;
            }
        }
    }
    let mut c = Count(0);
    e.run(&p, &mut c, None);
    assert!(c.0 > 0);
    assert_eq!(c.0, e.state.history.iter().filter(|h| h.reseeded).count());
}

/// Seed genomes (warm start) enter the first population, repaired into bounds.
#[test]
fn seed_genomes_warm_start() {
    let p = TestProblem::new(Function::Sphere, 10);
    let mut e = Engine::new(
        config(1),
        p.genes().clone(),
        0,
        &[vec![0.0; 10], vec![99.0; 10]],
    )
    .unwrap();
    assert_eq!(e.state.genomes[0], vec![0.0; 10]);
    assert_eq!(e.state.genomes[1], vec![5.12; 10]);
    let r = e.run(&p, &mut Quiet, None);
    assert_eq!(r.best.eval.cost, 0.0);
}

/// Every deterministic number of a run's history, as bits (shared with `ga_local`).
pub fn history_bits(e: &Engine) -> Vec<u64> {
    let mut v = Vec::new();
    for h in &e.state.history {
        for x in [
            h.best_cost,
            h.gen_best,
            h.mean,
            h.median,
            h.worst,
            h.diversity,
        ] {
            v.push(x.to_bits());
        }
        v.push(h.evaluations);
        v.push(h.cache_hits);
    }
    v
}

/// `config(gens)` with stall re-seeding after `stall` flat generations and a Nelder–Mead
/// polish of `polish` evaluations.
fn reseeded_and_polished(gens: u64, stall: u64, polish: u64) -> GaConfig {
    let mut cfg = config(gens);
    cfg.stall = Some(StallReseed {
        generations: stall,
        fraction: 0.3,
        sigma: 0.1,
        relative: None,
    });
    cfg.polish = Some(Polish::NelderMead {
        max_evaluations: polish,
        step: 0.05,
    });
    cfg
}

fn run_with_threads(threads: usize, f: Function, cfg: GaConfig, seed: u64) -> Engine {
    in_pool(threads, || {
        let p = TestProblem::new(f, 10);
        let mut e = Engine::new(cfg, p.genes().clone(), seed, &[]).unwrap();
        e.run(&p, &mut Quiet, None);
        e
    })
}

#[test]
fn identical_bits_at_1_2_and_8_threads() {
    let cfg = reseeded_and_polished(120, 10, 200);
    let a = run_with_threads(1, Function::Rastrigin, cfg.clone(), 11);
    for t in [2, 8] {
        let b = run_with_threads(t, Function::Rastrigin, cfg.clone(), 11);
        assert_eq!(history_bits(&a), history_bits(&b), "{t} threads");
        assert_eq!(a.state.best, b.state.best);
        assert_eq!(a.state.genomes, b.state.genomes);
    }
}

#[test]
fn resume_from_any_checkpoint_is_bit_identical() {
    let cfg = reseeded_and_polished(60, 6, 150);
    let p = TestProblem::new(Function::Ackley, 10);
    let mut full = Engine::new(cfg.clone(), p.genes().clone(), 5, &[]).unwrap();
    let rf = full.run(&p, &mut Quiet, None);
    for k in [0, 1, 17, 42, 58] {
        let mut e = Engine::new(cfg.clone(), p.genes().clone(), 5, &[]).unwrap();
        let mut snap = SnapAt::at(k);
        e.run(&p, &mut snap, None);
        let bytes = snap.1.expect("snapshot taken");
        let mut resumed = checkpoint::from_bytes(&bytes, "fp").unwrap();
        let rr = resumed.run(&p, &mut Quiet, None);
        assert_eq!(rf, rr, "resume at generation {k}");
        assert_eq!(
            history_bits(&full),
            history_bits(&resumed),
            "history after resume at {k}"
        );
    }
    // a cancelled run saved and resumed also ends where the uninterrupted one does
    let flag = std::sync::atomic::AtomicBool::new(true);
    let mut e = Engine::new(cfg.clone(), p.genes().clone(), 5, &[]).unwrap();
    e.run(&p, &mut Quiet, Some(&flag));
    let mut resumed = checkpoint::from_bytes(&checkpoint::to_bytes(&e, "fp"), "fp").unwrap();
    assert_eq!(resumed.run(&p, &mut Quiet, None), rf);
}

/// Checkpoints whose cache is in a cache log (as `tune` writes them) resume bit-identically
/// from any of them, with a log that ran on past the checkpoint, and the resumed run writes
/// the uninterrupted run's log byte for byte: with the default cache, with one small enough
/// to evict between saves (records of new insertions only), and with one smaller than a
/// save's insertions (reset records carrying the whole cache).
#[test]
fn resume_through_the_cache_log_is_bit_identical() {
    let p = TestProblem::new(Function::Rastrigin, 10);
    for capacity in [100_000, 300, 25] {
        let mut cfg = reseeded_and_polished(40, 6, 60);
        cfg.cache_capacity = capacity;
        let mut full = Engine::new(cfg.clone(), p.genes().clone(), 9, &[]).unwrap();
        let mut saver = LogSaver::new(3);
        let rf = full.run(&p, &mut saver, None);
        assert!(saver.checkpoints.len() >= 12, "{}", saver.checkpoints.len());
        for (gen, bytes) in saver.checkpoints.iter().step_by(4) {
            let (mut resumed, cache) = checkpoint::resume(bytes, Some(&saver.log), "fp").unwrap();
            assert_eq!(resumed.state.generation, *gen, "capacity {capacity}");
            let mut again = LogSaver::resumed(3, cache, saver.log.clone());
            let rr = resumed.run(&p, &mut again, None);
            assert_eq!(rf, rr, "capacity {capacity}, resume after generation {gen}");
            assert_eq!(history_bits(&full), history_bits(&resumed));
            assert!(
                again.log == saver.log,
                "capacity {capacity}: the log differs"
            );
            // and the cache itself, in its order
            assert!(full.snapshot().cache == resumed.snapshot().cache);
        }
    }
}

/// A cache log that is missing, cut short, altered or another run's is a clear error; bytes
/// past the checkpoint's mark (a save killed between its two writes) are not.
#[test]
fn bad_cache_logs_are_clear_errors() {
    let p = TestProblem::new(Function::Sphere, 10);
    let mut e = Engine::new(config(12), p.genes().clone(), 5, &[]).unwrap();
    let mut saver = LogSaver::new(4);
    e.run(&p, &mut saver, None);
    let (_, cp) = &saver.checkpoints[1];
    let (_, cache) = checkpoint::resume(cp, Some(&saver.log), "fp").unwrap();
    let mark = cache.len() as usize;
    assert!(mark < saver.log.len(), "a later save extended the log");
    assert_eq!(
        checkpoint::resume(cp, None, "fp").err(),
        Some(CheckpointError::LogMissing)
    );
    assert_eq!(
        checkpoint::from_bytes(cp, "fp").err(),
        Some(CheckpointError::LogMissing)
    );
    for cut in [0, 10, mark / 2, mark - 1] {
        assert_eq!(
            checkpoint::resume(cp, Some(&saver.log[..cut]), "fp").err(),
            Some(CheckpointError::LogTruncated {
                got: cut as u64,
                expected: mark as u64
            })
        );
    }
    // exactly the mark, or a torn record past it: fine
    assert!(checkpoint::resume(cp, Some(&saver.log[..mark]), "fp").is_ok());
    assert!(checkpoint::resume(cp, Some(&saver.log[..mark + 7]), "fp").is_ok());
    for at in [3, 20, mark - 2] {
        let mut bad = saver.log.clone();
        bad[at] ^= 0x10;
        assert!(
            matches!(
                checkpoint::resume(cp, Some(&bad), "fp"),
                Err(CheckpointError::LogCorrupt(_))
            ),
            "byte {at}"
        );
    }
    // another run's log
    let mut other = Engine::new(config(12), p.genes().clone(), 6, &[]).unwrap();
    let mut theirs = LogSaver::new(4);
    other.run(&p, &mut theirs, None);
    assert!(matches!(
        checkpoint::resume(cp, Some(&theirs.log), "fp"),
        Err(CheckpointError::LogCorrupt(_) | CheckpointError::LogTruncated { .. })
    ));
    // a checkpoint of format version 1 (cache inline, no log) still reads
    let mut v1 = checkpoint::to_bytes(&e, "fp");
    v1[12..16].copy_from_slice(&1u32.to_le_bytes());
    assert!(checkpoint::from_bytes(&v1, "fp").is_ok());
}

#[test]
fn bad_checkpoints_are_clear_errors() {
    let p = TestProblem::new(Function::Sphere, 10);
    let mut e = Engine::new(config(3), p.genes().clone(), 5, &[]).unwrap();
    e.run(&p, &mut Quiet, None);
    let good = checkpoint::to_bytes(&e, "fp");
    assert!(checkpoint::from_bytes(&good, "fp").is_ok());
    for cut in [0, 5, 30, good.len() / 2, good.len() - 1] {
        let r = checkpoint::from_bytes(&good[..cut], "fp");
        assert!(
            matches!(r, Err(CheckpointError::Truncated { .. })),
            "cut {cut}: {:?}",
            r.err()
        );
    }
    let mut bad = good.clone();
    let last = bad.len() - 3;
    bad[last] ^= 0xff;
    assert_eq!(
        checkpoint::from_bytes(&bad, "fp").err(),
        Some(CheckpointError::Checksum)
    );
    let mut v2 = good.clone();
    v2[12] = 99;
    assert!(matches!(
        checkpoint::from_bytes(&v2, "fp"),
        Err(CheckpointError::Version { found: 99, .. })
    ));
    assert_eq!(
        checkpoint::from_bytes(b"hello world, this is not it", "fp").err(),
        Some(CheckpointError::BadMagic)
    );
    assert_eq!(
        checkpoint::from_bytes(&good, "other").err(),
        Some(CheckpointError::ProblemMismatch)
    );
}

#[test]
fn ask_tell_drives_the_same_run() {
    let p = TestProblem::new(Function::Sphere, 10);
    let cfg = config(30);
    let mut a = Engine::new(cfg.clone(), p.genes().clone(), 9, &[]).unwrap();
    let ra = a.run(&p, &mut Quiet, None);
    let mut b = Engine::new(cfg, p.genes().clone(), 9, &[]).unwrap();
    loop {
        let asked = b.ask();
        let evals: Vec<Evaluation> = asked.iter().map(|g| p.evaluate(g)).collect();
        b.tell(&asked, evals);
        if b.check_termination().is_some() {
            break;
        }
        b.breed();
    }
    assert_eq!(b.best().unwrap(), &ra.best);
    assert_eq!(history_bits(&a), history_bits(&b));
}

#[test]
fn bad_gene_and_ga_settings_are_rejected() {
    let genes = GeneSet {
        genes: vec![Gene::real("kp", "kg", 5.0, 1.0, Scale::Linear)],
        ordered: vec![],
    };
    let e = Engine::new(config(3), genes, 0, &[])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("kp") && e.contains("lower bound 5 > upper bound 1"),
        "{e}"
    );
    let genes = GeneSet {
        genes: vec![Gene::real("ki", "N·s/m", 0.0, 1.0, Scale::Log)],
        ordered: vec![],
    };
    assert!(Engine::new(config(3), genes, 0, &[])
        .unwrap_err()
        .to_string()
        .contains("log scale"));
    let mut cfg = config(3);
    cfg.elitism = 40;
    let genes = TestProblem::new(Function::Sphere, 2).genes().clone();
    assert!(Engine::new(cfg, genes, 0, &[])
        .unwrap_err()
        .to_string()
        .contains("ga.elitism"));
}

fn mixed_genes() -> GeneSet {
    GeneSet {
        genes: vec![
            Gene::real("kp", "kg", 0.0, 30.0, Scale::Linear),
            Gene::real("ki", "N·s/m", 1.0, 5000.0, Scale::Log),
            Gene::integer("n", "-", -3, 7),
            Gene::frozen("kd", "kg·s", 0.0),
            Gene::real("b0", "-", -1.0, 1.0, Scale::Linear),
            Gene::real("b1", "-", -1.0, 1.0, Scale::Linear),
            Gene::real("b2", "-", -1.0, 1.0, Scale::Linear),
        ],
        ordered: vec![vec![4, 5, 6]],
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]
    /// Every genome the engine produces, through any operator combination and re-seeding,
    /// stays in bounds, keeps integers integral, frozen genes fixed, and groups ordered.
    #[test]
    fn operators_never_leave_bounds_and_groups_stay_ordered(seed in any::<u64>(), blx in any::<bool>(), gauss in any::<bool>()) {
        let genes = mixed_genes();
        let mut cfg = config(8);
        cfg.population = 16;
        cfg.crossover = if blx { Crossover::Blx { probability: 0.9, alpha: 0.5 } } else { Crossover::Sbx { probability: 0.9, eta: 2.0 } };
        cfg.mutation = if gauss { Mutation::Gaussian { sigma: 0.5, rate: Some(0.5) } } else { Mutation::Polynomial { eta: 1.0, rate: Some(0.5) } };
        cfg.stall = Some(StallReseed { generations: 1, fraction: 0.5, sigma: 0.5, relative: None });
        let mut e = Engine::new(cfg, genes.clone(), seed, &[]).unwrap();
        for _ in 0..8 {
            for g in &e.state.genomes {
                prop_assert!(genes.is_valid(g), "{:?}", g);
            }
            let asked = e.ask();
            // a random-ish cost keeps selection busy
            let evals = asked.iter().map(|g| Evaluation::feasible(g.iter().map(|x| (x * 7.1).sin()).sum())).collect();
            e.tell(&asked, evals);
            e.breed();
        }
    }

    /// decode(encode(x)) == x: exact for integer and frozen genes, and for real genes within
    /// 4 ulps (the unit map is a float affine/log transform).
    #[test]
    fn unit_map_round_trips(u in 0.0..=1.0f64, k in -3i64..=7) {
        for g in mixed_genes().genes {
            let x = match g.kind { GeneKind::Integer { .. } => k as f64, _ => g.from_unit(u) };
            let y = g.from_unit(g.to_unit(x));
            match g.kind {
                GeneKind::Real { .. } => prop_assert!((x - y).abs() <= 4.0 * f64::EPSILON * x.abs().max(1e-300), "{} {x} {y}", g.name),
                _ => prop_assert_eq!(x, y),
            }
        }
    }
}

/// Sets the cancel flag at its n-th evaluation (counted across the whole run).
struct CancelAt<'a> {
    inner: TestProblem,
    calls: std::sync::atomic::AtomicU64,
    at: u64,
    cancel: &'a std::sync::atomic::AtomicBool,
}

impl Problem for CancelAt<'_> {
    fn genes(&self) -> &GeneSet {
        self.inner.genes()
    }
    fn evaluate(&self, x: &[f64]) -> Evaluation {
        use std::sync::atomic::Ordering;
        if self.calls.fetch_add(1, Ordering::SeqCst) + 1 == self.at {
            self.cancel.store(true, Ordering::SeqCst);
        }
        self.inner.evaluate(x)
    }
}

/// Regression (hardening issue, item 10): a signal during the final polish was ignored. Now
/// the polish stops, the run reports `Cancelled`, and a resume from the checkpoint redoes the
/// polish and ends exactly where an uninterrupted run ends.
#[test]
fn cancel_during_the_polish_is_honoured_and_resumes_exactly() {
    use std::sync::atomic::{AtomicBool, AtomicU64};
    let mut cfg = config(20);
    cfg.polish = Some(Polish::NelderMead {
        max_evaluations: 300,
        step: 0.05,
    });
    let p = TestProblem::new(Function::Rosenbrock, 4);
    let mut e = Engine::new(cfg.clone(), p.genes().clone(), 5, &[]).unwrap();
    let full = e.run(&p, &mut Quiet, None);
    let mut plain = Engine::new(config(20), p.genes().clone(), 5, &[]).unwrap();
    let before_polish = plain.run(&p, &mut Quiet, None).evaluations;
    assert!(
        full.evaluations > before_polish + 150,
        "the polish ran long enough to be cut: {} after {before_polish}",
        full.evaluations
    );
    for at in [before_polish + 1, before_polish + 150] {
        let cancel = AtomicBool::new(false);
        let q = CancelAt {
            inner: TestProblem::new(Function::Rosenbrock, 4),
            calls: AtomicU64::new(0),
            at,
            cancel: &cancel,
        };
        // one thread, so that the call count is the polish's own order
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let mut e = Engine::new(cfg.clone(), p.genes().clone(), 5, &[]).unwrap();
        let r = pool.install(|| e.run(&q, &mut Quiet, Some(&cancel)));
        assert_eq!(r.reason, TerminationReason::Cancelled, "cancel at {at}");
        let bytes = checkpoint::to_bytes(&e, "fp");
        let mut resumed = checkpoint::from_bytes(&bytes, "fp").unwrap();
        let r2 = resumed.run(&p, &mut Quiet, None);
        assert_eq!(r2.reason, full.reason);
        assert_eq!(r2.evaluations, full.evaluations, "cancel at {at}");
        assert_eq!(r2.cache_hits, full.cache_hits);
        let bits = |g: &[f64]| g.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&r2.best.genes), bits(&full.best.genes));
        assert_eq!(r2.best.eval.cost.to_bits(), full.best.eval.cost.to_bits());
    }
}

/// CMA-ES in its earlier form: IPOP restarts, passive (no negative weights), reflected bounds.
fn ipop_passive_reflected() -> Algorithm {
    Algorithm::Cmaes(cmaes::CmaesConfig {
        restarts: cmaes::RestartPolicy::Ipop,
        active: false,
        bounds: cmaes::BoundHandling::Reflect,
        ..Default::default()
    })
}

fn algo_config(a: Algorithm, population: usize, evals: u64) -> GaConfig {
    GaConfig {
        population,
        algorithm: a,
        termination: budget(evals),
        ..Default::default()
    }
}

/// CMA-ES (the default BIPOP, active, projected form, and the IPOP, passive, reflected one)
/// and SHADE reach known optima, rotated functions included, in 10-D with
/// 20 000 evaluations, on 5 seeds. Bounds are the measured worst cases of
/// `cargo run --release --features dev --example algo_explore` (CMA-ES, both forms: ≤ 6.6e-22 on sphere, Rosenbrock and
/// both rotated functions; SHADE: ≤ 1.6e-30 sphere, 3.8e-18 rotated ellipsoid, 3.7e-15
/// Rosenbrock, 3.6e-13 Rastrigin) with several orders of magnitude of margin. The GA, for
/// contrast, stalls at 8.6e3 on the rotated ellipsoid: coordinate-wise operators cannot
/// follow a rotated valley.
#[test]
fn cmaes_and_shade_reach_known_optima_including_rotated_functions() {
    let old_form = ipop_passive_reflected();
    let (cma, shade) = (
        Algorithm::Cmaes(Default::default()),
        Algorithm::Shade(Default::default()),
    );
    let cases: [(Algorithm, usize, Function, f64); 11] = [
        (cma, 10, Function::Sphere, 1e-15),
        (cma, 10, Function::Rosenbrock, 1e-12),
        (cma, 10, Function::RotatedEllipsoid, 1e-12),
        (cma, 10, Function::RotatedRosenbrock, 1e-12),
        // projected onto the box, the optimum on the bound is hit exactly
        (cma, 10, Function::BoundOptimum, f64::MIN_POSITIVE),
        (old_form, 10, Function::RotatedEllipsoid, 1e-12),
        (old_form, 10, Function::BoundOptimum, 1e-6),
        (shade, 40, Function::Sphere, 1e-20),
        (shade, 40, Function::RotatedEllipsoid, 1e-10),
        (shade, 40, Function::Rosenbrock, 1e-8),
        (shade, 40, Function::Rastrigin, 1e-8),
    ];
    for (a, pop, f, bound) in cases {
        for seed in 0..5 {
            let p = TestProblem::new(f, 10);
            let mut e =
                Engine::new(algo_config(a, pop, 20_000), p.genes().clone(), seed, &[]).unwrap();
            let r = e.run(&p, &mut Quiet, None);
            let gap = r.best.eval.cost - p.optimum();
            assert!(
                r.best.eval.is_feasible() && gap >= -1e-12 && gap < bound,
                "{} on {f:?}, seed {seed}: gap {gap:e} >= {bound:e}",
                a.name()
            );
            assert!(r.evaluations <= 20_000 + 2 * pop as u64 * 16);
        }
    }
    // the GA's weakness that motivates them (measured 8.6e3 worst, 10 seeds)
    let p = TestProblem::new(Function::RotatedEllipsoid, 10);
    let mut e = Engine::new(
        algo_config(Algorithm::Ga, 40, 20_000),
        p.genes().clone(),
        0,
        &[],
    )
    .unwrap();
    assert!(e.run(&p, &mut Quiet, None).best.eval.cost > 1.0);
}

/// Every algorithm gives the same bits at 1, 2 and 8 threads, and a run saved at any
/// generation (with its algorithm state) and resumed ends exactly where an uninterrupted
/// run does, CMA-ES restarts included: BIPOP (the default, resumed inside one of its
/// small-population runs as well) and IPOP with the passive, reflected form.
#[test]
fn every_algorithm_is_thread_independent_and_resumes_bit_identical() {
    let ipop = ipop_passive_reflected();
    let (cma, shade) = (
        Algorithm::Cmaes(Default::default()),
        Algorithm::Shade(Default::default()),
    );
    for (a, pop, f, budget) in [
        (cma, 6, Function::Rastrigin, 15_000),
        (ipop, 6, Function::Rastrigin, 6_000),
        (shade, 20, Function::Ackley, 6_000),
    ] {
        let cfg = algo_config(a, pop, budget);
        let runs: Vec<Engine> = [1, 2, 8]
            .iter()
            .map(|&t| run_with_threads(t, f, cfg.clone(), 3))
            .collect();
        for r in &runs[1..] {
            assert_eq!(history_bits(&runs[0]), history_bits(r), "{}", a.name());
            assert_eq!(runs[0].best(), r.best());
        }
        let full = &runs[0];
        if let (Algorithm::Cmaes(_), AlgoState::Cmaes(s)) = (a, &full.state.algo) {
            assert!(s.restarts >= 1, "{a:?}: no restart on Rastrigin");
        }
        let last = full.state.generation;
        let p = TestProblem::new(f, 10);
        let mut at = vec![0, 1, last / 3, last - 2];
        if a == Algorithm::Cmaes(Default::default()) {
            // the middle generation of BIPOP's small-population runs
            let mut small = SmallRuns(Vec::new());
            let mut e = Engine::new(cfg.clone(), p.genes().clone(), 3, &[]).unwrap();
            e.run(&p, &mut small, None);
            assert!(small.0.len() >= 2, "BIPOP ran a small-population restart");
            at.push(small.0[small.0.len() / 2]);
        }
        for k in at {
            let mut e = Engine::new(cfg.clone(), p.genes().clone(), 3, &[]).unwrap();
            let mut snap = SnapAt::at(k);
            e.run(&p, &mut snap, None);
            let bytes = snap.1.expect("snapshot taken");
            let mut resumed = checkpoint::from_bytes(&bytes, "fp").unwrap();
            resumed.run(&p, &mut Quiet, None);
            assert_eq!(
                history_bits(full),
                history_bits(&resumed),
                "{} resumed at {k}",
                a.name()
            );
            assert_eq!(full.best(), resumed.best(), "{} resumed at {k}", a.name());
        }
    }
}

/// Observer that records the generations spent in BIPOP's small-population restarts.
struct SmallRuns(Vec<u64>);
impl Observer for SmallRuns {
    fn on_generation(&mut self, s: &GenerationStats, e: &Engine, _: &Timing) -> Control {
        if let AlgoState::Cmaes(st) = &e.state.algo {
            if st.restarts > 0 && st.book.small {
                self.0.push(s.generation);
            }
        }
        Control::Continue
    }
}

/// Regression: with only an evaluation budget, SHADE converged exactly onto a bound optimum
/// served every later generation from the cache and never reached the budget (the run
/// looped forever). It now stops as stalled after 50 generations without a new evaluation.
#[test]
fn a_run_that_only_revisits_cached_genomes_ends() {
    let p = TestProblem::new(Function::BoundOptimum, 10);
    let cfg = GaConfig {
        algorithm: Algorithm::Shade(Default::default()),
        termination: Termination {
            max_evaluations: Some(1_000_000),
            ..Default::default()
        },
        ..Default::default()
    };
    let mut e = Engine::new(cfg, p.genes().clone(), 0, &[]).unwrap();
    let r = e.run(&p, &mut Quiet, None);
    assert_eq!(r.reason, TerminationReason::Stalled);
    assert!(r.evaluations < 1_000_000);
}

/// The polish is a budgeted part of the run: with an evaluation budget its share is reserved,
/// so a run ended by `max_evaluations` still polishes (before, it got no polish at all, and
/// the GA solved 4 % of BBOB in 5-D instead of the polish's share).
#[test]
fn the_polish_budget_is_reserved_out_of_max_evaluations() {
    let p = TestProblem::new(Function::Sphere, 5);
    let cfg = GaConfig {
        polish: Some(Polish::NelderMead {
            max_evaluations: 500,
            step: 0.05,
        }),
        termination: Termination {
            max_evaluations: Some(2_000),
            ..Default::default()
        },
        ..Default::default()
    };
    let mut e = Engine::new(cfg, p.genes().clone(), 1, &[]).unwrap();
    let mut ev = Events::default();
    let r = e.run(&p, &mut ev, None);
    assert_eq!(r.reason, TerminationReason::MaxEvaluations);
    let budget = ev.0.iter().find_map(|e| match e {
        Event::PolishStarted { evaluations } => Some(*evaluations),
        _ => None,
    });
    let budget = budget.expect("the polish ran");
    assert!(budget >= 450, "polish budget {budget}");
    assert!(r.evaluations <= 2_000, "{}", r.evaluations);
}
