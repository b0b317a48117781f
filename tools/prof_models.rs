//! Median time per 3 s `pid` scenario for each damper model, with a digest of the metric bits
//! (to compare builds). Run: `cargo run --release --features dev --example prof_models [runs]`
mod common;

use mrtune::config::{DamperModelConfig, RigConfig};

fn main() {
    let runs: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(50);
    for name in ["polynomial", "hard-point", "bouc-wen"] {
        let mut cfg = RigConfig::default();
        match name {
            "hard-point" => cfg.damper.model = DamperModelConfig::HardPoint(Default::default()),
            "bouc-wen" => cfg.damper.model = DamperModelConfig::BoucWen(Default::default()),
            _ => {}
        }
        let s = mrtune::sim::Simulator::from(&cfg);
        let sc = s.scenario(10.0);
        let mut ws = s.workspace();
        let bits = common::digest(&s.run(&sc, &mut ws).unwrap());
        let (median, fastest) = common::time_ms(runs, || {
            std::hint::black_box(s.run(std::hint::black_box(&sc), &mut ws).unwrap());
        });
        println!("{name:>11}: median {median:.2} ms, min {fastest:.2} ms, bits {bits:016x}");
    }
}
