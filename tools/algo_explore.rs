//! Measures each algorithm on the sample functions over seeds: the worst gap to the optimum
//! (the numbers behind the stated bounds of the engine tests).
//! `cargo run --release --features dev --example algo_explore`
use mrtune::ga::samples::{Function, TestProblem};
use mrtune::ga::*;

fn main() {
    let algos = [
        ("ga", Algorithm::Ga),
        ("ga-local", Algorithm::Ga),
        ("cmaes", Algorithm::Cmaes(Default::default())),
        (
            "cmaes-before",
            Algorithm::Cmaes(cmaes::CmaesConfig {
                restarts: cmaes::RestartPolicy::Ipop,
                active: false,
                bounds: cmaes::BoundHandling::Reflect,
                ..Default::default()
            }),
        ),
        ("shade", Algorithm::Shade(Default::default())),
    ];
    for f in [
        Function::Sphere,
        Function::Rosenbrock,
        Function::RotatedEllipsoid,
        Function::RotatedRosenbrock,
        Function::Rastrigin,
        Function::BoundOptimum,
        Function::Constrained,
    ] {
        for (name, a) in algos {
            let mut worst: f64 = 0.0;
            let mut evals = 0;
            for seed in 0..5 {
                let p = TestProblem::new(f, 10);
                let cfg = GaConfig {
                    population: if name.starts_with("cmaes") { 10 } else { 40 },
                    algorithm: a,
                    termination: Termination {
                        max_evaluations: Some(
                            std::env::var("EVALS").map_or(20_000, |v| v.parse().unwrap()),
                        ),
                        max_generations: Some(5_000),
                        ..Default::default()
                    },
                    ..Default::default()
                };
                let cfg = if name == "ga-local" {
                    improved_ga(cfg)
                } else {
                    cfg
                };
                let mut e = Engine::new(cfg, p.genes().clone(), seed, &[]).unwrap();
                let r = e.run(&p, &mut Quiet, None);
                worst = worst.max(r.best.eval.cost - p.optimum() + r.best.eval.violation * 1e6);
                evals = evals.max(r.evaluations);
            }
            println!("{f:?} {name}: worst gap {worst:.3e} (max {evals} evaluations)");
        }
    }
}

/// The improved GA of `examples/bbob/run.py` (`ga-local`): self-adaptive mutation, stall
/// judged by relative improvement, and 80 % of the budget to the restarted local CMA-ES phase.
pub fn improved_ga(cfg: GaConfig) -> GaConfig {
    GaConfig {
        mutation: if std::env::var("POLY").is_ok() {
            cfg.mutation
        } else {
            Mutation::SelfAdaptive {
                sigma0: 0.1,
                rate: std::env::var("RATE").ok().map(|r| r.parse().unwrap()),
            }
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
        ..cfg
    }
}
