//! The car, not the test (issue 23): sensors, sampled control, a slew-limited driver, the
//! speed schedule, ramps and jitter in the objective, the step-size check, and bad input.

use std::path::{Path, PathBuf};

use mrtune::config::{
    ControllerConfig, FuzzyPidConfig, PidConfig, RigConfig, ScheduledConfig, SensorNoise,
    SensorsConfig,
};
use mrtune::control::ForcePi;
use mrtune::objective::{Evaluator, ObjectiveConfig};
use mrtune::sim::{Isa, LaneParams, MemoryTrace, Simulator};

use super::cli::{run, stderr};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A short rig with every car setting on: noisy, biased, quantised sensors, a 3 kHz
/// controller (not a whole number of steps), and a slew-limited driver.
fn car_rig() -> RigConfig {
    let mut cfg = RigConfig::default();
    cfg.simulation.duration_s = 0.4;
    cfg.simulation.window_s = [0.1, 0.4];
    cfg.simulation.control_rate_hz = Some(3000.0);
    cfg.damper.slew_limit_a_per_s = Some(60.0);
    let n = |rms: f64, bias: f64, q: f64| SensorNoise {
        bias,
        noise_rms: rms,
        bandwidth_hz: Some(300.0),
        quantum: q,
    };
    cfg.sensors = SensorsConfig {
        seed: 11,
        acceleration: n(0.05, 0.02, 0.01),
        velocity: n(1e-4, 2e-5, 0.0),
        displacement: n(1e-6, 1e-5, 0.0),
        force: n(0.5, 0.5, 0.0),
        speed: SensorNoise {
            noise_rms: 0.02,
            quantum: 0.05,
            ..Default::default()
        },
    };
    cfg.validate().unwrap();
    cfg
}

fn lane(c: &ControllerConfig, i_max: f64) -> LaneParams {
    LaneParams {
        outer: c.outer(i_max),
        force_pi: ForcePi {
            kp: 0.01,
            ki: 5.0,
            i_max,
        },
    }
}

fn controllers() -> Vec<ControllerConfig> {
    let mut fz = FuzzyPidConfig {
        integrator_leak_s: Some(0.3),
        integral_limit_m_s: Some(0.01),
        input_washout_s: Some(0.2),
        ..Default::default()
    };
    fz.kp_out = [1.0, 5.0, 20.0];
    vec![
        ControllerConfig::Pid(PidConfig {
            kp: 10.0,
            ki: 3000.0,
            kd: 0.01,
            integrator_leak_s: Some(0.5),
            integral_limit_m_s: Some(0.02),
            input_washout_s: Some(0.2),
            ..Default::default()
        }),
        ControllerConfig::Pid(PidConfig::default()),
        ControllerConfig::FuzzyPid(fz),
        ControllerConfig::Scheduled(ScheduledConfig {
            hysteresis: 1.0,
            ..ScheduledConfig::speed_default()
        }),
        ControllerConfig::Scheduled(ScheduledConfig::default()),
    ]
}

/// With sensors, a sample rate and a slew limit on, every lane of a batch still equals the
/// scalar loop bit for bit (the noise is drawn once per sample for all lanes), on a
/// constant speed and on a run-down.
#[test]
fn noisy_sampled_slewed_lanes_are_bit_identical_to_the_scalar_loop() {
    let sim = Simulator::from(&car_rig());
    assert!(sim.batchable());
    let mut down = sim.scenario(8.0);
    let mut ex = down.excitation;
    ex.omega0 = 2.0 * std::f64::consts::PI * 30.0;
    ex.ramp_s = 0.3;
    down = down.with_excitation(ex, sim.sensors.seed);
    for sc in [sim.scenario(10.0), down] {
        for isa in [Isa::Avx512, Isa::Avx2, Isa::Baseline] {
            if !isa.available() {
                continue;
            }
            // one family per batch (the packed laws) and a mixed one (lane by lane)
            let cs = controllers();
            let mut batches: Vec<Vec<ControllerConfig>> =
                cs.iter().map(|c| vec![c.clone(); 5]).collect();
            batches.push(cs.clone());
            for b in batches {
                let lanes: Vec<LaneParams> = b.iter().map(|c| lane(c, sim.i_max)).collect();
                let mut sinks: Vec<MemoryTrace> =
                    lanes.iter().map(|_| Default::default()).collect();
                let got = sim.run_batch_traced(isa, &sc, &lanes, &mut sinks);
                for (k, p) in lanes.iter().enumerate() {
                    let s = sim.with_lane(p);
                    let mut t = MemoryTrace::default();
                    let want = s.run_traced(&sc, &mut s.workspace(), &mut t);
                    assert_eq!(
                        format!("{:?}", got[k]),
                        format!("{want:?}"),
                        "{isa:?} lane {k}"
                    );
                    assert!(
                        sinks[k].i.iter().flatten().map(|x| x.to_bits()).eq(t
                            .i
                            .iter()
                            .flatten()
                            .map(|x| x.to_bits())),
                        "{isa:?} lane {k}: currents differ"
                    );
                }
            }
        }
    }
}

/// The sensors change what the controller does (so they are wired in), and the same seed
/// gives the same run while another seed gives another.
#[test]
fn sensor_noise_is_seeded_and_reaches_the_controller() {
    let cfg = car_rig();
    let pid = controllers()[0].clone();
    let run = |cfg: &RigConfig| {
        let sim = Simulator::from(cfg).with_outer(pid.outer(cfg.damper.i_max_a));
        sim.run(&sim.scenario(10.0), &mut sim.workspace()).unwrap()
    };
    let a = run(&cfg);
    assert_eq!(a, run(&cfg));
    let mut other = cfg.clone();
    other.sensors.seed = 12;
    assert_ne!(a, run(&other));
    let mut ideal = cfg.clone();
    ideal.sensors = SensorsConfig::default();
    assert_ne!(a, run(&ideal));
}

/// The slew limit bounds how fast the driver's current moves: with no coil lag the coil
/// current changes by at most slew·dt per step.
#[test]
fn the_driver_slews_no_faster_than_its_limit() {
    let mut cfg = RigConfig::default();
    cfg.simulation.duration_s = 0.3;
    cfg.simulation.window_s = [0.1, 0.3];
    cfg.damper.coil_lag_per_s = 0.0;
    cfg.damper.slew_limit_a_per_s = Some(50.0);
    let sky = ControllerConfig::Skyhook(mrtune::config::SkyhookConfig {
        c_sky_n_s_per_m: 0.0,
        mode: mrtune::config::SkyhookMode::OnOff,
    });
    let sim = Simulator::from(&cfg).with_outer(sky.outer(cfg.damper.i_max_a));
    let mut t = MemoryTrace::default();
    sim.run_traced(&sim.scenario(10.0), &mut sim.workspace(), &mut t)
        .unwrap();
    let step = 50.0 * cfg.simulation.dt_s;
    let mut biggest: f64 = 0.0;
    for w in t.i.windows(2) {
        for d in 0..4 {
            biggest = biggest.max((w[1][d] - w[0][d]).abs());
        }
    }
    assert!(biggest <= step * (1.0 + 1e-12), "{biggest} > {step}");
    assert!(
        biggest > 0.5 * step,
        "the on-off law switches, so the limit binds: {biggest}"
    );
}

/// The speed schedule does not latch: after a run-down from 30 Hz it gives the same steady
/// state at 7 Hz (on its full-current plateau) as from rest, because its input is the speed,
/// not the response it shapes.
#[test]
fn a_speed_schedule_has_one_state_per_speed() {
    let mut cfg = RigConfig::default();
    cfg.simulation.duration_s = 4.0;
    cfg.simulation.window_s = [3.0, 4.0];
    let c = ControllerConfig::Scheduled(ScheduledConfig::speed_default());
    let sim = Simulator::from(&cfg).with_outer(c.outer(cfg.damper.i_max_a));
    let rest = sim.scenario(7.0);
    let mut ex = rest.excitation;
    ex.omega0 = 2.0 * std::f64::consts::PI * 30.0;
    ex.ramp_s = 2.0;
    let down = rest.with_excitation(ex, 0);
    let a = sim.run(&rest, &mut sim.workspace()).unwrap();
    let b = sim.run(&down, &mut sim.workspace()).unwrap();
    assert_eq!(
        a.mean_current_a, b.mean_current_a,
        "same current after the ramp"
    );
    for d in 0..3 {
        let r = (a.rms[d] - b.rms[d]).abs() / a.rms[d];
        assert!(r < 0.02, "dof {d}: {} vs {} ({r})", a.rms[d], b.rms[d]);
    }
}

/// The fuzzy PID's leak keeps its integrator bounded under a constant acceleration offset,
/// where the pure integrator drifts; the clamp bounds it outright.
#[test]
fn the_fuzzy_pids_leak_and_clamp_stop_the_drift_of_an_offset() {
    let mut f = FuzzyPidConfig::default();
    let integral = |f: &FuzzyPidConfig| {
        let o = ControllerConfig::FuzzyPid(f.clone()).outer(1.5);
        let mut st = mrtune::control::OuterState::default();
        let s = mrtune::control::Signals {
            acc: 0.05, // an offset, nothing else
            vel: 0.0,
            disp: 0.0,
            stiffness: 0.0,
            speed_hz: 0.0,
        };
        for _ in 0..100_000 {
            o.step(&mut st, &s, 1e-4);
        }
        st.integral
    };
    let pure = integral(&f);
    assert!(
        (pure + 0.05 * 10.0).abs() < 1e-9,
        "∫−a dt over 10 s: {pure}"
    );
    f.integrator_leak_s = Some(0.2);
    let leaky = integral(&f);
    assert!((leaky + 0.05 * 0.2).abs() < 1e-4, "−a·τ: {leaky}");
    f.integrator_leak_s = None;
    f.integral_limit_m_s = Some(0.003);
    assert_eq!(integral(&f), -0.003);
}

/// Jitter and ramps add scenarios with their own labels and passive baselines, and the same
/// objective gives the same scenarios again.
#[test]
fn jitter_and_ramps_add_labelled_scenarios() {
    let text = std::fs::read_to_string(root().join("objectives/isolation_car.toml")).unwrap();
    let o = ObjectiveConfig::from_toml(&text).unwrap();
    let mut rig = RigConfig::default();
    rig.simulation.duration_s = 4.0;
    let mut short = o.clone();
    let mut s = short.simulation.unwrap();
    s.duration_s = 0.6;
    s.window_s = [0.3, 0.6];
    short.simulation = Some(s);
    for r in &mut short.ramps {
        r.ramp_s = 0.3;
    }
    short.crossings = None; // crossings_bracket_the_switch_of_the_best_constant
    let ev = Evaluator::new(&rig, &short).unwrap();
    let labels: Vec<&str> = ev.prepared.iter().map(|p| p.label.as_str()).collect();
    assert_eq!(labels.len(), 7 + 7 + 6 + 6, "{labels:?}");
    assert!(labels.contains(&"run-down@8Hz") || labels.contains(&"run-down@10Hz"));
    assert_eq!(
        labels.iter().filter(|l| l.starts_with("jitter@")).count(),
        7
    );
    let again = Evaluator::new(&rig, &short).unwrap();
    assert_eq!(
        ev.prepared.iter().map(|p| p.passive).collect::<Vec<_>>(),
        again.prepared.iter().map(|p| p.passive).collect::<Vec<_>>()
    );
}

/// `[crossings]` finds the speeds where the best constant current changes: the best level
/// just below each (its nearest offset) differs from the best level just above. The search is recorded by
/// `pin`, and the recorded speeds give the same scenarios: either side of each crossing, from
/// rest and after each ramp.
#[test]
fn crossings_bracket_the_switch_of_the_best_constant() {
    use mrtune::objective::crossings;
    let text = std::fs::read_to_string(root().join("objectives/isolation_car.toml")).unwrap();
    let mut o = ObjectiveConfig::from_toml(&text).unwrap();
    let mut s = o.simulation.unwrap();
    s.duration_s = 1.0;
    s.window_s = [0.5, 1.0];
    o.simulation = Some(s);
    for r in &mut o.ramps {
        r.ramp_s = 0.4;
    }
    let rig = RigConfig::default();
    let at = crossings::find(&rig, &o).unwrap();
    assert!(
        !at.is_empty(),
        "the band has a switch from full current to 0 A"
    );
    let c = o.crossings.clone().unwrap();
    let i_max = rig.damper.i_max_a;
    let levels: Vec<(ControllerConfig, _)> = (0..c.levels)
        .map(|k| {
            (
                ControllerConfig::Constant {
                    current_a: i_max * k as f64 / (c.levels - 1) as f64,
                },
                rig.force_tracking,
            )
        })
        .collect();
    let mut plain = o.clone();
    plain.crossings = None;
    plain.jitter = None;
    plain.ramps.clear();
    plain.frequencies_hz = at.iter().flat_map(|&f| c.around(f)).collect();
    let ev = Evaluator::new(&rig, &plain).unwrap();
    let scores = ev.score_batch(&levels);
    let best = |j: usize| {
        (0..levels.len())
            .min_by(|&a, &b| scores[a].scenario_costs[j].total_cmp(&scores[b].scenario_costs[j]))
            .unwrap()
    };
    // around() lists f* ∓ the first offset (0.1 Hz) first
    let per = 2 * c.offsets_hz.len();
    for k in 0..at.len() {
        assert_ne!(best(per * k), best(per * k + 1), "crossing {} Hz", at[k]);
    }
    let mut pinned = o.clone();
    crossings::pin(&mut pinned, &rig).unwrap();
    assert_eq!(pinned.crossings.as_ref().unwrap().at_hz.as_ref(), Some(&at));
    let (a, b) = (
        Evaluator::new(&rig, &o).unwrap(),
        Evaluator::new(&rig, &pinned).unwrap(),
    );
    let labels = |e: &Evaluator| {
        e.prepared
            .iter()
            .map(|p| p.label.clone())
            .collect::<Vec<_>>()
    };
    assert_eq!(labels(&a), labels(&b));
    let n = 2 * c.offsets_hz.len() * at.len();
    for kind in ["crossing@", "run-down-crossing@", "run-up-crossing@"] {
        assert_eq!(
            labels(&a).iter().filter(|l| l.starts_with(kind)).count(),
            n,
            "{kind}: {:?}",
            labels(&a)
        );
    }
}

/// Runs `args` and expects exit 2 naming `key`, with no results folder left behind.
fn refused(args: &[&str], key: &str, out: &Path) {
    let o = run(args);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {e}");
    assert!(e.contains(key), "{args:?}: `{key}` not in: {e}");
    assert!(!e.contains("panicked"), "{e}");
    assert!(!out.exists(), "{}", out.display());
}

/// The issue's bad inputs: a negative noise level, a sample rate above 1/dt, a hysteresis
/// wider than the schedule's range, a run-down ending below 0 Hz, and a negative crossing
/// offset.
#[test]
fn bad_car_settings_are_exit_2_naming_the_key() {
    let t = tempfile::tempdir().unwrap();
    let objective = std::fs::read_to_string(root().join("objectives/isolation_car.toml")).unwrap();
    let config = std::fs::read_to_string(root().join("configs/isolation_speed.toml")).unwrap();
    let cases: [(&str, &str, &str, &str); 5] = [
        (
            "noise_rms = 0.05,",
            "noise_rms = -0.05,",
            "",
            "sensors.acceleration.noise_rms",
        ),
        (
            "control_rate_hz = 1000.0",
            "control_rate_hz = 20000.0",
            "",
            "simulation.control_rate_hz",
        ),
        ("", "", "hysteresis = 0.1\n", "base.hysteresis"),
        (
            "name = \"run-down\"\n",
            "name = \"run-down\"\nto_hz = -5.0\n",
            "",
            "ramps[0].to_hz",
        ),
        (
            "offsets_hz = [0.025,",
            "offsets_hz = [-0.025,",
            "",
            "crossings.offsets_hz[0]",
        ),
    ];
    for (k, (from, to, hyst, key)) in cases.iter().enumerate() {
        let o = objective.replacen(from, to, 1);
        assert!(
            from.is_empty() || o != objective,
            "case {k} edits the objective"
        );
        let op = t.path().join(format!("o{k}.toml"));
        std::fs::write(&op, o).unwrap();
        let mut c = config.replace(
            "\"../objectives/isolation_car.toml\"",
            &format!("{:?}", op.display().to_string()),
        );
        if !hyst.is_empty() {
            let edited = c.replacen(hyst, "hysteresis = 50.0\n", 1);
            assert_ne!(edited, c, "case {k} edits the config");
            c = edited;
        }
        let cp = t.path().join(format!("c{k}.toml"));
        std::fs::write(&cp, c).unwrap();
        let out = t.path().join(format!("out{k}"));
        refused(&super::common::tune_args(&cp, &out), key, &out);
    }
}

fn golden(name: &str) -> mrtune::objective::run::GainSet {
    let text = std::fs::read_to_string(root().join("results/golden").join(name)).unwrap();
    mrtune::objective::run::GainSet::from_json(&text).unwrap()
}

/// Every golden gain set is converged in the time step: J moves by at most 1e-3 (relative)
/// when dt halves, as `verify --dt-check` reports it. The Pareto front has its own test below.
#[test]
fn every_golden_set_is_converged_in_the_time_step() {
    let dir = root().join("results/golden");
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".json") && !n.starts_with("pareto"))
        .collect();
    names.sort();
    assert!(names.len() >= 7, "{names:?}");
    for n in &names {
        let g = golden(n);
        let r = mrtune::objective::convergence::dt_check(
            &g.rig,
            &g.objective_config,
            &g.controller_config,
            &g.force_tracking,
            Some(1e-3),
        )
        .unwrap();
        assert!(
            r.passed,
            "{n}: J {} at dt, {} at dt/2 ({:.2e}); worst scenario {} ({:.2e})",
            r.cost,
            r.cost_half_dt,
            r.cost_rel_change,
            r.worst_scenario,
            r.worst_scenario_rel_change
        );
    }
}

/// Every member of the golden Pareto front is converged in the time step too: `verify
/// --dt-check` passes on all 40 (its objective integrates at 2.5e-5 s; at 1e-4 s six members
/// of the earlier front moved J by 1.1e-3 to 5.8e-3 when dt halved).
#[test]
fn every_member_of_the_golden_front_is_converged_in_the_time_step() {
    let front = root().join("results/golden/pareto_pid.json");
    let o = run(&["verify", "--dt-check", front.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    let checked = out.lines().filter(|l| l.starts_with("ok dt ")).count();
    assert_eq!(checked, 40, "{out}");
}

/// The speed-scheduled band controller, on the car objective it was tuned on (jitter, ramps,
/// crossings, sensors, sampling and the slew limit on): at least 10 % better than the best
/// constant current on J, at least 8 % better under each ±20 % plant variant, within 1 % of
/// the best constant at every speed of the 28-point sweep and run-down, and, from a run-down
/// at 8 and 10 Hz, within 5 % of the better of 0 A and I_max (the envelope scheduler's golden
/// set is 60–90 % worse there).
#[test]
fn the_speed_schedule_holds_up_in_a_car() {
    use mrtune::objective::robustness::{robustness, RobustnessConfig};
    let g = golden("isolation_speed.json");
    let o = &g.objective_config;
    assert!(o.sensors.is_some() && o.jitter.is_some() && !o.ramps.is_empty());
    assert!(o.simulation.unwrap().control_rate_hz.is_some());
    let cfg = RobustnessConfig {
        velocity_offset_m_s: 0.0,
        acceleration_offset_m_s2: 0.0,
        ..o.robustness.unwrap_or_default()
    };
    let r = robustness(&g.rig, o, &g.controller_config, &g.force_tracking, &cfg).unwrap();
    // issue 23: at most 1 % on the 28-point sweep and the run-down, and a ≥ 8 % advantage
    // under each plant variant
    for row in &r.rows {
        let limit = match row.case.as_str() {
            "sweep" | "run-down" => 0.01,
            _ => -0.08,
        };
        assert!(row.rel <= limit, "{row:?}");
    }
    // the schedule switches within 0.1 Hz of the objective's crossing speed (from full
    // current to 0 A; the earlier set's ramp began 0.9 Hz before it), and is a step there:
    // at most 0.03 Hz from I_max to 0 A
    let f_star = o.crossings.as_ref().unwrap().at_hz.as_ref().unwrap()[0];
    let ControllerConfig::Scheduled(sc) = &g.controller_config else {
        panic!("a schedule")
    };
    let (b2, b3) = (sc.breakpoints[1], sc.breakpoints[2]);
    assert!(
        (b2 - f_star).abs() < 0.1 && (b3 - f_star).abs() < 0.1,
        "{b2} {b3} vs {f_star}"
    );
    assert!(b3 - b2 < 0.03, "{b2} {b3}");
    // J against the best constant of the objective itself
    let ev = Evaluator::new(&g.rig, o).unwrap();
    let (_, best) = mrtune::objective::best_constant_current(&ev, &g.force_tracking);
    let tuned = ev.score(&g.controller_config, &g.force_tracking).cost;
    assert_eq!(tuned, g.objective.cost, "scores as recorded");
    assert!(tuned <= 0.9 * best.cost, "{tuned} vs {}", best.cost);
    // a run-down from 30 Hz to 8 and 10 Hz, as issue 23 scored the envelope scheduler
    let mut rd = o.clone();
    rd.frequencies_hz = vec![8.0, 10.0];
    rd.jitter = None;
    rd.ramps.clear();
    rd.run_up = Some(mrtune::config::RunUpConfig {
        from_hz: 30.0,
        ramp_s: 2.0,
    });
    let ev = Evaluator::new(&g.rig, &rd).unwrap();
    let s = ev.score(&g.controller_config, &g.force_tracking);
    let off = ev.score(
        &ControllerConfig::Constant { current_a: 0.0 },
        &g.force_tracking,
    );
    let on = ev.score(
        &ControllerConfig::Constant { current_a: 1.5 },
        &g.force_tracking,
    );
    for k in 0..2 {
        let better = off.scenario_costs[k].min(on.scenario_costs[k]);
        assert!(
            s.scenario_costs[k] <= 1.05 * better,
            "run-down to {} Hz: {} vs {better}",
            rd.frequencies_hz[k],
            s.scenario_costs[k]
        );
    }
}

/// The C export's reference law keeps the car settings: for a PID and a fuzzy PID with a leak,
/// a clamp and a washout, `mrtune_outer` follows `Outer::step` over a biased, varying input
/// sequence: bit for bit for the PID, to 1e-12 for the fuzzy PID (whose C rule sum runs in
/// another order).
#[test]
fn the_c_reference_law_has_the_leak_clamp_and_washout() {
    let Some(cc) = super::common::cc() else {
        eprintln!("no C compiler: skipped");
        return;
    };
    let t = tempfile::tempdir().unwrap();
    for name in ["pid.json", "fuzzy_pid.json"] {
        let mut g: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(root().join("results/golden").join(name)).unwrap(),
        )
        .unwrap();
        let c = &mut g["controller_config"];
        c["integrator_leak_s"] = 0.3.into();
        c["integral_limit_m_s"] = 0.004.into();
        c["input_washout_s"] = 0.2.into();
        let gp = t.path().join(name);
        std::fs::write(&gp, serde_json::to_string(&g).unwrap()).unwrap();
        let cfg: ControllerConfig = serde_json::from_value(g["controller_config"].clone()).unwrap();
        let o = run(&["export", gp.to_str().unwrap(), "--format", "c"]);
        super::common::assert_ok(&o);
        std::fs::write(t.path().join("g.h"), &o.stdout).unwrap();
        let prog = r#"#include <stdio.h>
#include "g.h"
int main(void) {
    mrtune_outer_state st = {0};
    int k;
    for (k = 0; k < 3000; k++) {
        double acc = 0.02 + 0.03 * (double)(k % 200 - 100), vel = 0.0004 * (double)(k % 150 - 75);
        printf("%a\n", mrtune_outer(&st, acc, vel, 1e-3));
    }
    return 0;
}"#;
        let src = t.path().join("m.c");
        std::fs::write(&src, prog).unwrap();
        let exe = t.path().join("m");
        let b = std::process::Command::new(&cc)
            .args(["-std=c99", "-O0", "-ffp-contract=off", "-o"])
            .arg(&exe)
            .arg(&src)
            .arg("-lm")
            .current_dir(t.path())
            .output()
            .unwrap();
        assert!(b.status.success(), "{}", String::from_utf8_lossy(&b.stderr));
        let out = std::process::Command::new(&exe).output().unwrap();
        let c_lines: Vec<String> = String::from_utf8(out.stdout)
            .unwrap()
            .lines()
            .map(String::from)
            .collect();
        let law = cfg.outer(1.5);
        let mut st = mrtune::control::OuterState::default();
        let mut clamped = false;
        for (k, line) in c_lines.iter().enumerate() {
            // a triangle-ish wave in plain arithmetic, so C and Rust see the same bits
            let acc = 0.02 + 0.03 * ((k % 200) as f64 - 100.0);
            let vel = 0.0004 * ((k % 150) as f64 - 75.0);
            let s = mrtune::control::Signals {
                acc,
                vel,
                disp: 0.0,
                stiffness: 0.0,
                speed_hz: 0.0,
            };
            let mrtune::control::Command::Force(f) = law.step(&mut st, &s, 1e-3) else {
                unreachable!("a PID asks for a force")
            };
            clamped |= st.integral.abs() == 0.004;
            let c = f64::from_str_radix_hex(line);
            if name == "pid.json" {
                assert_eq!(
                    c.to_bits(),
                    f.to_bits(),
                    "{name} step {k}: C {line}, mrtune {f}"
                );
            } else {
                // the C Sugeno sum runs in another order (the export's documented 1e-15 level)
                let tol = 1e-12 * f.abs().max(1.0);
                assert!((c - f).abs() <= tol, "{name} step {k}: C {c}, mrtune {f}");
            }
        }
        assert_eq!(c_lines.len(), 3000);
        assert!(clamped, "{name}: the clamp was reached");
    }
}

/// `%a` output of C's printf back to an f64.
trait HexFloat {
    fn from_str_radix_hex(s: &str) -> f64;
}

impl HexFloat for f64 {
    fn from_str_radix_hex(s: &str) -> f64 {
        let (neg, s) = s.strip_prefix('-').map_or((false, s), |r| (true, r));
        let v = if s == "0x0p+0" {
            0.0
        } else {
            let s = s.strip_prefix("0x").expect("hex float");
            let (mant, exp) = s.split_once('p').expect("exponent");
            let (int, frac) = mant.split_once('.').unwrap_or((mant, ""));
            let mut m = u64::from_str_radix(int, 16).unwrap() as f64;
            let mut scale = 1.0 / 16.0;
            for ch in frac.chars() {
                m += ch.to_digit(16).unwrap() as f64 * scale;
                scale /= 16.0;
            }
            m * libm::pow(2.0, exp.parse::<f64>().unwrap())
        };
        if neg {
            -v
        } else {
            v
        }
    }
}
