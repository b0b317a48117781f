//! One PID scenario, for callgrind.
fn main() {
    let s = mrtune::sim::Simulator::from(&mrtune::config::RigConfig::default());
    let sc = s.scenario(10.0);
    let mut ws = s.workspace();
    std::hint::black_box(s.run(&sc, &mut ws).unwrap());
}
