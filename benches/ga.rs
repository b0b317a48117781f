//! GA engine benchmarks (issue 3):
//! - `generation_overhead`: one generation (ask, tell, breed) for population 256 and 16 genes
//!   with a trivial cost; compare with 256 × one simulator scenario (benches/sim.rs).
//! - `parallel_1ms`: evaluating 64 genomes whose cost takes 1 ms of real work, on 1 thread vs 2.
//!
//! Run: `cargo bench --bench ga`

use mrtune::ga::*;

fn main() {
    divan::main();
}

fn genes(n: usize) -> GeneSet {
    GeneSet {
        genes: (0..n)
            .map(|i| Gene::real(&format!("x{i}"), "-", -1.0, 1.0, Scale::Linear))
            .collect(),
        ordered: vec![],
    }
}

struct Trivial(GeneSet);
impl Problem for Trivial {
    fn genes(&self) -> &GeneSet {
        &self.0
    }
    fn evaluate(&self, x: &[f64]) -> Evaluation {
        Evaluation::feasible(x.iter().map(|v| v * v).sum())
    }
}

/// ~1 ms of deterministic arithmetic.
struct Busy(GeneSet, u64);
impl Problem for Busy {
    fn genes(&self) -> &GeneSet {
        &self.0
    }
    fn evaluate(&self, x: &[f64]) -> Evaluation {
        let mut s = x[0];
        for k in 0..self.1 {
            s = libm::sin(s * 1.000_000_1 + k as f64 * 1e-12);
        }
        Evaluation::feasible(divan::black_box(s))
    }
}

#[divan::bench(sample_count = 50)]
fn generation_overhead(bencher: divan::Bencher) {
    let p = Trivial(genes(16));
    let cfg = GaConfig {
        population: 256,
        termination: Termination {
            max_generations: Some(1_000_000),
            ..Default::default()
        },
        ..Default::default()
    };
    let mut e = Engine::new(cfg, p.0.clone(), 1, &[]).unwrap();
    bencher.bench_local(|| {
        let asked = e.ask();
        let evals: Vec<Evaluation> = asked.iter().map(|g| p.evaluate(g)).collect();
        e.tell(&asked, evals);
        e.breed();
    });
}

#[divan::bench(args = [1, 2], sample_count = 10)]
fn parallel_1ms(bencher: divan::Bencher, threads: usize) {
    // calibrated so one evaluation is about 1 ms here
    let p = Busy(genes(4), 100_000);
    let pop: Vec<Vec<f64>> = (0..64).map(|i| vec![i as f64 / 64.0; 4]).collect();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    bencher.bench_local(|| pool.install(|| p.evaluate_batch(divan::black_box(&pop))));
}
