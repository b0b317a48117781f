//! One batch of `pid` (or `fuzzy-pid`, `skyhook`, `balance`, `scheduled`) candidates on the 3 s
//! 10 Hz scenario, for perf and callgrind: `prof_batch KIND [avx512|avx2|baseline|scalar] [REPS]`, printing the
//! fastest repetition per candidate-scenario.
//! (Valgrind runs the AVX2 and baseline copies; it does not decode AVX-512.)
//!
//! `prof_batch pid ISA REPS FILE` instead runs the `pid` candidates of FILE (one `kp ki kd` per
//! line) on the 5 and 10 Hz scenarios, one thread, the passive baseline excluded: the
//! measurement that benches/c/pid_lanes.c makes of itself (`tools/c_lanes.sh` runs both).
use mrtune::config::{ControllerConfig, FuzzyPidConfig, PidConfig, RigConfig};
use mrtune::sim::{Isa, LaneParams, MetricSet, NoTrace, Simulator};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let kind = args.get(1).map_or("pid", String::as_str);
    let isa = args.get(2).map_or("avx512", String::as_str);
    let reps: usize = args.get(3).and_then(|a| a.parse().ok()).unwrap_or(1);
    let cfg = RigConfig {
        controller: match kind {
            "pid" => ControllerConfig::Pid(PidConfig::default()),
            "skyhook" => ControllerConfig::Skyhook(Default::default()),
            "balance" => ControllerConfig::Balance(Default::default()),
            "scheduled" => ControllerConfig::Scheduled(Default::default()),
            _ => ControllerConfig::FuzzyPid(FuzzyPidConfig::default()),
        },
        ..Default::default()
    };
    let s = Simulator::from(&cfg);
    if let Some(file) = args.get(4) {
        return candidates(&s, isa, reps, file);
    }
    let sc = s.scenario(10.0);
    let (isa, lanes) = match isa {
        "avx512" => (Some(Isa::Avx512), Isa::Avx512.lanes()),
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

/// The candidates of `file` on both thesis scenarios, as benches/c/pid_lanes.c runs them.
fn candidates(s: &Simulator, isa: &str, reps: usize, file: &str) {
    let text = std::fs::read_to_string(file).expect("a readable candidate file");
    let params: Vec<LaneParams> = text
        .lines()
        .filter_map(|l| {
            let g: Vec<f64> = l
                .split_whitespace()
                .filter_map(|w| w.parse().ok())
                .collect();
            let mut outer = s.outer;
            if let (mrtune::control::Outer::Pid { kp, ki, kd, .. }, [a, b, c]) =
                (&mut outer, g.as_slice())
            {
                (*kp, *ki, *kd) = (*a, *b, *c);
                return Some(LaneParams {
                    outer,
                    force_pi: s.force_pi,
                });
            }
            None
        })
        .collect();
    let isa = match isa {
        "avx2" => Isa::Avx2,
        "baseline" => Isa::Baseline,
        _ => Isa::Avx512,
    };
    let scenarios = [s.scenario(5.0), s.scenario(10.0)];

    let mut best = f64::INFINITY;
    for _ in 0..reps {
        let t = cpu_time();
        for sc in &scenarios {
            // the excitation table, as the evaluator makes it once per scenario (timed, as
            // the C program times its own)
            let table = s.drive_table(sc);
            let mut sinks: Vec<NoTrace> = params.iter().map(|_| NoTrace).collect();
            // what objectives/thesis_rms_peak.toml scores, as on the tuning path
            let needs = MetricSet {
                transmitted: false,
                tracking: false,
            };
            std::hint::black_box(s.run_batch_sinks(
                isa,
                sc,
                &params,
                &mut sinks,
                needs,
                table.as_ref(),
            ));
        }
        best = best.min(cpu_time() - t);
    }
    let per = best * 1e3 / (2 * params.len()) as f64;
    eprintln!(
        "mrtune {isa:?}: {per:.4} ms per candidate-scenario (fastest of {reps}, {} candidates, 2 scenarios, passive baseline excluded)",
        params.len()
    );
}

/// This process's CPU time \[s\] (what the C program measures too).
fn cpu_time() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid pointer to a timespec; the clock id is a constant.
    #[allow(unsafe_code)]
    unsafe {
        libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts);
    }
    ts.tv_sec as f64 + 1e-9 * ts.tv_nsec as f64
}
