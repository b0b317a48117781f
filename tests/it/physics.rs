//! Simulator against trusted answers (spec §3–§6).

use mrtune::config::{ControllerConfig, Placement, RigConfig};
use mrtune::sim::{reduction_pct, MemoryTrace, Simulator};

fn rig() -> RigConfig {
    RigConfig::default()
}

/// Spec §5 closed-form passive steady state; RK4 at dt = 1e-4 over (1, 3] s must agree to 0.1 %.
#[test]
fn passive_rms_matches_closed_form_steady_state() {
    let sim = Simulator::new(&rig()).passive();
    let mut ws = sim.workspace();
    let want = [(5.0, [0.3330, 0.4668, 0.7398]), (10.0, [2.6881, 9.9095, 8.9524])];
    for (f, rms) in want {
        let m = sim.run(&sim.scenario(f), &mut ws).unwrap();
        for d in 0..3 {
            let rel = (m.rms[d] - rms[d]).abs() / rms[d];
            // printed oracle has 4 significant digits (±0.015 %) + 0.1 % simulation tolerance
            assert!(rel < 1e-3 + 2e-4, "f={f} dof={d}: {} vs {}", m.rms[d], rms[d]);
        }
    }
}

#[test]
fn print_reference_reductions() {
    let cfg = rig();
    let base = Simulator::new(&cfg);
    let pas = base.passive();
    let mut ws = pas.workspace();
    for c in [ControllerConfig::PassiveOff, ControllerConfig::PassiveOn, cfg.controller.clone()] {
        let s = base.with_controller(&c);
        let mut w2 = s.workspace();
        for f in [5.0, 10.0] {
            let p = pas.run(&pas.scenario(f), &mut ws).unwrap();
            let m = s.run(&s.scenario(f), &mut w2).unwrap();
            eprintln!("{} {f} rms {:?} peak {:?} I {}", c.name(), reduction_pct(&p.rms, &m.rms), reduction_pct(&p.peak, &m.peak), m.mean_current_a);
        }
    }
}
