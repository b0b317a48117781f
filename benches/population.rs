//! Population throughput (issue 13): 64 candidates × the two thesis scenarios (5 and 10 Hz,
//! 3 s each) scored on one thread, in lane batches against the scalar loop, for `pid` and
//! `fuzzy-pid`; and the batched population on two threads. The `-sensors` rows read through
//! a copy of objectives/thesis_car.toml's acceleration, velocity and force sensors, and
//! `fuzzy-pid-order-sensors` runs the fuzzy PID on engine-order inputs through them.
//!
//! Run: `cargo bench --bench population`. Divan prints the time per population (128
//! candidate-scenarios) and, under `item/s`, candidate-scenarios per second: the mean time per
//! candidate-scenario is the population's time / 128.

#![allow(clippy::field_reassign_with_default)]

use mrtune::config::{ControllerConfig, FuzzyPidConfig, PidConfig, RigConfig};
use mrtune::objective::{Evaluator, ObjectiveConfig};
use rand::{Rng, SeedableRng};

type Candidate = (ControllerConfig, mrtune::config::ForceTrackingConfig);

const POPULATION: usize = 64;

fn main() {
    divan::main();
}

/// The thesis objective; for a kind ending in `-sensors`, read through a copy of the
/// acceleration, velocity and force sensors of objectives/thesis_car.toml (noisy, biased,
/// quantised; the rule lookup then meets inputs that jitter across its breakpoints).
fn evaluator(kind: &str) -> Evaluator {
    let mut text = include_str!("../objectives/thesis_rms_peak.toml").to_string();
    if kind.ends_with("-sensors") {
        text += r#"
[sensors]
seed = 2
acceleration = { noise_rms = 0.05, bandwidth_hz = 500.0, bias = 0.02, quantum = 0.01 }
velocity = { noise_rms = 1.0e-4, bandwidth_hz = 200.0, bias = 2.0e-5 }
force = { noise_rms = 0.5, bandwidth_hz = 1000.0, bias = 0.5 }
"#;
    }
    let objective = ObjectiveConfig::from_toml(&text).unwrap();
    Evaluator::new(&RigConfig::default(), &objective).unwrap()
}

/// 64 candidates drawn in the tuning configs' bounds (configs/pid.toml, configs/fuzzy_pid.toml).
fn population(kind: &str) -> Vec<Candidate> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(13);
    let ft = RigConfig::default().force_tracking;
    (0..POPULATION)
        .map(|_| {
            let c = if kind.starts_with("pid") {
                ControllerConfig::Pid(PidConfig {
                    kp: rng.gen_range(0.0..100.0),
                    ki: 10.0 * libm::pow(2000.0, rng.gen::<f64>()),
                    kd: rng.gen_range(0.0..0.2),
                    ..Default::default()
                })
            } else {
                let mut f = FuzzyPidConfig::default();
                f.kp_out = [0, 1, 2].map(|_| rng.gen_range(0.0..100.0));
                f.ki_out = [0, 1, 2].map(|_| rng.gen_range(0.0..10_000.0));
                f.kp_out.sort_by(f64::total_cmp);
                f.ki_out.sort_by(f64::total_cmp);
                f.accel_norm_m_s2 = 0.05 * libm::pow(400.0, rng.gen::<f64>());
                f.vel_norm_m_s = 0.0005 * libm::pow(300.0, rng.gen::<f64>());
                if kind.starts_with("fuzzy-pid-order") {
                    f.inputs = mrtune::config::FuzzyInputs::EngineOrder;
                }
                ControllerConfig::FuzzyPid(f)
            };
            (c, ft)
        })
        .collect()
}

fn pool(threads: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
}

/// The population in lane batches (the tuning path), one thread.
#[divan::bench(
    args = ["pid", "fuzzy-pid", "pid-sensors", "fuzzy-pid-sensors", "fuzzy-pid-order-sensors"],
    sample_count = 10,
    sample_size = 1
)]
fn batched_1_thread(bencher: divan::Bencher, kind: &str) {
    let (ev, pop, pool) = (evaluator(kind), population(kind), pool(1));
    bencher
        .counter(divan::counter::ItemsCount::new(2 * POPULATION))
        .bench_local(|| pool.install(|| ev.score_batch_for_tuning(divan::black_box(&pop), None)));
}

/// The same population one candidate-scenario at a time in the scalar loop, one thread.
#[divan::bench(
    args = ["pid", "fuzzy-pid", "pid-sensors", "fuzzy-pid-sensors", "fuzzy-pid-order-sensors"],
    sample_count = 10,
    sample_size = 1
)]
fn scalar_1_thread(bencher: divan::Bencher, kind: &str) {
    // `score` runs its scenarios on rayon's threads: the pool keeps it to one
    let (ev, pop, pool) = (evaluator(kind), population(kind), pool(1));
    bencher
        .counter(divan::counter::ItemsCount::new(2 * POPULATION))
        .bench_local(|| {
            pool.install(|| {
                divan::black_box(&pop)
                    .iter()
                    .map(|(c, ft)| ev.score(c, ft))
                    .collect::<Vec<_>>()
            })
        });
}

/// The batched population on two threads (rayon splits the lane batches).
#[divan::bench(args = ["pid", "fuzzy-pid"], sample_count = 10, sample_size = 1)]
fn batched_2_threads(bencher: divan::Bencher, kind: &str) {
    let (ev, pop, pool) = (evaluator(kind), population(kind), pool(2));
    bencher
        .counter(divan::counter::ItemsCount::new(2 * POPULATION))
        .bench_local(|| pool.install(|| ev.score_batch_for_tuning(divan::black_box(&pop), None)));
}
