//! Profiling driver: times the default PID and fuzzy-PID 10 Hz scenarios (`perf record` it;
//! `cargo build --profile profiling --features dev --example prof_sim` keeps line tables).
use mrtune::config::{ControllerConfig, FuzzyPidConfig, RigConfig};
fn main() {
    for fuzzy in [false, true] {
        let mut cfg = RigConfig::default();
        if fuzzy {
            cfg.controller = ControllerConfig::FuzzyPid(FuzzyPidConfig::default());
        }
        let s = mrtune::sim::Simulator::from(&cfg);
        let sc = s.scenario(10.0);
        let mut ws = s.workspace();
        let mut acc = 0.0;
        let t = std::time::Instant::now();
        for _ in 0..200 {
            acc += s.run(&sc, &mut ws).unwrap().rms[0];
        }
        println!(
            "{} {:.3} ms/run ({acc})",
            cfg.controller.name(),
            t.elapsed().as_secs_f64() * 1e3 / 200.0
        );
    }
}
