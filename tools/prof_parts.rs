//! Times passive, passive-on and pid runs to apportion the step cost.
use mrtune::config::{ControllerConfig, RigConfig};
fn main() {
    let mut cfg = RigConfig::default();
    if std::env::args().nth(1).as_deref() == Some("mean") {
        if let mrtune::config::DamperModelConfig::Polynomial(p) = &mut cfg.damper.model {
            p.branch = mrtune::config::BranchKind::Mean;
        }
    }
    let base = mrtune::sim::Simulator::from(&cfg);
    let which: Vec<ControllerConfig> = if std::env::args().nth(1).as_deref() == Some("on") {
        vec![ControllerConfig::PassiveOn; 3]
    } else {
        vec![
            ControllerConfig::Passive,
            ControllerConfig::PassiveOn,
            cfg.controller.clone(),
        ]
    };
    for c in which {
        let s = base.with_outer(c.outer(base.i_max));
        let sc = s.scenario(10.0);
        let mut ws = s.workspace();
        let t = std::time::Instant::now();
        for _ in 0..200 {
            std::hint::black_box(s.run(&sc, &mut ws).unwrap());
        }
        println!(
            "{} {:.3} ms/run",
            c.name(),
            t.elapsed().as_secs_f64() * 1e3 / 200.0
        );
    }
}
