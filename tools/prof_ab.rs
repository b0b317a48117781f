//! A/B timing helper: median ms per 3 s scenario for `pid` and `fuzzy-pid`, plus a digest of
//! the metric bits (so two builds can be compared for speed and for bit-identity).
//!
//! Run: `cargo run --release --features dev --example prof_ab [runs] [baseline]`; `baseline` times the
//! baseline x86-64 copy of the step loop instead of the one picked for this CPU.
mod common;

use mrtune::config::{ControllerConfig, FuzzyPidConfig, RigConfig};
use mrtune::sim::NoTrace;

fn main() {
    let runs: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(200);
    let baseline = std::env::args().nth(2).as_deref() == Some("baseline");
    for kind in ["pid", "fuzzy-pid"] {
        let mut cfg = RigConfig::default();
        if kind == "fuzzy-pid" {
            cfg.controller = ControllerConfig::FuzzyPid(FuzzyPidConfig::default());
        }
        cfg.simulation.window_s = [0.0, cfg.simulation.duration_s];
        let s = mrtune::sim::Simulator::from(&cfg);
        let sc = s.scenario(10.0);
        let mut ws = s.workspace();
        let bits = common::digest(&s.run(&sc, &mut ws).unwrap());
        let (median, fastest) = common::time_ms(runs, || {
            let sc = std::hint::black_box(&sc);
            let m = if baseline {
                s.run_traced_baseline(sc, &mut ws, &mut NoTrace)
            } else {
                s.run(sc, &mut ws)
            };
            std::hint::black_box(m.unwrap());
        });
        println!("{kind:>9}: median {median:.3} ms, min {fastest:.3} ms, bits {bits:016x}");
    }
}
