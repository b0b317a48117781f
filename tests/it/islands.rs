//! The island model: one island is the single-population GA, isolated islands are independent
//! GAs, migration follows its schedule, and results do not depend on threads or on where a run
//! was checkpointed.

use mrtune::ga::checkpoint;
use mrtune::ga::islands::{Islands, Topology};
use mrtune::ga::samples::{Function, TestProblem};
use mrtune::ga::*;

use super::observers::in_pool;

fn config(population: usize, generations: u64, islands: Option<Islands>) -> GaConfig {
    GaConfig {
        population,
        elitism: 2,
        mutation: Mutation::SelfAdaptive {
            sigma0: 0.1,
            rate: Some(0.2),
        },
        stall: Some(StallReseed {
            generations: 8,
            fraction: 0.3,
            sigma: 0.05,
            relative: Some(1e-3),
        }),
        termination: Termination {
            max_generations: Some(generations),
            ..Default::default()
        },
        islands,
        ..Default::default()
    }
}

fn ring(count: usize, every: u64, migrants: usize) -> Islands {
    Islands {
        count,
        migration_every: every,
        migrants,
        topology: Topology::Ring,
    }
}

fn run(cfg: &GaConfig, f: Function, dim: usize, seed: u64, obs: &mut dyn Observer) -> Engine {
    let p = TestProblem::new(f, dim);
    let mut e = Engine::new(cfg.clone(), p.genes().clone(), seed, &[]).unwrap();
    e.run(&p, obs, None);
    e
}

/// Every genome of every generation, as bits.
#[derive(Default)]
struct Genomes(Vec<Vec<Vec<u64>>>);
impl Observer for Genomes {
    fn on_generation(&mut self, _: &GenerationStats, e: &Engine, _: &Timing) -> Control {
        self.0.push(
            e.state
                .genomes
                .iter()
                .map(|g| g.iter().map(|x| x.to_bits()).collect())
                .collect(),
        );
        Control::Continue
    }
}

#[test]
fn one_island_is_the_single_population_ga_bit_for_bit() {
    for f in [Function::Rastrigin, Function::Rosenbrock] {
        let (mut a, mut b) = (Genomes::default(), Genomes::default());
        let plain = run(&config(30, 60, None), f, 6, 3, &mut a);
        let one = run(&config(30, 60, Some(ring(1, 5, 2))), f, 6, 3, &mut b);
        assert_eq!(a.0, b.0, "{f:?}");
        assert_eq!(plain.best(), one.best());
        assert_eq!(one.state.best_island, Some(0));
        assert_eq!(plain.state.best_island, None);
    }
}

/// Without migration, island 0 of four is a GA of a quarter of the population: same seed,
/// same first members (uniform draws come member by member), same streams. So the islands
/// breed apart.
#[test]
fn isolated_islands_are_independent_gas() {
    let mut cfg = config(40, 50, Some(ring(4, 0, 2)));
    cfg.stall = None;
    cfg.init = Init::Uniform;
    let mut four = Genomes::default();
    run(&cfg, Function::Rastrigin, 5, 11, &mut four);
    let mut alone_cfg = config(10, 50, None);
    alone_cfg.stall = None;
    alone_cfg.init = Init::Uniform;
    let mut alone = Genomes::default();
    run(&alone_cfg, Function::Rastrigin, 5, 11, &mut alone);
    assert_eq!(four.0.len(), alone.0.len());
    for (g, (a, b)) in four.0.iter().zip(&alone.0).enumerate() {
        assert_eq!(&a[..10], &b[..], "generation {g}");
    }
    // and the other islands are not copies of island 0
    assert_ne!(four.0[20][0..10], four.0[20][10..20]);
}

/// Checks, each generation, that migrants arrive exactly when due: after a migration, island
/// i + 1 holds a copy of what was island i's best member (when it beat the elites there), and
/// between migrations no member of another island ever appears.
struct Migration {
    isl: Islands,
    previous: Option<Vec<Vec<f64>>>,
    previous_best: Vec<Vec<f64>>,
    arrived: u32,
    leaked: u32,
}
impl Observer for Migration {
    fn on_generation(&mut self, s: &GenerationStats, e: &Engine, _: &Timing) -> Control {
        let bounds = self.isl.bounds(e.state.genomes.len());
        if let Some(prev) = &self.previous {
            let migrated = s.generation.is_multiple_of(self.isl.migration_every);
            for (i, best) in self.previous_best.iter().enumerate() {
                let (lo, hi) = bounds[(i + 1) % bounds.len()];
                let here = e.state.genomes[lo..hi].contains(best);
                let before = prev[lo..hi].contains(best);
                if migrated && here {
                    self.arrived += 1;
                }
                if !migrated && here && !before {
                    self.leaked += 1;
                }
            }
        }
        self.previous_best = bounds
            .iter()
            .map(|&(lo, hi)| {
                let mut b = lo;
                for k in lo..hi {
                    if better(&e.config.constraints, &e.state.evals[k], &e.state.evals[b]) {
                        b = k;
                    }
                }
                e.state.genomes[b].clone()
            })
            .collect();
        self.previous = Some(e.state.genomes.clone());
        Control::Continue
    }
}

#[test]
fn migrants_arrive_on_schedule_and_nowhere_else() {
    let isl = ring(4, 5, 1);
    let cfg = config(48, 60, Some(isl));
    let mut m = Migration {
        isl,
        previous: None,
        previous_best: Vec::new(),
        arrived: 0,
        leaked: 0,
    };
    let e = run(&cfg, Function::Rastrigin, 8, 5, &mut m);
    // 11 migrations (before generations 5, 10, ..., 55): the island holding the best sends a
    // member better than any of the next island's, which keeps it as an elite
    assert!(m.arrived >= 11, "immigrants kept: {}", m.arrived);
    assert_eq!(
        m.leaked, 0,
        "members crossed between islands without a migration"
    );
    assert!(e.state.best_island.is_some_and(|k| k < 4));
}

/// The island that found the best, checked against the population of the generation that
/// found it.
struct BestIsland(Vec<(u64, usize, Option<u32>)>);
impl Observer for BestIsland {
    fn on_generation(&mut self, s: &GenerationStats, e: &Engine, _: &Timing) -> Control {
        if e.state.best_generation == s.generation {
            let b = e.best().unwrap();
            let i = e
                .state
                .genomes
                .iter()
                .position(|g| g == &b.genes)
                .expect("the new best is in its generation");
            self.0.push((s.generation, i, e.state.best_island));
        }
        Control::Continue
    }
}

#[test]
fn the_best_island_is_the_one_that_evaluated_the_best() {
    let isl = ring(3, 4, 2);
    let cfg = config(31, 40, Some(isl));
    let mut o = BestIsland(Vec::new());
    run(&cfg, Function::Ackley, 6, 9, &mut o);
    assert!(o.0.len() > 3);
    for &(g, i, k) in &o.0 {
        assert_eq!(k, Some(isl.island_of(31, i) as u32), "generation {g}");
    }
}

#[test]
fn islands_are_thread_independent_and_resume_bit_identical_at_any_generation() {
    let isl = ring(4, 3, 2);
    let cfg = config(37, 30, Some(isl));
    let go = |threads: usize, snap_at: Option<u64>| {
        in_pool(threads, || {
            let mut s = Snap(snap_at, None, Genomes::default());
            let e = run(&cfg, Function::Rastrigin, 6, 21, &mut s);
            (e, s)
        })
    };
    let (full, fs) = go(1, None);
    for t in [2, 8] {
        let (other, os) = go(t, None);
        assert_eq!(fs.2 .0, os.2 .0, "{t} threads");
        assert_eq!(full.best(), other.best());
        assert_eq!(full.state.best_island, other.state.best_island);
    }
    let p = TestProblem::new(Function::Rastrigin, 6);
    // before, at and just after migrations (generations 2, 5, 8, ... are the last before one)
    for k in [0, 1, 2, 3, 5, 14, 28] {
        let (_, s) = go(1, Some(k));
        let mut resumed = checkpoint::from_bytes(&s.1.expect("snapshot"), "fp").unwrap();
        let mut rest = Genomes::default();
        resumed.run(&p, &mut rest, None);
        assert_eq!(
            &fs.2 .0[k as usize + 1..],
            &rest.0[..],
            "resumed after generation {k}"
        );
        assert_eq!(full.best(), resumed.best(), "resumed at {k}");
        assert_eq!(full.state.best_island, resumed.state.best_island);
    }
}

struct Snap(Option<u64>, Option<Vec<u8>>, Genomes);
impl Observer for Snap {
    fn on_generation(&mut self, s: &GenerationStats, e: &Engine, t: &Timing) -> Control {
        self.2.on_generation(s, e, t);
        if Some(s.generation) == self.0 {
            self.1 = Some(checkpoint::to_bytes(e, "fp"));
        }
        Control::Continue
    }
}

#[test]
fn bad_island_settings_name_their_key() {
    let genes = TestProblem::new(Function::Sphere, 3).genes().clone();
    let bad = |cfg: GaConfig| match Engine::new(cfg, genes.clone(), 1, &[]) {
        Err(e) => e.to_string(),
        Ok(_) => panic!("accepted"),
    };
    let e = bad(config(20, 5, Some(ring(0, 5, 1))));
    assert!(e.contains("ga.islands.count"), "{e}");
    // 7 islands of 20 leave 2 members each, not more than elitism 2
    let e = bad(config(20, 5, Some(ring(7, 5, 1))));
    assert!(
        e.contains("ga.islands.count") && e.contains("elitism"),
        "{e}"
    );
    let e = bad(config(20, 5, Some(ring(4, 5, 5))));
    assert!(e.contains("ga.islands.migrants"), "{e}");
    let e = bad(config(20, 5, Some(ring(4, 5, 0))));
    assert!(e.contains("ga.islands.migrants"), "{e}");
    let mut c = config(20, 5, Some(ring(2, 5, 1)));
    c.algorithm = Algorithm::Cmaes(Default::default());
    let e = bad(c);
    assert!(e.contains("ga.islands") && e.contains("cmaes"), "{e}");
    // isolated islands need no migrants
    assert!(Engine::new(config(20, 5, Some(ring(4, 0, 0))), genes, 1, &[]).is_ok());
}

/// `[ga.islands]` in a run config: the CLI names the best's island in the progress line,
/// `best.json` and `summary.md`, and the results verify.
#[test]
fn a_tune_run_with_islands_names_the_island_of_the_best() {
    use super::cli::{run, stderr};
    let tmp = tempfile::tempdir().unwrap();
    let cfg = super::tune::quick(tmp.path(), "isl.toml", |t| {
        t.replace("plots = true", "plots = false")
            + "\n[ga.islands]\ncount = 2\nmigration_every = 3\nmigrants = 1\n"
    });
    let out = tmp.path().join("r");
    let o = super::common::tune(&cfg, &out);
    super::common::assert_ok(&o);
    assert!(stderr(&o).contains(" (island "), "{}", stderr(&o));
    let best: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("best.json")).unwrap()).unwrap();
    let k = best["best_island"].as_u64().expect("best_island");
    assert!(k < 2);
    let summary = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(
        summary.contains(&format!("the best was found by island {k}")),
        "{summary}"
    );
    let o = run(&["verify", out.join("best.json").to_str().unwrap()]);
    super::common::assert_ok(&o);
    // a bad island setting names its key and writes nothing
    let bad = super::tune::quick(tmp.path(), "bad.toml", |t| {
        t + "\n[ga.islands]\ncount = 9\n"
    });
    let out = tmp.path().join("bad");
    let o = super::common::tune(&bad, &out);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("ga.islands.count"), "{}", stderr(&o));
    assert!(!out.exists());
}
