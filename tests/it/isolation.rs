//! Spec §4.6: transmitted force, the band objective and the controllers that can use it.

use std::path::PathBuf;

use mrtune::config::{
    BalanceConfig, BalanceMode, ControllerConfig, PidConfig, RigConfig, ScheduledConfig,
};
use mrtune::objective::{Evaluator, ObjectiveConfig};

use super::cli::{run, stderr};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn band() -> Evaluator {
    let text = std::fs::read_to_string(root().join("objectives/isolation_band.toml")).unwrap();
    Evaluator::new(
        &RigConfig::default(),
        &ObjectiveConfig::from_toml(&text).unwrap(),
    )
    .unwrap()
}

fn j(ev: &Evaluator, c: ControllerConfig) -> f64 {
    let s = ev.score(&c, &RigConfig::default().force_tracking);
    assert_eq!(s.violation, 0.0, "{c:?}: {:?}", s.failure);
    s.cost
}

/// The reference values of spec §4.6 (an independent implementation of the same step order),
/// printed to three decimals there, so the tolerance is half a unit of the last digit plus
/// the rounding of the 1/3 weights.
#[test]
fn band_objective_reproduces_the_spec_reference_values() {
    let ev = band();
    let cases = [
        (ControllerConfig::PassiveOff, 2.186),
        (ControllerConfig::Constant { current_a: 0.25 }, 2.336),
        (ControllerConfig::Constant { current_a: 0.5 }, 2.508),
        (ControllerConfig::Constant { current_a: 1.0 }, 2.813),
        (ControllerConfig::PassiveOn, 3.037),
        (
            ControllerConfig::Pid(PidConfig {
                kp: 10.0,
                ki: 2000.0,
                kd: 0.0,
                ..PidConfig::default()
            }),
            3.002,
        ),
        (
            ControllerConfig::Scheduled(ScheduledConfig {
                breakpoints: vec![1.0, 1.0],
                values: vec![1.5, 0.0],
                ..ScheduledConfig::default()
            }),
            1.891,
        ),
    ];
    for (c, want) in cases {
        let got = j(&ev, c.clone());
        eprintln!("{} J_band = {got:.5} (spec {want})", c.name());
        assert!((got - want).abs() < 6e-4, "{c:?}: {got} vs {want}");
    }
}
