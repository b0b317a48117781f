//! A/B timing helper: median ms per 3 s scenario for `pid` and `fuzzy-pid`, plus a checksum of
//! the metrics bits (so two builds can be compared for speed and for bit-identity).
//!
//! Run: `cargo run --release --example prof_ab [runs] [baseline]`; `baseline` times the
//! baseline x86-64 copy of the step loop instead of the one picked for this CPU.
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
        let s = mrtune::sim::Simulator::new(&cfg);
        let sc = s.scenario(10.0);
        let mut ws = s.workspace();
        let m = s.run(&sc, &mut ws).unwrap();
        let mut sum = 0u64;
        for x in m.rms.iter().chain(&m.peak) {
            sum = sum.rotate_left(7) ^ x.to_bits();
        }
        sum ^= m.force_tracking_rms_n.to_bits() ^ m.mean_current_a.to_bits().rotate_left(3);
        let mut t = Vec::with_capacity(runs);
        for _ in 0..runs {
            let t0 = std::time::Instant::now();
            let sc = std::hint::black_box(&sc);
            let m = if baseline {
                s.run_traced_baseline(sc, &mut ws, &mut NoTrace)
            } else {
                s.run(sc, &mut ws)
            };
            std::hint::black_box(m.unwrap());
            t.push(t0.elapsed().as_secs_f64() * 1e3);
        }
        t.sort_by(f64::total_cmp);
        println!(
            "{kind:>9}: median {:.3} ms, min {:.3} ms, bits {sum:016x}",
            t[runs / 2],
            t[0]
        );
    }
}
