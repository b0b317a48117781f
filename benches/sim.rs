//! Simulator benchmarks: one step and one 3 s scenario at dt = 1e-4 with four dampers, under
//! `pid` and `fuzzy-pid` (issue 2 target: faster than 6.5 ms / 9 ms on one core).
//!
//! Run: `cargo bench --bench sim`

use mrtune::config::{ControllerConfig, FuzzyPidConfig, RigConfig};
use mrtune::sim::{NoTrace, Simulator};

fn main() {
    divan::main();
}

fn sim(kind: &str, duration: f64) -> Simulator {
    let mut cfg = RigConfig::default();
    if kind == "fuzzy-pid" {
        cfg.controller = ControllerConfig::FuzzyPid(FuzzyPidConfig::default());
    }
    cfg.simulation.duration_s = duration;
    cfg.simulation.window_s = [0.0, duration];
    Simulator::from(&cfg)
}

/// One full 3 s scenario at 10 Hz (30 000 steps).
#[divan::bench(args = ["pid", "fuzzy-pid"], sample_count = 30)]
fn scenario_3s(bencher: divan::Bencher, kind: &str) {
    let s = sim(kind, 3.0);
    let sc = s.scenario(10.0);
    let mut ws = s.workspace();
    bencher.bench_local(|| s.run(divan::black_box(&sc), &mut ws).unwrap());
}

/// The same scenario on the baseline x86-64 copy of the step loop (what a CPU without AVX2
/// runs; the results are bit-identical).
#[divan::bench(args = ["pid", "fuzzy-pid"], sample_count = 30)]
fn scenario_3s_baseline_isa(bencher: divan::Bencher, kind: &str) {
    let s = sim(kind, 3.0);
    let sc = s.scenario(10.0);
    let mut ws = s.workspace();
    bencher.bench_local(|| {
        s.run_traced_baseline(divan::black_box(&sc), &mut ws, &mut NoTrace)
            .unwrap()
    });
}

/// Cost per step, measured as a 1000-step run divided by 1000 in the report's reading.
#[divan::bench(args = ["pid", "fuzzy-pid"], sample_count = 100)]
fn steps_1000(bencher: divan::Bencher, kind: &str) {
    let s = sim(kind, 0.1);
    let sc = s.scenario(10.0);
    let mut ws = s.workspace();
    bencher.bench_local(|| s.run(divan::black_box(&sc), &mut ws).unwrap());
}
