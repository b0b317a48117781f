//! Median time per 3 s `pid` scenario for each damper model, with a checksum of the metric
//! bits (to compare builds). Run: `cargo run --release --example prof_models [runs]`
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
            std::hint::black_box(s.run(std::hint::black_box(&sc), &mut ws).unwrap());
            t.push(t0.elapsed().as_secs_f64() * 1e3);
        }
        t.sort_by(f64::total_cmp);
        println!(
            "{name:>11}: median {:.2} ms, min {:.2} ms, bits {sum:016x}",
            t[runs / 2],
            t[0]
        );
    }
}
