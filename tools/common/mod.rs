//! Shared by the A/B timing examples: a digest of a run's metric bits and a timing loop.

use mrtune::sim::Metrics;

/// Folds the bits of the metrics into one number, so two builds can be compared for
/// bit-identity at a glance.
pub fn digest(m: &Metrics) -> u64 {
    let mut sum = 0u64;
    for x in m.rms.iter().chain(&m.peak) {
        sum = sum.rotate_left(7) ^ x.to_bits();
    }
    sum ^ m.force_tracking_rms_n.to_bits() ^ m.mean_current_a.to_bits().rotate_left(3)
}

/// Runs `f` `runs` times and returns the (median, fastest) wall time in ms.
pub fn time_ms(runs: usize, mut f: impl FnMut()) -> (f64, f64) {
    let mut t = Vec::with_capacity(runs);
    for _ in 0..runs.max(1) {
        let t0 = std::time::Instant::now();
        f();
        t.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    t.sort_by(f64::total_cmp);
    (t[t.len() / 2], t[0])
}
