//! Profiles the passive run alone.
use mrtune::config::RigConfig;
fn main() {
    let s = mrtune::sim::Simulator::new(&RigConfig::default()).passive();
    let sc = s.scenario(10.0);
    let mut ws = s.workspace();
    for _ in 0..300 {
        std::hint::black_box(s.run(&sc, &mut ws).unwrap());
    }
}
