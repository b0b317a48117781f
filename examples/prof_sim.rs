//! Profiling driver: runs the default PID scenario many times (`perf record`).
fn main() {
    let cfg = mrtune::config::RigConfig::default();
    let s = mrtune::sim::Simulator::new(&cfg);
    let sc = s.scenario(10.0);
    let mut ws = s.workspace();
    let mut acc = 0.0;
    for _ in 0..100 {
        acc += s.run(&sc, &mut ws).unwrap().rms[0];
    }
    println!("{acc}");
}
