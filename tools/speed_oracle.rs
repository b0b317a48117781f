//! Per-speed oracle of the band: at each speed of a fine grid, J_s of every constant current
//! of a fine grid and of a gain set's controller, from rest and after a run-down. Chose the
//! speed schedule's shape and where the objective must look (docs/limitations.md).
//!
//! `cargo run --release --features dev --example speed_oracle -- GAINS.json LO HI STEP`

use mrtune::config::{ControllerConfig, RunUpConfig};
use mrtune::objective::run::GainSet;
use mrtune::objective::Evaluator;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let g = GainSet::from_json(&std::fs::read_to_string(&a[1]).unwrap()).unwrap();
    let (lo, hi, step): (f64, f64, f64) = (
        a[2].parse().unwrap(),
        a[3].parse().unwrap(),
        a[4].parse().unwrap(),
    );
    let n = ((hi - lo) / step).round() as usize + 1;
    let speeds: Vec<f64> = (0..n).map(|k| lo + step * k as f64).collect();
    let i_max = g.rig.damper.i_max_a;
    let levels: Vec<f64> = (0..=12).map(|k| i_max * k as f64 / 12.0).collect();
    let mut cands = vec![(g.controller_config.clone(), g.force_tracking)];
    cands.extend(levels.iter().map(|&c| {
        (
            ControllerConfig::Constant { current_a: c },
            g.force_tracking,
        )
    }));
    for run_down in [false, true] {
        let mut o = g.objective_config.clone();
        o.frequency_weights = None;
        o.variants.clear();
        o.ramps.clear();
        o.jitter = None;
        o.crossings = None;
        o.pareto = None;
        o.frequencies_hz = speeds.clone();
        o.run_up = run_down.then_some(RunUpConfig {
            from_hz: 30.0,
            ramp_s: 2.0,
        });
        let ev = Evaluator::new(&g.rig, &o).unwrap();
        let s = ev.score_batch(&cands);
        println!("{}", if run_down { "run-down" } else { "from rest" });
        for (j, f) in speeds.iter().enumerate() {
            let (k, best) = (1..s.len())
                .map(|k| (k, s[k].scenario_costs[j]))
                .min_by(|x, y| x.1.total_cmp(&y.1))
                .unwrap();
            let t = s[0].scenario_costs[j];
            let row: Vec<String> = (1..s.len())
                .map(|k| format!("{:.3}", s[k].scenario_costs[j]))
                .collect();
            println!(
                "{f:6.2} Hz  tuned {t:.4}  best {best:.4} at {:.3} A  rel {:+.2} %  | {}",
                levels[k - 1],
                100.0 * (t / best - 1.0),
                row.join(" ")
            );
        }
    }
}
