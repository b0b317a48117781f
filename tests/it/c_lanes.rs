//! The independent 8-lane C loop of benches/c/pid_lanes.c (the reference the lane loop's
//! speed is measured against, docs/benchmarks.md) computes what mrtune computes: its J for
//! random PID candidates on the default rig and objectives/thesis_rms_peak.toml equals the
//! evaluator's to 1e-12 relative. Only agreement is tested here; the timing comparison lives
//! in `tools/c_lanes.sh`, not in a test.

use crate::common::{cc, skip};
use mrtune::config::{ControllerConfig, PidConfig, RigConfig};
use mrtune::objective::{Evaluator, ObjectiveConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::process::Command;

#[test]
fn the_c_lane_loop_computes_the_evaluators_cost() {
    let Some(cc) = cc() else {
        return skip("a C compiler");
    };
    let dir = tempfile::tempdir().unwrap();
    let exe = dir.path().join("pid_lanes");
    let src = concat!(env!("CARGO_MANIFEST_DIR"), "/benches/c/pid_lanes.c");
    let out = Command::new(&cc)
        .args(["-O2", "-ffp-contract=off", "-o"])
        .arg(&exe)
        .arg(src)
        .arg("-lm")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    let mut rng = ChaCha8Rng::seed_from_u64(97);
    let genes: Vec<[f64; 3]> = (0..12)
        .map(|_| {
            [
                rng.gen_range(0.0..100.0),
                10.0 * libm::pow(2000.0, rng.gen::<f64>()),
                rng.gen_range(0.0..0.2),
            ]
        })
        .collect();
    let file = dir.path().join("candidates.txt");
    let text: String = genes
        .iter()
        .map(|g| format!("{:e} {:e} {:e}\n", g[0], g[1], g[2]))
        .collect();
    std::fs::write(&file, text).unwrap();
    let run = Command::new(&exe).arg(&file).output().unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let c_costs: Vec<f64> = String::from_utf8(run.stdout)
        .unwrap()
        .lines()
        .map(|l| l.split_whitespace().next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(c_costs.len(), genes.len());

    let rig = RigConfig::default();
    let objective =
        ObjectiveConfig::from_toml(include_str!("../../objectives/thesis_rms_peak.toml")).unwrap();
    let ev = Evaluator::new(&rig, &objective).unwrap();
    for (g, c) in genes.iter().zip(&c_costs) {
        let pid = ControllerConfig::Pid(PidConfig {
            kp: g[0],
            ki: g[1],
            kd: g[2],
            ..Default::default()
        });
        let j = ev.score(&pid, &rig.force_tracking).cost;
        assert!(
            j.is_finite() && ((j - c) / j).abs() < 1e-12,
            "{g:?}: mrtune J {j}, C {c}"
        );
    }
}
