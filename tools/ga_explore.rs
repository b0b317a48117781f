//! Explores default-GA performance on the test functions (used to choose honest test targets).
use mrtune::ga::samples::{Function, TestProblem};
use mrtune::ga::*;
fn main() {
    let gens: u64 = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(500);
    let pop: usize = std::env::args()
        .nth(2)
        .map(|s| s.parse().unwrap())
        .unwrap_or(40);
    for f in [
        Function::Sphere,
        Function::Rosenbrock,
        Function::Rastrigin,
        Function::Ackley,
        Function::BoundOptimum,
        Function::Constrained,
    ] {
        let p = TestProblem::new(f, 10);
        let mut costs = vec![];
        let mut evals = vec![];
        for seed in 0..10 {
            let cfg = GaConfig {
                population: pop,
                termination: Termination {
                    max_generations: Some(gens),
                    ..Default::default()
                },
                ..Default::default()
            };
            let mut e = Engine::new(cfg, p.genes().clone(), seed, &[]).unwrap();
            let r = e.run(&p, &mut Quiet, None);
            costs.push(r.best.eval.cost - p.optimum());
            evals.push(r.evaluations);
        }
        costs.sort_by(f64::total_cmp);
        println!(
            "{f:?}: worst {:.3e} median {:.3e} best {:.3e} evals {:?}",
            costs[9], costs[5], costs[0], evals[0]
        );
    }
}
