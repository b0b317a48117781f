//! Population throughput probe: `cargo run --release --features dev --example prof_population [REPS]`.
//! Fastest of REPS runs of 64 `pid` candidates × 2 thesis scenarios, batched and scalar, on 1
//! and 2 threads.
use mrtune::config::{ControllerConfig, PidConfig, RigConfig};
use mrtune::objective::{Evaluator, ObjectiveConfig};
use rand::{Rng, SeedableRng};
use rayon::prelude::*;
use std::time::Instant;

fn main() {
    let reps: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(5);
    let objective =
        ObjectiveConfig::from_toml(include_str!("../objectives/thesis_rms_peak.toml")).unwrap();
    let ev = Evaluator::new(&RigConfig::default(), &objective).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(13);
    let ft = RigConfig::default().force_tracking;
    let pop: Vec<_> = (0..64)
        .map(|_| {
            (
                ControllerConfig::Pid(PidConfig {
                    kp: rng.gen_range(0.0..100.0),
                    ki: 10.0 * libm::pow(2000.0, rng.gen::<f64>()),
                    kd: rng.gen_range(0.0..0.2),
                    ..Default::default()
                }),
                ft,
            )
        })
        .collect();
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let best = |f: &dyn Fn()| {
            (0..reps)
                .map(|_| {
                    let t = Instant::now();
                    f();
                    t.elapsed().as_secs_f64() * 1e3 / 128.0
                })
                .fold(f64::INFINITY, f64::min)
        };
        let b = best(&|| {
            pool.install(|| ev.score_batch(&pop));
        });
        let s = best(&|| {
            pool.install(|| {
                pop.par_iter()
                    .map(|(c, ft)| ev.score(c, ft))
                    .collect::<Vec<_>>()
            });
        });
        println!("{threads} thread(s): batched {b:.3} ms, scalar {s:.3} ms per candidate-scenario");
    }
}
