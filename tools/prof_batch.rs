//! One batch of `pid` (or `fuzzy-pid`) candidates on the 3 s 10 Hz scenario, for perf and
//! callgrind: `prof_batch [pid|fuzzy-pid] [avx512|avx2|baseline|scalar] [REPS]`, printing the
//! fastest repetition per candidate-scenario.
//! (Valgrind runs the AVX2 and baseline copies; it does not decode AVX-512.)
use mrtune::config::{ControllerConfig, FuzzyPidConfig, PidConfig, RigConfig};
use mrtune::sim::{Isa, LaneParams, NoTrace, Simulator};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let kind = args.get(1).map_or("pid", String::as_str);
    let isa = args.get(2).map_or("avx512", String::as_str);
    let reps: usize = args.get(3).and_then(|a| a.parse().ok()).unwrap_or(1);
    let cfg = RigConfig {
        controller: if kind == "pid" {
            ControllerConfig::Pid(PidConfig::default())
        } else {
            ControllerConfig::FuzzyPid(FuzzyPidConfig::default())
        },
        ..Default::default()
    };
    let s = Simulator::from(&cfg);
    let sc = s.scenario(10.0);
    let (isa, lanes) = match isa {
        "avx512" => (Some(Isa::Avx512), 8),
        "avx2" => (Some(Isa::Avx2), Isa::Avx2.lanes()),
        "baseline" => (Some(Isa::Baseline), 4),
        _ => (None, 1),
    };
    let params: Vec<LaneParams> = (0..lanes)
        .map(|_| LaneParams {
            outer: s.outer,
            force_pi: s.force_pi,
        })
        .collect();
    let mut best = f64::INFINITY;
    for _ in 0..reps {
        let t = std::time::Instant::now();
        match isa {
            Some(isa) => {
                let mut sinks: Vec<NoTrace> = params.iter().map(|_| NoTrace).collect();
                std::hint::black_box(s.run_batch_traced(isa, &sc, &params, &mut sinks));
            }
            None => {
                std::hint::black_box(s.run(&sc, &mut s.workspace()).unwrap());
            }
        }
        best = best.min(t.elapsed().as_secs_f64());
    }
    let per = best * 1e3 / lanes as f64;
    eprintln!("{kind} {lanes} lane(s): {per:.3} ms per candidate-scenario (fastest of {reps})");
}
