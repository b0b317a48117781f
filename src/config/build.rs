//! From the validated configs to the runtime physics, the way ripgrep turns its arguments
//! into settings: every conversion lives here, on the config side, so that `model/`,
//! `control/` and `sim/` never name a serde type of this module (tests/it/layers.rs checks).
//! The physics' own settings (`SimulationConfig`, `SensorsConfig`, `ShaftAxis`) carry their
//! serde derive where they are defined, and this module re-exports them.

use super::*;
use crate::control::fuzzy::MAX_SETS;
use crate::control::scheduled::{EnvelopeInput, ScheduleOutput, MAX_BREAKPOINTS};
use crate::control::{Balance, ForcePi, FuzzyScheduler, Outer, Scheduled};
use crate::model::damper::{BoucWen, HardPoint, Polynomial, MAX_COEFFS};
use crate::model::{DamperModel, Mount, Plant, Unbalance};
use crate::sim::{Layout, Parts, Simulator};

impl From<&RigConfig> for Simulator {
    /// The simulator of a validated rig with its configured controller.
    fn from(cfg: &RigConfig) -> Self {
        let i_max = cfg.damper.i_max_a;
        Simulator::new(Parts {
            plant: Plant::from(&cfg.plant),
            damper: DamperModel::from(&cfg.damper.model),
            branch: cfg.damper.model.branch_mode(),
            layout: match cfg.placement {
                Placement::PerMount => Layout::PerMount,
                Placement::Single {
                    position_m,
                    feedback,
                } => Layout::Single {
                    position: position_m,
                    body_feedback: feedback == Feedback::Body,
                },
            },
            outer: cfg.controller.outer(i_max),
            force_pi: ForcePi {
                kp: cfg.force_tracking.kp_a_per_n,
                ki: cfg.force_tracking.ki_a_per_n_s,
                i_max,
            },
            coil_rate: cfg.damper.coil_lag_per_s,
            sim: cfg.simulation,
            frequencies: cfg.excitation.frequencies(),
            run_up: cfg.excitation.run_up.map(|r| (r.from_hz, r.ramp_s)),
            sensors: cfg.sensors,
            slew: cfg.damper.slew_limit_a_per_s.unwrap_or(f64::INFINITY),
            replace_passive_damping: cfg.plant.replace_passive_damping,
        })
    }
}

impl From<&PlantConfig> for Plant {
    fn from(cfg: &PlantConfig) -> Self {
        let mounts = cfg
            .mounts
            .iter()
            .map(|m| Mount {
                name: m.name.clone(),
                x: m.position_m[0],
                y: m.position_m[1],
                k: m.stiffness_n_per_m,
                c: m.damping_n_s_per_m,
            })
            .collect();
        Plant::new(
            mounts,
            [
                cfg.engine_mass_kg + cfg.unbalance_mass_kg,
                cfg.pitch_inertia_kg_m2,
                cfg.roll_inertia_kg_m2,
            ],
            Unbalance {
                offset: cfg.unbalance_offset_m,
                moment: cfg.unbalance_mass_kg * cfg.eccentricity_m,
                shaft_height: cfg.shaft_height_m,
                shaft_axis: cfg.shaft_axis,
            },
            cfg.replace_passive_damping,
        )
    }
}

impl From<&DamperModelConfig> for DamperModel {
    fn from(cfg: &DamperModelConfig) -> Self {
        match cfg {
            DamperModelConfig::Polynomial(p) => DamperModel::Polynomial(p.into()),
            DamperModelConfig::HardPoint(h) => DamperModel::HardPoint(h.into()),
            DamperModelConfig::BoucWen(b) => DamperModel::BoucWen(b.into()),
        }
    }
}

impl From<&PolynomialConfig> for Polynomial {
    fn from(c: &PolynomialConfig) -> Self {
        let n = c.pos_b.len();
        let mut p = Polynomial {
            n,
            pos_b: [0.0; MAX_COEFFS],
            pos_c: [0.0; MAX_COEFFS],
            neg_b: [0.0; MAX_COEFFS],
            neg_c: [0.0; MAX_COEFFS],
            v_lim: c.v_lim_m_s,
            c_post: c.c_post,
            antisymmetric: false,
        };
        for i in 0..n {
            p.pos_b[i] = c.pos_b[i];
            p.pos_c[i] = c.pos_c[i];
            // F_neg(v) = −F_pos(−v)  ⇔  a_i^neg = (−1)^(i+1) a_i^pos, unless given explicitly.
            let sign = if i % 2 == 0 { -1.0 } else { 1.0 };
            p.neg_b[i] = c.neg_b.as_ref().map_or(sign * c.pos_b[i], |v| v[i]);
            p.neg_c[i] = c.neg_c.as_ref().map_or(sign * c.pos_c[i], |v| v[i]);
        }
        p.antisymmetric = (0..n).all(|i| {
            let sign = if i % 2 == 0 { -1.0 } else { 1.0 };
            p.neg_b[i] == sign * p.pos_b[i] && p.neg_c[i] == sign * p.pos_c[i]
        });
        p
    }
}

impl From<&HardPointConfig> for HardPoint {
    fn from(c: &HardPointConfig) -> Self {
        let neg = c.neg_forces_n.clone().unwrap_or_else(|| {
            // F_neg(v) = −F_pos(−v): mirror each row; requires a symmetric velocity grid,
            // which validation checks.
            c.pos_forces_n
                .iter()
                .map(|row| row.iter().rev().map(|f| -f).collect())
                .collect()
        });
        HardPoint {
            velocities: c.velocities_m_s.clone(),
            currents: c.currents_a.clone(),
            pos: c.pos_forces_n.concat(),
            neg: neg.concat(),
            c_post: c.c_post,
        }
    }
}

impl From<&BoucWenConfig> for BoucWen {
    fn from(c: &BoucWenConfig) -> Self {
        let s = c.force_scale;
        BoucWen {
            c0a: s * c.c0a,
            c0b: s * c.c0b,
            k0: s * c.k0,
            c1a: s * c.c1a,
            c1b: s * c.c1b,
            k1: s * c.k1,
            alpha_a: s * c.alpha_a,
            alpha_b: s * c.alpha_b,
            gamma: c.gamma,
            beta: c.beta,
            a: c.a,
            n: c.n,
            volts_per_amp: c.volts_per_amp,
            kz: {
                let g = c.gamma + c.beta.abs();
                if g > 0.0 && c.a > 0.0 {
                    c.n * g * libm::pow(c.a / g, (c.n - 1.0) / c.n)
                } else {
                    c.a.abs()
                }
            },
        }
    }
}

impl From<&FuzzyPidConfig> for FuzzyScheduler {
    /// The scheduler of a validated fuzzy PID, with each rule's label mapped to its gain.
    fn from(cfg: &FuzzyPidConfig) -> Self {
        let mut kp = [[0.0; MAX_SETS]; MAX_SETS];
        let mut ki = [[0.0; MAX_SETS]; MAX_SETS];
        let (na, nv) = (cfg.accel_breakpoints.len(), cfg.vel_breakpoints.len());
        for j in 0..na.min(MAX_SETS) {
            for k in 0..nv.min(MAX_SETS) {
                kp[j][k] = cfg.kp_rules[j][k].output(&cfg.kp_out);
                ki[j][k] = cfg.ki_rules[j][k].output(&cfg.ki_out);
            }
        }
        FuzzyScheduler::new(
            [cfg.accel_norm_m_s2, cfg.vel_norm_m_s],
            &cfg.accel_breakpoints,
            &cfg.vel_breakpoints,
            &kp,
            &ki,
        )
    }
}

impl ControllerConfig {
    /// The runtime law of a validated controller, on a coil of at most `i_max` \[A\].
    pub fn outer(&self, i_max: f64) -> Outer {
        match self {
            ControllerConfig::Passive => Outer::Passive,
            ControllerConfig::PassiveOff => Outer::Current(0.0),
            ControllerConfig::PassiveOn => Outer::Current(i_max),
            ControllerConfig::Constant { current_a } => Outer::Current(current_a.min(i_max)),
            ControllerConfig::Pid(p) => Outer::Pid {
                kp: p.kp,
                ki: p.ki,
                kd: p.kd,
                tau_d: p.derivative_filter_s,
                leak: p.integrator_leak_s.map_or(0.0, |t| 1.0 / t),
                limit: p.integral_limit_m_s.unwrap_or(f64::INFINITY),
                washout: p.input_washout_s.unwrap_or(0.0),
            },
            ControllerConfig::FuzzyPid(f) => Outer::FuzzyPid {
                sched: FuzzyScheduler::from(f),
                kd: f.kd,
                tau_d: f.derivative_filter_s,
                leak: f.integrator_leak_s.map_or(0.0, |t| 1.0 / t),
                limit: f.integral_limit_m_s.unwrap_or(f64::INFINITY),
                washout: f.input_washout_s.unwrap_or(0.0),
                envelope_tau: match f.inputs {
                    FuzzyInputs::Envelope => f.envelope_tau_s,
                    _ => 0.0,
                },
                order_tau: match f.inputs {
                    FuzzyInputs::EngineOrder => f.envelope_tau_s,
                    _ => 0.0,
                },
            },
            ControllerConfig::Skyhook(s) => Outer::Skyhook {
                c_sky: s.c_sky_n_s_per_m,
                on_off: s.mode == SkyhookMode::OnOff,
                i_max,
            },
            ControllerConfig::Balance(b) => Outer::Balance(Balance {
                gain: b.gain,
                on_off: b.mode == BalanceMode::OnOff,
                i_max,
            }),
            ControllerConfig::Scheduled(c) => {
                let n = c.breakpoints.len().min(MAX_BREAKPOINTS);
                let mut s = Scheduled {
                    input: match c.input {
                        EnvelopeSignal::Accel => EnvelopeInput::Accel,
                        EnvelopeSignal::Velocity => EnvelopeInput::Velocity,
                        EnvelopeSignal::Displacement => EnvelopeInput::Displacement,
                        EnvelopeSignal::Speed => EnvelopeInput::Speed,
                    },
                    output: match c.output {
                        ScheduleKind::Current => ScheduleOutput::Current,
                        ScheduleKind::Skyhook => ScheduleOutput::Skyhook,
                    },
                    tau: c.envelope_tau_s,
                    n,
                    breakpoints: [0.0; MAX_BREAKPOINTS],
                    values: [0.0; MAX_BREAKPOINTS],
                    hysteresis: c.hysteresis,
                };
                s.breakpoints[..n].copy_from_slice(&c.breakpoints[..n]);
                s.values[..n].copy_from_slice(&c.values[..n.min(c.values.len())]);
                Outer::Scheduled(s)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    //! The default configs against the spec's oracles, through the conversions above.

    use super::*;
    use crate::sim::MemoryTrace;

    fn poly() -> DamperModel {
        DamperModel::from(&DamperConfig::default().model)
    }

    /// Spec §3.1.3 oracle: hard-branch F_pos / F_neg in N, printed to 2 decimals, so the
    /// tolerance is half a unit in the last printed digit (0.005 N) plus round-off.
    #[test]
    fn polynomial_matches_spec_oracle_3_1_3() {
        let v = [
            -0.20, -0.10, -0.05, -0.02, 0.0, 0.02, 0.05, 0.10, 0.15, 0.20,
        ];
        #[rustfmt::skip]
        let table: [(f64, [(f64, f64); 10]); 3] = [
            (0.0, [(-39.87,-39.71),(-24.97,-21.66),(-19.62,-12.86),(-12.19,-2.24),(-5.36,5.36),(2.24,12.19),(12.86,19.62),(21.66,24.97),(31.31,31.47),(39.71,39.87)]),
            (0.75, [(-83.84,-83.63),(-66.19,-63.35),(-54.59,-47.96),(-28.33,-18.45),(-5.32,5.32),(18.45,28.33),(47.96,54.59),(63.35,66.19),(73.65,73.87),(83.63,83.84)]),
            (1.5, [(-127.82,-127.55),(-107.40,-105.05),(-89.57,-83.06),(-44.47,-34.66),(-5.29,5.29),(34.66,44.47),(83.06,89.57),(105.05,107.40),(116.00,116.27),(127.55,127.82)]),
        ];
        let d = poly();
        for (i, row) in table {
            for (k, &(fp, fneg)) in row.iter().enumerate() {
                let gp = d.force_at(i, 0.0, v[k], 1.0, &[]);
                let gn = d.force_at(i, 0.0, v[k], -1.0, &[]);
                assert!(
                    (gp - fp).abs() <= 0.0051,
                    "I={i} v={} pos {gp} vs {fp}",
                    v[k]
                );
                assert!(
                    (gn - fneg).abs() <= 0.0051,
                    "I={i} v={} neg {gn} vs {fneg}",
                    v[k]
                );
            }
        }
    }

    #[test]
    fn branches_are_point_antisymmetric_and_mean_is_odd() {
        let d = poly();
        for &i in &[0.0, 0.7, 1.5] {
            for k in -30..=30 {
                let v = k as f64 * 0.01;
                let fp = d.force_at(i, 0.0, v, 1.0, &[]);
                let fn_ = d.force_at(i, 0.0, -v, -1.0, &[]);
                assert!((fp + fn_).abs() < 1e-9 * (1.0 + fp.abs()), "v={v}");
                let m = d.force_at(i, 0.0, v, 0.0, &[]);
                let m2 = d.force_at(i, 0.0, -v, 0.0, &[]);
                assert!((m + m2).abs() < 1e-9 * (1.0 + m.abs()));
            }
        }
    }

    #[test]
    fn extrapolation_is_linear_with_c_post() {
        let d = poly();
        let f1 = d.force_at(1.0, 0.0, 0.25, 1.0, &[]);
        let f2 = d.force_at(1.0, 0.0, 0.30, 1.0, &[]);
        assert!(((f2 - f1) / 0.05 - (168.0 + 42.0)).abs() < 1e-9);
        // without the tail the raw polynomial would exceed 1.6 kN at 0.3 m/s (spec §6.3 #3)
        assert!(f2.abs() < 200.0);
    }

    #[test]
    fn hard_point_interpolates_bilinearly() {
        let d = DamperModel::from(&DamperModelConfig::HardPoint(HardPointConfig::default()));
        // grid node (I = 0.5, v = 0.05): 37.77 N on the positive branch
        assert!((d.force_at(0.5, 0.0, 0.05, 1.0, &[]) - 37.77).abs() < 1e-12);
        // midpoint in v and I: mean of four corners
        let want = (11.84 + 20.21 + 37.77 + 46.97) / 4.0;
        assert!((d.force_at(0.25, 0.0, 0.075, 1.0, &[]) - want).abs() < 1e-12);
        // negative branch mirrors the positive one
        assert!((d.force_at(1.0, 0.0, -0.03, -1.0, &[]) + 54.38).abs() < 1e-12);
    }

    #[test]
    fn hysteresis_offset_is_the_branch_intercept() {
        let off = poly().hysteresis_offset(1.5);
        assert!((off - 5.35618).abs() < 1e-9, "{off}");
    }

    #[test]
    fn default_matrices_match_spec_2_5() {
        let p = Plant::from(&RigConfig::default().plant);
        // spec §2.5: K = diag(80000, 3600, 1600), C = diag(320, 14.4, 6.4); exact up to round-off.
        let kd = [80000.0, 3600.0, 1600.0];
        let cd = [320.0, 14.4, 6.4];
        for r in 0..3 {
            for c in 0..3 {
                let (ke, ce) = if r == c { (kd[r], cd[r]) } else { (0.0, 0.0) };
                assert!((p.k[r][c] - ke).abs() < 1e-9 * 8e4, "K[{r}][{c}]");
                assert!(
                    (p.c_passive[r][c] - ce).abs() < 1e-12 * 320.0,
                    "C[{r}][{c}]"
                );
            }
        }
        assert!((p.total_mass - 40.4).abs() < 1e-12);
    }

    /// Spec §4.4 fuzzy oracle, printed to 3 (Kp) and 1 (Ki) decimals: tolerance 1e-9 because the
    /// oracle values are exact at these inputs.
    #[test]
    fn scheduler_matches_spec_oracle_4_4() {
        let s = FuzzyScheduler::from(&FuzzyPidConfig::default());
        let cases = [
            ((0.0, 0.0), (2.0, 1250.0)),
            ((5.0, 0.05), (10.0, 2000.0)),
            ((-5.0, 0.05), (2.0, 2000.0)),
            ((2.5, 0.0), (2.0, 500.0)),
            ((1.0, 0.01), (2.64, 1070.0)),
            ((-3.0, -0.04), (8.72, 1700.0)),
        ];
        for ((a, v), (kp, ki)) in cases {
            let (gp, gi) = s.schedule(a, v);
            assert!((gp - kp).abs() < 1e-9, "({a},{v}) Kp {gp} vs {kp}");
            assert!((gi - ki).abs() < 1e-9, "({a},{v}) Ki {gi} vs {ki}");
        }
    }

    /// The default damper's structure-of-arrays bank and the generic per-damper path
    /// (`DamperModel::hold` + `force_parts`) must give the same bits, step by step, for the
    /// four-damper shape and for six dampers (two lane groups, two padding lanes). Exact
    /// equality: the bank's comments promise the same operations in the same order.
    #[test]
    fn damper_bank_agrees_with_the_generic_damper_path_bit_for_bit() {
        for mounts in [4usize, 6] {
            let mut cfg = RigConfig {
                controller: ControllerConfig::Pid(PidConfig {
                    kp: 20.0,
                    ki: 3000.0,
                    kd: 0.01,
                    ..Default::default()
                }),
                ..Default::default()
            };
            let template = cfg.plant.mounts[0].clone();
            cfg.plant.mounts = (0..mounts)
                .map(|i| {
                    let a = 2.0 * std::f64::consts::PI * i as f64 / mounts as f64 + 0.3;
                    MountConfig {
                        name: format!("m{i}"),
                        position_m: [0.12 * libm::cos(a), 0.09 * libm::sin(a)],
                        ..template.clone()
                    }
                })
                .collect();
            cfg.simulation.duration_s = 0.5;
            cfg.simulation.window_s = [0.1, 0.5];
            cfg.validate().unwrap();
            let banked = Simulator::from(&cfg);
            assert!(banked.uses_bank(), "{mounts} mounts");
            let generic = banked.without_bank();
            let sc = banked.scenario(10.0);
            let (mut a, mut b) = (MemoryTrace::default(), MemoryTrace::default());
            let ma = banked.run_traced(&sc, &mut banked.workspace(), &mut a);
            let mb = generic.run_traced(&sc, &mut generic.workspace(), &mut b);
            assert_eq!(ma.unwrap(), mb.unwrap(), "{mounts} mounts: metrics");
            assert_eq!(a.t.len(), 5000);
            for k in 0..a.t.len() {
                let same = a.x[k].map(f64::to_bits) == b.x[k].map(f64::to_bits)
                    && a.f[k]
                        .iter()
                        .zip(&b.f[k])
                        .all(|(p, q)| p.to_bits() == q.to_bits())
                    && a.i[k]
                        .iter()
                        .zip(&b.i[k])
                        .all(|(p, q)| p.to_bits() == q.to_bits());
                assert!(same, "{mounts} mounts: paths part at step {k}");
            }
        }
    }

    /// The spec's caveat, measured: the critical gain comes from the one-step delay, so it
    /// scales with the sample rate's period of two steps and sits near the effective mass.
    #[test]
    fn critical_gain_is_a_sampling_artefact_near_two_steps() {
        let plant = Plant::from(&RigConfig::default().plant);
        for dt in [1e-4, 2e-4] {
            let u = crate::sim::zn::critical_gain(&plant, dt, 1e4)
                .expect("the one-step delay destabilises");
            assert!(
                (u.pcr / dt - 2.0).abs() < 0.05,
                "period {} steps",
                u.pcr / dt
            );
            // the effective mass of one mount's DOF is a fraction of the 40.4 kg body
            assert!(u.kcr > 1.0 && u.kcr < 40.4, "{}", u.kcr);
        }
        let t = crate::sim::zn::zn_table(&crate::sim::zn::Ultimate {
            kcr: 10.0,
            pcr: 0.5,
        });
        assert_eq!(t[2].1.kp, 6.0);
        assert_eq!(t[2].1.ki, 6.0 / 0.25);
        assert_eq!(t[2].1.kd, 6.0 * 0.0625);
        assert_eq!(t[1].1.ki, 4.5 / (0.5 / 1.2));
    }
}
