//! Simulator against trusted answers (spec §3–§6).

use mrtune::config::{BranchKind, DamperModelConfig, FuzzyPidConfig, PidConfig, SkyhookConfig};
use mrtune::config::{ControllerConfig, Placement, RigConfig};
use mrtune::control::ForcePi;
use mrtune::model::{BranchMode, DamperModel, Held};
use mrtune::sim::tracking::{track, Waveform};
use mrtune::sim::{reduction_pct, DivergenceReason, MemoryTrace, Simulator};
use proptest::prelude::*;

fn rig() -> RigConfig {
    RigConfig::default()
}

/// Spec §5 closed-form passive steady state; RK4 at dt = 1e-4 over (1, 3] s must agree to 0.1 %.
#[test]
fn passive_rms_matches_closed_form_steady_state() {
    let sim = Simulator::from(&rig()).passive();
    let mut ws = sim.workspace();
    let want = [
        (5.0, [0.3330, 0.4668, 0.7398]),
        (10.0, [2.6881, 9.9095, 8.9524]),
    ];
    for (f, rms) in want {
        let m = sim.run(&sim.scenario(f), &mut ws).unwrap();
        for d in 0..3 {
            let rel = (m.rms[d] - rms[d]).abs() / rms[d];
            // printed oracle has 4 significant digits (±0.015 %) + 0.1 % simulation tolerance
            assert!(
                rel < 1e-3 + 2e-4,
                "f={f} dof={d}: {} vs {}",
                m.rms[d],
                rms[d]
            );
        }
    }
}

fn with_branch(mut cfg: RigConfig, b: BranchKind) -> RigConfig {
    if let DamperModelConfig::Polynomial(p) = &mut cfg.damper.model {
        p.branch = b;
    }
    cfg
}

/// Spec §3.1.6 reference table [R] (constant current, % RMS reduction, printed as integers):
/// agreement within 1 percentage point (rounding of the printed table plus the reference's
/// stated < 0.1 % step error).
#[test]
fn constant_current_reductions_match_spec_3_1_6() {
    #[rustfmt::skip]
    let table = [
        (BranchKind::Tanh, [[45.0, 37.0, 41.0], [85.0, 81.0, 83.0], [29.0, 61.0, 42.0], [85.0, 92.0, 88.0]]),
        (BranchKind::Mean, [[40.0, 31.0, 35.0], [85.0, 81.0, 83.0], [37.0, 62.0, 46.0], [85.0, 93.0, 88.0]]),
    ];
    for (mode, rows) in table {
        let base = Simulator::from(&with_branch(rig(), mode));
        let pas = base.passive();
        let mut wp = pas.workspace();
        let cases = [
            (5.0, ControllerConfig::PassiveOff),
            (5.0, ControllerConfig::PassiveOn),
            (10.0, ControllerConfig::PassiveOff),
            (10.0, ControllerConfig::PassiveOn),
        ];
        for ((f, c), want) in cases.iter().zip(rows) {
            let s = base.with_outer(c.outer(base.i_max));
            let mut ws = s.workspace();
            let p = pas.run(&pas.scenario(*f), &mut wp).unwrap();
            let m = s.run(&s.scenario(*f), &mut ws).unwrap();
            let r = reduction_pct(&p.rms, &m.rms);
            for d in 0..3 {
                assert!(
                    (r[d] - want[d]).abs() <= 1.0,
                    "{mode:?} {f} Hz {} dof {d}: {} vs {}",
                    c.name(),
                    r[d],
                    want[d]
                );
            }
        }
    }
}

/// Spec §4.2 force-tracking reference [R], default gains and coil lag, v = 0.1 sin(2πt):
/// saw-tooth 10.2 N and square 15.3 N within 1 % (printed to 3 digits); sine 0.64 N within 5 %
/// (the reference does not state its window; ours is (1, 3] s).
#[test]
fn force_tracking_matches_spec_4_2() {
    let cfg = rig();
    let d = DamperModel::from(&cfg.damper.model);
    let pi = ForcePi {
        kp: 0.005,
        ki: 5.0,
        i_max: 1.5,
    };
    for (wf, want, tol) in [
        (Waveform::Sine, 0.64, 0.05),
        (Waveform::SawTooth, 10.2, 0.01),
        (Waveform::Square, 15.3, 0.01),
    ] {
        let r = track(
            &d,
            cfg.damper.model.branch_mode(),
            pi,
            190.0,
            wf,
            0.1,
            1.0,
            60.0,
            1e-4,
            3.0,
            [1.0, 3.0],
        );
        assert!(
            (r.rms_error_n - want).abs() <= tol * want,
            "{wf:?}: {} vs {want}",
            r.rms_error_n
        );
    }
}

/// Spec §6.1 step study: halving dt changes the PID RMS values by well under the reference's
/// 0.1 % at dt = 1e-4 (here: dt = 1e-4 against 5e-5).
#[test]
fn pid_rms_converges_in_dt() {
    let mut cfg = rig();
    let a = Simulator::from(&cfg);
    cfg.simulation.dt_s = 5e-5;
    let b = Simulator::from(&cfg);
    for f in [5.0, 10.0] {
        let ma = a.run(&a.scenario(f), &mut a.workspace()).unwrap();
        let mb = b.run(&b.scenario(f), &mut b.workspace()).unwrap();
        for d in 0..3 {
            let rel = (ma.rms[d] - mb.rms[d]).abs() / mb.rms[d];
            assert!(rel < 1e-3, "f={f} dof={d} rel={rel}");
        }
    }
}

/// Passive rig energy balance: W_in = ∫ F_genᵀ q̇ dt = ∫ q̇ᵀ C q̇ dt + E(T). Trapezoid
/// quadrature on the 1e-4 s trace has relative error ~(ω dt)²/12 ≈ 3e-6; tolerance 1e-4.
#[test]
fn passive_energy_balance_holds() {
    let sim = Simulator::from(&rig()).passive();
    for f in [5.0, 10.0] {
        let sc = sim.scenario(f);
        let mut tr = MemoryTrace::default();
        sim.run_traced(&sc, &mut sim.workspace(), &mut tr).unwrap();
        let p = &sim.plant;
        let power = |k: usize| {
            let t = tr.t[k];
            let (fv, fh) = sc.excitation.force(t);
            let g = p.generalised_excitation(fv, fh);
            let x = &tr.x[k];
            let pin = g[0] * x[3] + g[1] * x[4] + g[2] * x[5];
            (pin, p.dissipated_power(&p.c_passive, &x[3..6]))
        };
        let (mut w, mut dis) = (0.0, 0.0);
        let dt = sim.sim.dt_s;
        let (mut prev_in, mut prev_d) = (0.0, 0.0); // at rest at t = 0
        for k in 0..tr.t.len() {
            let (pi, pd) = power(k);
            w += 0.5 * dt * (pi + prev_in);
            dis += 0.5 * dt * (pd + prev_d);
            prev_in = pi;
            prev_d = pd;
        }
        let last = tr.x.last().unwrap();
        let e = p.stored_energy(&last[0..3], &last[3..6]);
        let rel = (w - dis - e).abs() / w.abs();
        assert!(rel < 1e-4, "f={f}: W={w} D={dis} E={e} rel={rel}");
    }
}

/// Spec §2.6: one damper at the COG moves only bounce; pitch and roll are bit-identical to
/// passive in the symmetric layout.
#[test]
fn single_damper_at_cog_leaves_pitch_and_roll_passive() {
    let mut cfg = rig();
    cfg.placement = Placement::Single {
        position_m: [0.0, 0.0],
        feedback: Default::default(),
    };
    let s = Simulator::from(&cfg);
    let p = s.passive();
    for f in [5.0, 10.0] {
        let m = s.run(&s.scenario(f), &mut s.workspace()).unwrap();
        let q = p.run(&p.scenario(f), &mut p.workspace()).unwrap();
        assert_eq!(m.rms[1..], q.rms[1..]);
        assert_eq!(m.peak[1..], q.peak[1..]);
        assert!(
            (m.rms[0] - q.rms[0]).abs() > 1e-3 * q.rms[0],
            "bounce must change"
        );
    }
}

/// Spec §6.3 #4: whatever the controller, a damper never does active work beyond the
/// hysteresis offset: F·v < 0 only where |F| ≤ max |F(v = 0)| over the current range.
#[test]
fn no_controller_makes_a_damper_active() {
    let cfg = rig();
    let base = Simulator::from(&cfg);
    let offset = base.damper.hysteresis_offset(base.i_max);
    let ctrls = [
        ControllerConfig::PassiveOn,
        ControllerConfig::Pid(PidConfig {
            kp: 30.0,
            ki: 5000.0,
            kd: 0.05,
            ..Default::default()
        }),
        ControllerConfig::FuzzyPid(FuzzyPidConfig::default()),
        ControllerConfig::Skyhook(SkyhookConfig::default()),
    ];
    for c in &ctrls {
        let s = base.with_outer(c.outer(base.i_max));
        for f in [5.0, 10.0] {
            let mut tr = MemoryTrace::default();
            s.run_traced(&s.scenario(f), &mut s.workspace(), &mut tr)
                .unwrap();
            for k in 0..tr.t.len() {
                for d in 0..tr.f[k].len() {
                    let (fo, v) = (tr.f[k][d], tr.v[k][d]);
                    assert!(
                        fo * v >= 0.0 || fo.abs() <= offset + 1e-9,
                        "{} t={} F={fo} v={v}",
                        c.name(),
                        tr.t[k]
                    );
                }
            }
        }
    }
}

/// A run pushed beyond the displacement bound comes back as a typed divergence.
#[test]
fn huge_unbalance_is_reported_as_divergence() {
    let mut cfg = rig();
    cfg.plant.eccentricity_m = 500.0;
    let s = Simulator::from(&cfg);
    let e = s.run(&s.scenario(10.0), &mut s.workspace()).unwrap_err();
    assert!(
        matches!(e.reason, DivergenceReason::Displacement { .. }),
        "{e}"
    );
    assert!(e.t > 0.0 && e.t < 3.0);
}

/// The stiff Bouc–Wen model at a too-large step overflows; that is data, not a panic.
#[test]
fn stiff_bouc_wen_at_large_step_is_infeasible_not_a_panic() {
    let mut cfg = rig();
    cfg.damper.model = DamperModelConfig::BoucWen(Default::default());
    cfg.controller = ControllerConfig::PassiveOn;
    cfg.simulation.dt_s = 5e-3;
    let s = Simulator::from(&cfg);
    assert!(s.run(&s.scenario(10.0), &mut s.workspace()).is_err());
}

/// The scaled Spencer model is the reference the polynomial was fitted to (spec §3.1.4): at the
/// 8 mm / 3 Hz velocity peak its force must be within 10 % of the polynomial's mean curve.
#[test]
fn scaled_bouc_wen_agrees_with_polynomial_at_velocity_peak() {
    let bw = DamperModel::from(&DamperModelConfig::BoucWen(Default::default()));
    let poly = DamperModel::from(&rig().damper.model);
    let (amp, f, dt) = (0.008, 3.0, 1e-5);
    let w = 2.0 * std::f64::consts::PI * f;
    for i in [0.0, 0.75, 1.5] {
        let mut h = Held::default();
        bw.hold(i, &mut h);
        let mut y = [0.0_f64; 2];
        let n = (3.0 / f / dt).round() as usize; // v = amp·w·cos(wt) peaks at t = 3/f, start of the 4th cycle
        for k in 0..n {
            let t = k as f64 * dt;
            let dfun = |tt: f64, s: &[f64; 2]| {
                let mut d = [0.0; 2];
                bw.internal_derivatives(
                    &h,
                    amp * (w * tt).sin(),
                    amp * w * (w * tt).cos(),
                    s,
                    &mut d,
                );
                d
            };
            let k1 = dfun(t, &y);
            let k2 = dfun(
                t + dt / 2.0,
                &[y[0] + dt / 2.0 * k1[0], y[1] + dt / 2.0 * k1[1]],
            );
            let k3 = dfun(
                t + dt / 2.0,
                &[y[0] + dt / 2.0 * k2[0], y[1] + dt / 2.0 * k2[1]],
            );
            let k4 = dfun(t + dt, &[y[0] + dt * k3[0], y[1] + dt * k3[1]]);
            for j in 0..2 {
                y[j] += dt / 6.0 * (k1[j] + 2.0 * (k2[j] + k3[j]) + k4[j]);
            }
        }
        let t = n as f64 * dt;
        let fb = bw
            .force(&h, amp * (w * t).sin(), amp * w * (w * t).cos(), 0.0, &y)
            .abs();
        let fp = poly.force_at(i, 0.0, amp * w, 0.0, &[]).abs();
        assert!(
            (fb - fp).abs() <= 0.1 * fp,
            "I={i}: Bouc-Wen {fb} N vs polynomial {fp} N"
        );
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]
    /// Random gains within wide bounds never panic; every outcome is metrics or a divergence.
    #[test]
    fn random_gains_never_panic(kp in 0.0..1e4f64, ki in 0.0..1e6f64, kd in 0.0..10.0f64,
                                kpf in 0.0..1.0f64, kif in 0.0..1e3f64, fuzzy in any::<bool>(), f in 1.0..30.0f64) {
        let mut cfg = rig();
        cfg.simulation.duration_s = 0.3;
        cfg.simulation.window_s = [0.1, 0.3];
        cfg.force_tracking.kp_a_per_n = kpf;
        cfg.force_tracking.ki_a_per_n_s = kif;
        cfg.controller = if fuzzy {
            let mut z = FuzzyPidConfig::default();
            z.kp_out = [kp * 0.1, kp * 0.5, kp];
            z.ki_out = [ki * 0.1, ki * 0.5, ki];
            z.kd = kd;
            ControllerConfig::FuzzyPid(z)
        } else {
            ControllerConfig::Pid(PidConfig { kp, ki, kd, ..Default::default() })
        };
        cfg.validate().unwrap();
        let s = Simulator::from(&cfg);
        match s.run(&s.scenario(f), &mut s.workspace()) {
            Ok(m) => {
                prop_assert!(m.rms.iter().all(|x| x.is_finite()));
                prop_assert!(m.max_current_a <= 1.5);
            }
            Err(d) => prop_assert!(d.t > 0.0),
        }
    }
}

#[test]
fn hard_branch_mode_runs() {
    let s = Simulator::from(&with_branch(rig(), BranchKind::Hard));
    assert!(matches!(s.branch, BranchMode::Hard { .. }));
    s.run(&s.scenario(5.0), &mut s.workspace()).unwrap();
}

/// Every shape of the step loop (no damper, the four-damper default, one damper, internal
/// Bouc–Wen states, the hard-point table, hard branches) gives the same bits in the copy
/// compiled for the CPU's extensions (AVX2 where present) and in the baseline x86-64
/// build, signal by signal over the whole run. Exact equality: both copies must perform the
/// same IEEE-754 operations in the same order. On a CPU without the extensions both calls run
/// the baseline and the test still checks that the trace is repeatable.
#[test]
fn instruction_set_copies_of_the_step_loop_agree_bit_for_bit() {
    let pid = ControllerConfig::Pid(PidConfig {
        kp: 20.0,
        ki: 2500.0,
        kd: 0.01,
        ..Default::default()
    });
    let mut cases: Vec<(&str, RigConfig)> = Vec::new();
    let mut c = rig();
    c.controller = ControllerConfig::Passive;
    cases.push(("passive", c));
    let mut c = rig();
    c.controller = pid.clone();
    cases.push(("pid", c));
    let mut c = rig();
    c.controller = ControllerConfig::FuzzyPid(FuzzyPidConfig::default());
    cases.push(("fuzzy-pid", c));
    let mut c = rig();
    c.controller = ControllerConfig::Skyhook(SkyhookConfig::default());
    c.placement = Placement::Single {
        position_m: [0.05, -0.02],
        feedback: Default::default(),
    };
    cases.push(("skyhook, one damper", c));
    let mut c = rig();
    c.controller = pid.clone();
    c.damper.model = DamperModelConfig::BoucWen(Default::default());
    cases.push(("bouc-wen", c));
    let mut c = rig();
    c.controller = pid.clone();
    c.damper.model = DamperModelConfig::HardPoint(Default::default());
    cases.push(("hard-point", c));
    let mut c = with_branch(rig(), BranchKind::Hard);
    c.controller = pid;
    cases.push(("hard branch", c));
    for (name, mut cfg) in cases {
        cfg.simulation.duration_s = 0.5;
        cfg.simulation.window_s = [0.1, 0.5];
        let s = Simulator::from(&cfg);
        let sc = s.scenario(10.0);
        let (mut a, mut b) = (MemoryTrace::default(), MemoryTrace::default());
        let ma = s.run_traced(&sc, &mut s.workspace(), &mut a).unwrap();
        let mb = s
            .run_traced_baseline(&sc, &mut s.workspace(), &mut b)
            .unwrap();
        let bits = |t: &MemoryTrace, m: &mrtune::sim::Metrics| -> Vec<u64> {
            let mut v: Vec<u64> = Vec::new();
            for k in 0..t.t.len() {
                v.extend(t.x[k].iter().chain(&t.acc[k]).map(|x| x.to_bits()));
                for sig in [&t.v[k], &t.f[k], &t.i[k], &t.f_des[k]] {
                    v.extend(sig.iter().map(|x| x.to_bits()));
                }
            }
            v.extend(m.rms.iter().chain(&m.peak).map(|x| x.to_bits()));
            v.push(m.force_tracking_rms_n.to_bits());
            v.push(m.mean_current_a.to_bits());
            v
        };
        assert_eq!(a.t.len(), 5000, "{name}");
        assert!(bits(&a, &ma) == bits(&b, &mb), "{name}: the copies differ");
    }
}
