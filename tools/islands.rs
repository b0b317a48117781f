//! The island model against one population on multimodal sample functions: the median and
//! worst best cost over seeds 0–9 at a fixed budget (docs/clusters.md).
//!
//!     cargo run --release --features dev --example islands

use mrtune::ga::islands::{Islands, Topology};
use mrtune::ga::samples::{Function, TestProblem};
use mrtune::ga::*;

fn config(islands: Option<Islands>) -> GaConfig {
    GaConfig {
        population: 100,
        elitism: 2,
        mutation: Mutation::SelfAdaptive {
            sigma0: 0.1,
            rate: Some(0.1),
        },
        termination: Termination {
            max_evaluations: Some(20_000),
            ..Default::default()
        },
        islands,
        ..Default::default()
    }
}

fn main() {
    let ring = |count, every, migrants| {
        Some(Islands {
            count,
            migration_every: every,
            migrants,
            topology: Topology::Ring,
        })
    };
    let variants = [
        ("one population of 100", None),
        ("4 islands of 25, 2 migrants every 10", ring(4, 10, 2)),
        ("10 islands of 10, 1 migrant every 10", ring(10, 10, 1)),
        ("4 islands of 25, isolated", ring(4, 0, 0)),
    ];
    for (f, dim) in [
        (Function::Rastrigin, 10),
        (Function::Ackley, 10),
        (Function::Rosenbrock, 10),
    ] {
        println!("{f:?} {dim}-D, 20 000 evaluations, seeds 0-9:");
        for (name, isl) in &variants {
            let mut best: Vec<f64> = (0..10)
                .map(|seed| {
                    let p = TestProblem::new(f, dim);
                    let mut e = Engine::new(config(*isl), p.genes().clone(), seed, &[]).unwrap();
                    e.run(&p, &mut Quiet, None).best.eval.cost - p.optimum()
                })
                .collect();
            best.sort_by(f64::total_cmp);
            println!(
                "  {name:40} median {:.3e}  worst {:.3e}  best {:.3e}",
                0.5 * (best[4] + best[5]),
                best[9],
                best[0]
            );
        }
    }
}
