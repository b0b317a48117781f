//! The batched step loop against the scalar one, bit for bit (issue 13).

use mrtune::config::{
    BalanceConfig, ControllerConfig, DamperModelConfig, FuzzyPidConfig, PidConfig, Placement,
    RigConfig, ScheduledConfig, SkyhookConfig,
};
use mrtune::control::ForcePi;
use mrtune::objective::{Evaluator, ObjectiveConfig};
use mrtune::sim::{DivergenceReason, Isa, LaneParams, MemoryTrace, RunResult, Scenario, Simulator};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn short_rig() -> RigConfig {
    let mut cfg = RigConfig::default();
    cfg.simulation.duration_s = 0.4;
    cfg.simulation.window_s = [0.1, 0.4];
    cfg
}

/// A random candidate of family `kind` (the tuning configs' bounds), and some that fail: a NaN
/// force-loop gain makes the state non-finite; a tight displacement bound (set by the caller)
/// stops the weakly damped ones.
fn random_lane(rng: &mut ChaCha8Rng, kind: &str, i_max: f64) -> LaneParams {
    let c = match kind {
        "pid" => ControllerConfig::Pid(PidConfig {
            kp: rng.gen_range(0.0..100.0),
            ki: 10.0 * libm::pow(2000.0, rng.gen::<f64>()),
            kd: rng.gen_range(0.0..0.2),
            integrator_leak_s: rng.gen_bool(0.3).then(|| rng.gen_range(0.05..2.0)),
            ..Default::default()
        }),
        "fuzzy-pid" => {
            let mut f = FuzzyPidConfig::default();
            f.kp_out = [0, 1, 2].map(|_| rng.gen_range(0.0..100.0));
            f.ki_out = [0, 1, 2].map(|_| rng.gen_range(0.0..10_000.0));
            f.kp_out.sort_by(f64::total_cmp);
            f.ki_out.sort_by(f64::total_cmp);
            f.accel_norm_m_s2 = 0.05 * libm::pow(400.0, rng.gen::<f64>());
            f.vel_norm_m_s = 0.0005 * libm::pow(300.0, rng.gen::<f64>());
            f.kd = rng.gen_range(0.0..0.05);
            // five sets in every lane (so that a batch packs its rule lookup), interior
            // centres moved now and then
            for b in [&mut f.accel_breakpoints, &mut f.vel_breakpoints] {
                if rng.gen_bool(0.5) {
                    for c in &mut b[1..4] {
                        *c = rng.gen_range(-0.9..0.9);
                    }
                    b.sort_by(f64::total_cmp);
                }
            }
            // tuned rule tables (configs/isolation_fuzzy_rules.toml's fuzzy-pid-rules family)
            if rng.gen_bool(0.3) {
                for rules in [&mut f.kp_rules, &mut f.ki_rules] {
                    for r in rules.iter_mut().flatten() {
                        *r = mrtune::config::Rule::Value(rng.gen_range(0.0..1.0));
                    }
                }
            }
            f.inputs = match rng.gen_range(0..4) {
                0 | 1 => mrtune::config::FuzzyInputs::Envelope,
                2 => mrtune::config::FuzzyInputs::EngineOrder,
                _ => mrtune::config::FuzzyInputs::Signed,
            };
            ControllerConfig::FuzzyPid(f)
        }
        "skyhook" => ControllerConfig::Skyhook(SkyhookConfig {
            c_sky_n_s_per_m: rng.gen_range(0.0..5000.0),
            mode: if rng.gen_bool(0.5) {
                mrtune::config::SkyhookMode::OnOff
            } else {
                mrtune::config::SkyhookMode::Continuous
            },
        }),
        "balance" => ControllerConfig::Balance(BalanceConfig {
            gain: rng.gen_range(0.0..2.0),
            ..Default::default()
        }),
        // every envelope input (the engine speed is configs/isolation_speed.toml's
        // speed-scheduled family), both outputs, with and without hysteresis
        "scheduled" => {
            let input = [
                mrtune::config::EnvelopeSignal::Accel,
                mrtune::config::EnvelopeSignal::Velocity,
                mrtune::config::EnvelopeSignal::Displacement,
                mrtune::config::EnvelopeSignal::Speed,
            ][rng.gen_range(0..4)];
            let scale = match input {
                mrtune::config::EnvelopeSignal::Accel => 1.0,
                mrtune::config::EnvelopeSignal::Velocity => 0.01,
                mrtune::config::EnvelopeSignal::Displacement => 1e-4,
                _ => 3.0,
            };
            let skyhook = rng.gen_bool(0.3);
            let top = if skyhook { 3000.0 } else { i_max };
            ControllerConfig::Scheduled(ScheduledConfig {
                input,
                output: if skyhook {
                    mrtune::config::ScheduleKind::Skyhook
                } else {
                    mrtune::config::ScheduleKind::Current
                },
                breakpoints: vec![
                    0.0,
                    scale * rng.gen_range(0.1..3.0),
                    scale * rng.gen_range(3.0..9.0),
                ],
                values: (0..3).map(|_| rng.gen_range(0.0..top)).collect(),
                hysteresis: if rng.gen_bool(0.5) {
                    scale * rng.gen_range(0.0..1.0)
                } else {
                    0.0
                },
                ..Default::default()
            })
        }
        _ => ControllerConfig::Constant {
            current_a: rng.gen_range(0.0..i_max),
        },
    };
    let nan = rng.gen_bool(0.12);
    LaneParams {
        outer: c.outer(i_max),
        force_pi: ForcePi {
            kp: if nan {
                f64::NAN
            } else {
                rng.gen_range(0.001..0.02)
            },
            ki: rng.gen_range(0.5..10.0),
            i_max,
        },
    }
}

/// Every bit of a run: the outcome and, for a finished or a stopped run, its whole trace.
fn bits(r: &RunResult, t: &MemoryTrace) -> Vec<u64> {
    let mut v: Vec<u64> = Vec::new();
    match r {
        Ok(m) => {
            // Debug of f64 is the shortest round-trip form: distinct bits print differently
            v.extend(format!("{m:?}").bytes().map(u64::from));
        }
        Err(d) => v.extend(format!("{d:?}").bytes().map(u64::from)),
    }
    for k in 0..t.t.len() {
        v.push(t.t[k].to_bits());
        v.extend(t.x[k].iter().chain(&t.acc[k]).map(|x| x.to_bits()));
        for sig in [
            &t.v[k],
            &t.f[k],
            &t.i[k],
            &t.i_cmd[k],
            &t.f_des[k],
            &t.ft[k],
        ] {
            v.extend(sig.iter().map(|x| x.to_bits()));
        }
        v.push(t.ft_total[k].to_bits());
        // what the law read at a control sample (the exported C law's inputs)
        match &t.read[k] {
            Some(r) => {
                v.push(1);
                let nd = t.v[k].len();
                for a in [&r.acc, &r.vel, &r.disp, &r.force] {
                    v.extend(a[..nd].iter().map(|x| x.to_bits()));
                }
                v.push(r.speed_hz.to_bits());
            }
            None => v.push(0),
        }
    }
    v
}

fn scalar(sim: &Simulator, sc: &mrtune::sim::Scenario, p: &LaneParams) -> Vec<u64> {
    let s = sim.with_lane(p);
    let mut t = MemoryTrace::default();
    let r = s.run_traced(sc, &mut s.workspace(), &mut t);
    bits(&r, &t)
}

/// Random candidates (finishing, stopped by the bound, non-finite) in random lane positions and
/// batch sizes 1 to 2L+1, for every controller family and every instruction-set copy this CPU
/// runs: each lane's outcome and trace equal the scalar run's bit for bit. The test also checks
/// that it saw every kind of outcome.
#[test]
fn every_lane_is_bit_identical_to_the_scalar_loop() {
    let mut rng = ChaCha8Rng::seed_from_u64(2026);
    let families = [
        "pid",
        "fuzzy-pid",
        "skyhook",
        "balance",
        "scheduled",
        "constant",
    ];
    let mut outcomes = [0usize; 3];
    let isas: Vec<Isa> = [Isa::Avx512, Isa::Avx2, Isa::Baseline]
        .into_iter()
        .filter(|i| i.available())
        .collect();
    for family in families {
        let mut cfg = short_rig();
        // a bound between the weakly and the strongly damped candidates' bounce at 10 Hz
        cfg.simulation.max_displacement_m = 3.0e-4;
        let sim = Simulator::from(&cfg);
        assert!(sim.batchable());
        for (round, &isa) in isas.iter().enumerate() {
            let sc = sim.scenario(if round % 2 == 0 { 10.0 } else { 5.0 });
            let l = isa.lanes();
            let mut sizes = vec![1, 2, 7, 8, 9, l - 1, l, l + 1, 2 * l + 1];
            sizes.sort_unstable();
            sizes.dedup();
            for n in sizes {
                let lanes: Vec<LaneParams> = (0..n)
                    .map(|_| {
                        // mostly this family, sometimes another one in the same batch
                        let f = if rng.gen_bool(0.2) {
                            families[rng.gen_range(0..families.len())]
                        } else {
                            family
                        };
                        random_lane(&mut rng, f, sim.i_max)
                    })
                    .collect();
                let mut sinks: Vec<MemoryTrace> = (0..n).map(|_| MemoryTrace::default()).collect();
                let got = sim.run_batch_traced(isa, &sc, &lanes, &mut sinks);
                assert_eq!(got.len(), n);
                for (k, p) in lanes.iter().enumerate() {
                    outcomes[match &got[k] {
                        Ok(_) => 0,
                        Err(d) if matches!(d.reason, DivergenceReason::NonFinite) => 1,
                        Err(_) => 2,
                    }] += 1;
                    assert!(
                        bits(&got[k], &sinks[k]) == scalar(&sim, &sc, p),
                        "{family}, {isa:?}, batch of {n}: lane {k} differs from the scalar loop \
                         ({:?})",
                        got[k].map(|_| ())
                    );
                }
            }
        }
    }
    assert!(
        outcomes.iter().all(|&c| c > 0),
        "finished / non-finite / bound: {outcomes:?}"
    );
}

/// A full 3 s thesis scenario in the fastest copy: the metrics of 2L+1 random `pid` and
/// `fuzzy-pid` candidates equal the scalar loop's.
#[test]
fn full_scenarios_agree_with_the_scalar_loop() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let sim = Simulator::from(&RigConfig::default());
    let sc = sim.scenario(10.0);
    let n = 2 * Isa::detect().lanes() + 1;
    for family in ["pid", "fuzzy-pid"] {
        let lanes: Vec<LaneParams> = (0..n)
            .map(|_| {
                let mut p = random_lane(&mut rng, family, sim.i_max);
                p.force_pi.kp = 0.01;
                p
            })
            .collect();
        assert_batch_is_scalar(&sim, &sc, &lanes, family);
    }
}

/// `run_batch` of `lanes` gives, lane by lane, what the scalar loop gives each (its `Debug`
/// text: metrics, or the divergence).
fn assert_batch_is_scalar(sim: &Simulator, sc: &Scenario, lanes: &[LaneParams], what: &str) {
    let got = sim.run_batch(sc, lanes);
    for (p, r) in lanes.iter().zip(&got) {
        let s = sim.with_lane(p);
        let want = s.run(sc, &mut s.workspace());
        assert_eq!(format!("{r:?}"), format!("{want:?}"), "{what}");
    }
}

/// Shapes outside the batched loop (a single damper, the hard-point and Bouc–Wen models, six
/// mounts) are reported as such and still give the scalar results through `run_batch`.
#[test]
fn other_shapes_take_the_scalar_loop_with_the_same_results() {
    let mut shapes: Vec<(&str, RigConfig)> = Vec::new();
    let mut c = short_rig();
    c.placement = Placement::Single {
        position_m: [0.05, -0.02],
        feedback: Default::default(),
    };
    shapes.push(("single damper", c));
    let mut c = short_rig();
    c.damper.model = DamperModelConfig::HardPoint(Default::default());
    shapes.push(("hard-point", c));
    let mut c = short_rig();
    c.damper.model = DamperModelConfig::BoucWen(Default::default());
    shapes.push(("bouc-wen", c));
    let mut c = short_rig();
    let m = c.plant.mounts[0].clone();
    c.plant.mounts.extend([m.clone(), m]);
    for (i, m) in c.plant.mounts.iter_mut().enumerate() {
        m.name = format!("m{i}");
    }
    shapes.push(("six mounts", c));
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for (name, cfg) in shapes {
        cfg.validate().unwrap();
        let sim = Simulator::from(&cfg);
        assert!(!sim.batchable(), "{name}");
        let sc = sim.scenario(10.0);
        let lanes: Vec<LaneParams> = (0..5)
            .map(|_| random_lane(&mut rng, "pid", sim.i_max))
            .collect();
        assert_batch_is_scalar(&sim, &sc, &lanes, name);
    }
}

/// The tuning path: `Evaluator::score_batch` gives the scores of `score`, candidate by
/// candidate, on the thesis objective, in any thread count.
/// A batch reads a scenario's excitation table only where it was made for that scenario, step
/// and length: a table for a shorter run, another speed or another step is ignored, and every
/// lane keeps the scalar loop's bits (and nothing panics).
#[test]
fn a_drive_table_is_read_only_where_it_fits() {
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let cfg = short_rig();
    let sim = Simulator::from(&cfg);
    let sc = sim.scenario(10.0);
    let lanes: Vec<LaneParams> = (0..9)
        .map(|_| random_lane(&mut rng, "pid", sim.i_max))
        .collect();
    let want: Vec<String> = lanes
        .iter()
        .map(|p| format!("{:?}", sim.with_lane(p).run(&sc, &mut sim.workspace())))
        .collect();
    let all = mrtune::sim::MetricSet::ALL;
    let got = |table: Option<&mrtune::sim::DriveTable>| -> Vec<String> {
        sim.run_batch_for(&sc, &lanes, all, table)
            .iter()
            .map(|r| format!("{r:?}"))
            .collect()
    };
    let mut short = cfg.clone();
    short.simulation.duration_s *= 0.5;
    let mut fine = cfg.clone();
    fine.simulation.dt_s *= 0.5;
    let tables = [
        (sim.drive_table(&sc), "its own table"),
        (sim.drive_table(&sim.scenario(5.0)), "another speed's"),
        (Simulator::from(&short).drive_table(&sc), "a shorter run's"),
        (Simulator::from(&fine).drive_table(&sc), "another step's"),
    ];
    for (table, what) in &tables {
        assert!(table.is_some(), "{what}: a table is made");
        assert_eq!(got(table.as_ref()), want, "{what}");
    }
}

/// A PID in configs/pid.toml's bounds.
fn random_pid(rng: &mut ChaCha8Rng) -> ControllerConfig {
    ControllerConfig::Pid(PidConfig {
        kp: rng.gen_range(0.0..100.0),
        ki: rng.gen_range(10.0..20000.0),
        kd: rng.gen_range(0.0..0.2),
        ..Default::default()
    })
}

#[test]
fn score_batch_equals_score_on_every_candidate() {
    let objective =
        ObjectiveConfig::from_toml(include_str!("../../objectives/thesis_rms_peak.toml")).unwrap();
    let mut rig = RigConfig::default();
    rig.simulation.duration_s = 1.0;
    rig.simulation.window_s = [0.3, 1.0];
    let ev = Evaluator::new(&rig, &objective).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let ft = rig.force_tracking;
    let cands: Vec<(ControllerConfig, _)> = (0..11)
        .map(|k| {
            let c = if k % 3 == 0 {
                ControllerConfig::PassiveOn
            } else {
                random_pid(&mut rng)
            };
            (c, ft)
        })
        .collect();
    let want: Vec<String> = cands
        .iter()
        .map(|(c, ft)| format!("{:?}", ev.score(c, ft)))
        .collect();
    for threads in [1, 2, 3] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let got: Vec<String> = pool
            .install(|| ev.score_batch(&cands))
            .iter()
            .map(|s| format!("{s:?}"))
            .collect();
        assert_eq!(got, want, "{threads} threads");
    }
}

/// A problem that hides `TuningProblem::evaluate_batch`, so the engine scores one genome at a
/// time in the scalar loop (the trait's default batch).
struct OneAtATime<'a>(&'a mrtune::objective::TuningProblem);

impl mrtune::ga::Problem for OneAtATime<'_> {
    fn genes(&self) -> &mrtune::ga::GeneSet {
        self.0.genes()
    }
    fn evaluate(&self, genome: &[f64]) -> mrtune::ga::Evaluation {
        self.0.evaluate(genome)
    }
    fn fingerprint(&self) -> String {
        self.0.fingerprint()
    }
}

/// The whole tuning run of `configs/quick.toml` (population 16: two full batches of 8 per
/// scenario, or four of 4) ends with the same history and best genome, bit for bit, whether the
/// engine scores the generation in lane batches or one genome at a time.
/// The tuning path accumulates only the metrics the score reads: its costs, violations,
/// objectives and report lines equal the full score's, bit for bit, on an objective with no
/// optional term, one weighting the transmitted force, one bounding the tracking error and
/// one with a transmitted-force Pareto term;
/// a metric it leaves out reads 0, and one a term needs is kept.
#[test]
fn the_tuning_path_sums_only_what_the_score_reads() {
    let mut rig = RigConfig::default();
    rig.simulation.duration_s = 0.6;
    rig.simulation.window_s = [0.2, 0.6];
    let ft = rig.force_tracking;
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    // whole batches (16, 8 or 4 lanes), so that no lone lane takes the scalar loop
    let cands: Vec<(ControllerConfig, _)> = (0..16).map(|_| (random_pid(&mut rng), ft)).collect();
    let base = include_str!("../../objectives/thesis_rms_peak.toml");
    let transmitted = base.replace("current = 0.2", "current = 0.2\ntransmitted_rms = 0.5");
    let tracking = base.replace(
        "no_worse_than_passive = true",
        "no_worse_than_passive = true\nmax_force_tracking_rms_n = 5.0",
    );
    let pareto = format!(
        "{base}\n[pareto]\nterms = [\"rms_ratio\", \"transmitted_rms_ratio\"]\nreference = [1.5, 1.5]\n"
    );
    let labels = ["none", "transmitted", "tracking", "pareto"];
    let texts = [base.to_string(), transmitted, tracking, pareto];
    for (text, label) in texts.iter().zip(labels) {
        let objective = ObjectiveConfig::from_toml(text).unwrap();
        let ev = Evaluator::new(&rig, &objective).unwrap();
        let needs = ev.scored_metrics();
        assert_eq!(
            (needs.transmitted, needs.tracking),
            (
                label == "transmitted" || label == "pareto",
                label == "tracking"
            ),
            "{label}"
        );
        let full = ev.score_batch(&cands);
        let lean = ev.score_batch_for_tuning(&cands, None).unwrap();
        let names = ev.labels();
        for (f, l) in full.iter().zip(&lean) {
            assert_eq!(f.cost.to_bits(), l.cost.to_bits(), "{label}");
            assert_eq!(f.violation.to_bits(), l.violation.to_bits(), "{label}");
            assert_eq!(f.scenario_costs, l.scenario_costs, "{label}");
            assert_eq!(f.objectives, l.objectives, "{label}");
            let (rf, rl) = (
                mrtune::objective::report_of(f, &names),
                mrtune::objective::report_of(l, &names),
            );
            assert_eq!(format!("{rf:?}"), format!("{rl:?}"), "{label}");
            for (a, b) in f.reports.iter().zip(&l.reports) {
                let (ta, tb) = (a.transmitted_force_rms_n, b.transmitted_force_rms_n);
                assert!(ta > 0.0, "{label}: the full score has a transmitted force");
                if needs.transmitted {
                    assert_eq!(ta.to_bits(), tb.to_bits(), "{label}");
                } else {
                    assert_eq!(tb, 0.0, "{label}: left out, so 0");
                }
                let (ea, eb) = (a.force_tracking_rms_n, b.force_tracking_rms_n);
                assert!(ea > 0.0, "{label}: the full score has a tracking error");
                if needs.tracking {
                    assert_eq!(ea.to_bits(), eb.to_bits(), "{label}");
                } else {
                    assert_eq!(eb, 0.0, "{label}: left out, so 0");
                }
            }
        }
    }
}

#[test]
fn a_tuning_run_is_the_same_batched_or_one_at_a_time() {
    use mrtune::ga::{Engine, Problem};
    let dir = tempfile::tempdir().unwrap();
    let cfg = super::common::quick_no_plots(dir.path());
    let out = dir.path().join("out");
    let o = super::common::tune(&cfg, &out);
    assert!(o.status.success(), "{}", super::cli::stderr(&o));
    let text = std::fs::read_to_string(out.join("config.resolved.toml")).unwrap();
    let run = mrtune::objective::run::ResolvedRun::from_toml(&text).unwrap();
    let problem = run.problem().unwrap();
    let engine = |p: &dyn Problem| {
        let mut e = Engine::new(run.ga.clone(), p.genes().clone(), run.seed, &[]).unwrap();
        e.run(p, &mut mrtune::ga::Quiet, None);
        e
    };
    let batched = engine(&problem);
    let single = engine(&OneAtATime(&problem));
    assert!(!batched.state.history.is_empty());
    assert_eq!(
        super::ga::history_bits(&batched),
        super::ga::history_bits(&single)
    );
    let best = |e: &Engine| {
        e.best()
            .unwrap()
            .genes
            .iter()
            .map(|x| x.to_bits())
            .collect::<Vec<_>>()
    };
    assert_eq!(best(&batched), best(&single));
}
