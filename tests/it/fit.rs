//! Damper characterisation and fitting (issue 5): known-coefficient recovery, GA against least
//! squares, Bouc–Wen by GA, noise, derived kinematics, bad CSVs, and the CLI contract.

use mrtune::config::{DamperConfig, DamperModelConfig, PolynomialConfig, RigConfig};
use mrtune::fit::data::{parse_csv, to_csv};
use mrtune::fit::models::*;
use mrtune::fit::rig::{characterize, RigTestConfig};
use mrtune::ga::Quiet;

use super::cli::{run, stderr};

fn spec_polynomial() -> PolynomialConfig {
    match RigConfig::default().damper.model {
        DamperModelConfig::Polynomial(p) => p,
        _ => unreachable!(),
    }
}

/// Data from the spec polynomial (exact ± branches, no noise), 7 mm so |v| stays inside
/// v_lim: the two-step least-squares fit recovers b_i, c_i of both branches to 1e-6 relative
/// (relative to the largest coefficient of the same power's scale, since LS error is absolute
/// in the scaled basis).
#[test]
fn least_squares_recovers_known_polynomial() {
    let truth = spec_polynomial();
    let cfg = RigTestConfig {
        crank_radius_m: 0.007,
        force_noise_n: 0.0,
        damper: DamperConfig {
            i_max_a: 1.5,
            slew_limit_a_per_s: None,
            coil_lag_per_s: 0.0,
            test_machine: Default::default(),
            model: DamperModelConfig::Polynomial(truth.clone()),
        },
        ..RigTestConfig::default()
    };
    let s = characterize(&cfg);
    assert!(velocity_range(&s) < 0.15);
    let fit = fit_polynomial_ls(&s);
    let sign = |i: usize| if i.is_multiple_of(2) { -1.0 } else { 1.0 };
    for i in 0..7 {
        let pairs = [
            (fit.pos_b[i], truth.pos_b[i]),
            (fit.pos_c[i], truth.pos_c[i]),
            (fit.neg_b.as_ref().unwrap()[i], sign(i) * truth.pos_b[i]),
            (fit.neg_c.as_ref().unwrap()[i], sign(i) * truth.pos_c[i]),
        ];
        for (got, want) in pairs {
            assert!(
                (got - want).abs() <= 1e-6 * want.abs().max(1.0),
                "coefficient {i}: {got} vs {want}"
            );
        }
    }
}

/// The GA fits the same polynomial (per branch, 14 genes) to within 1 % of the least-squares
/// residual: a GA check on a problem whose optimum is known.
#[test]
fn ga_polynomial_fit_reaches_least_squares_optimum() {
    let s = characterize(&RigTestConfig::default());
    let vl = velocity_range(&s);
    let f = fit_polynomial_ga(&s, 3, 80, 400, &mut Quiet);
    for (k, pos) in [true, false].into_iter().enumerate() {
        let ls = joint_ls_rms(&s, pos, vl);
        assert!(
            f.best_rms[k] <= 1.01 * ls,
            "branch {k}: GA {} vs LS {ls}",
            f.best_rms[k]
        );
    }
}

/// The polynomial fitted to the scaled Spencer damper reproduces spec §3.1.2's fit quality:
/// RMS error 1.7 N at 0 A up to 6.7 N at 1 A, maximum about 21 N (within 15 %; our noise and
/// sample rate differ from the spec's virtual test).
#[test]
fn polynomial_fit_of_bouc_wen_matches_spec_quality() {
    let s = characterize(&RigTestConfig::default());
    let d = DamperConfig {
        i_max_a: 1.5,
        slew_limit_a_per_s: None,
        coil_lag_per_s: 0.0,
        test_machine: Default::default(),
        model: DamperModelConfig::Polynomial(fit_polynomial_ls(&s)),
    };
    let (r, _) = report(&d, &s, "polynomial", "ls").unwrap();
    let at = |c: f64| {
        r.fit
            .per_current
            .iter()
            .find(|l| (l.current_a - c).abs() < 1e-9)
            .unwrap()
            .rms_error_n
    };
    assert!((at(0.0) - 1.7).abs() < 0.15 * 1.7, "{}", at(0.0));
    assert!((at(1.0) - 6.7).abs() < 0.15 * 6.7, "{}", at(1.0));
    assert!(
        (r.fit.max_error_n - 21.0).abs() < 0.15 * 21.0,
        "{}",
        r.fit.max_error_n
    );
}

/// With σ = 1 N load-cell noise on exact polynomial data the residual is the noise:
/// RMS error within 10 % of 1 N, and the fitted forces stay within 0.5 N RMS of the truth.
#[test]
fn noisy_polynomial_fit_stays_within_noise() {
    let truth = DamperConfig {
        i_max_a: 1.5,
        slew_limit_a_per_s: None,
        coil_lag_per_s: 0.0,
        test_machine: Default::default(),
        model: DamperModelConfig::Polynomial(spec_polynomial()),
    };
    let cfg = RigTestConfig {
        crank_radius_m: 0.007,
        force_noise_n: 1.0,
        damper: truth.clone(),
        ..RigTestConfig::default()
    };
    let s = characterize(&cfg);
    let d = DamperConfig {
        model: DamperModelConfig::Polynomial(fit_polynomial_ls(&s)),
        ..truth.clone()
    };
    let (r, pred) = report(&d, &s, "polynomial", "ls").unwrap();
    assert!(
        (r.fit.rms_error_n - 1.0).abs() < 0.1,
        "{}",
        r.fit.rms_error_n
    );
    let clean = characterize(&RigTestConfig {
        force_noise_n: 0.0,
        ..cfg
    });
    let dev = (pred
        .iter()
        .zip(&clean)
        .map(|(p, c)| (p - c.force).powi(2))
        .sum::<f64>()
        / pred.len() as f64)
        .sqrt();
    assert!(dev < 0.5, "fitted vs true force RMS {dev}");
}

/// Data from a known (scaled Spencer) Bouc–Wen with 0.5 N noise, 3 currents: the GA fit
/// reproduces the force history within 5 % of the RMS force (measured: 1.8 %).
#[test]
fn ga_bouc_wen_fit_reproduces_force_history() {
    let cfg = RigTestConfig {
        currents_a: vec![0.0, 0.75, 1.5],
        cycles: 2,
        sample_rate_hz: 1000.0,
        ..RigTestConfig::default()
    };
    let s = characterize(&cfg);
    let f = fit_bouc_wen_ga(&s, 1, 40, 60, &mut Quiet);
    let frms = (s.iter().map(|x| x.force * x.force).sum::<f64>() / s.len() as f64).sqrt();
    assert!(
        f.best_rms[0] < 0.05 * frms,
        "RMS error {} N vs RMS force {frms} N",
        f.best_rms[0]
    );
}

/// Hard-point table from the Bouc–Wen data: RMS error under 2 N (measured 1.10 N).
#[test]
fn hard_point_table_from_data() {
    let s = characterize(&RigTestConfig::default());
    let hp = fit_hard_point(&s).unwrap();
    assert_eq!(hp.currents_a.len(), 7);
    assert_eq!(hp.velocities_m_s.len(), 13);
    let d = DamperConfig {
        i_max_a: 1.5,
        slew_limit_a_per_s: None,
        coil_lag_per_s: 0.0,
        test_machine: Default::default(),
        model: DamperModelConfig::HardPoint(hp),
    };
    d.validate("").unwrap();
    let (r, _) = report(&d, &s, "hard-point", "ls").unwrap();
    assert!(r.fit.rms_error_n < 2.0, "{}", r.fit.rms_error_n);
}

/// Displacement only: velocity and acceleration derived with the zero-phase filter give a fit
/// within 20 % of the RMS error obtained with the true kinematics.
#[test]
fn derived_kinematics_fit_nearly_as_well() {
    let s = characterize(&RigTestConfig::default());
    let full = parse_csv(&to_csv(&s), 50.0).unwrap();
    assert!(!full.derived);
    let text: String = to_csv(&s)
        .lines()
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            [f[0], f[1], f[2], f[5], f[6]].join(",")
        })
        .collect::<Vec<_>>()
        .join("\n");
    let ds = parse_csv(&text, 50.0).unwrap();
    assert!(ds.derived);
    let fit = |samples: &[mrtune::fit::data::Sample]| {
        let d = DamperConfig {
            i_max_a: 1.5,
            slew_limit_a_per_s: None,
            coil_lag_per_s: 0.0,
            test_machine: Default::default(),
            model: DamperModelConfig::Polynomial(fit_polynomial_ls(samples)),
        };
        report(&d, &full.samples, "polynomial", "ls")
            .unwrap()
            .0
            .fit
            .rms_error_n
    };
    let (a, b) = (fit(&full.samples), fit(&ds.samples));
    assert!(b < 1.2 * a, "derived {b} vs true {a}");
}

fn header() -> &'static str {
    "test_id,time_s,displacement_m,velocity_m_s,acceleration_m_s2,current_a,force_n"
}

/// Each bad CSV: exit 2 and an error naming the line (or the missing column).
#[test]
fn bad_csvs_name_the_line() {
    let dir = tempfile::tempdir().unwrap();
    let good = to_csv(&characterize(&RigTestConfig {
        currents_a: vec![0.0, 1.0],
        cycles: 2,
        ..RigTestConfig::default()
    }));
    let mut lines: Vec<String> = good.lines().map(String::from).collect();
    let cases: Vec<(&str, String, &str)> = vec![
        (
            "missing.csv",
            good.replace(
                header(),
                "test_id,time_s,displacement_m,velocity_m_s,acceleration_m_s2,current_a,load_n",
            ),
            "missing column `force_n`",
        ),
        (
            "text.csv",
            {
                let mut l = lines.clone();
                l[10] = l[10].rsplit_once(',').unwrap().0.to_string() + ",twelve";
                l.join("\n")
            },
            "line 11",
        ),
        (
            "backwards.csv",
            {
                let mut l = lines.clone();
                l.swap(20, 21);
                l.join("\n")
            },
            "line 22",
        ),
        (
            "few.csv",
            {
                lines.push("9,0.0,0.0,0.01,1.0,0.5,3.0".into());
                lines.join("\n")
            },
            "0.5 A",
        ),
    ];
    for (name, text, needle) in cases {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        let out = dir.path().join(format!("out-{name}"));
        let o = run(&["fit", p.to_str().unwrap(), "--out", out.to_str().unwrap()]);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{name}: {e}");
        assert!(
            e.contains(needle) && e.contains(name),
            "{name}: `{needle}` not in: {e}"
        );
        assert!(!out.exists(), "{name}: wrote output");
    }
}

/// characterize → fit → simulate --damper: the contract scripts rely on.
#[test]
fn characterize_fit_simulate_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let o = run(&["characterize", "--out", data.to_str().unwrap()]);
    super::common::assert_ok(&o);
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(data.join("dataset.meta.json")).unwrap())
            .unwrap();
    assert_eq!(
        meta["samples"].as_u64().unwrap() as usize + 1,
        std::fs::read_to_string(data.join("dataset.csv"))
            .unwrap()
            .lines()
            .count()
    );
    let o = run(&["characterize", "--out", data.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "never overwrites a dataset");
    for (model, method) in [
        ("polynomial", "ls"),
        ("polynomial", "ga"),
        ("hard-point", "ls"),
    ] {
        let out = dir.path().join(format!("{model}-{method}"));
        let o = run(&[
            "fit",
            data.join("dataset.csv").to_str().unwrap(),
            "--model",
            model,
            "--method",
            method,
            "--seed",
            "2",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{model}/{method}: {}", stderr(&o));
        let r: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("fit_report.json")).unwrap())
                .unwrap();
        assert_eq!(r["model"], model);
        for k in ["rms_error_n", "max_error_n", "r2"] {
            assert!(r[k].is_f64(), "{k}");
        }
        let per = r["per_current"].as_array().unwrap();
        assert_eq!(per.len(), 7);
        assert!(per.iter().all(|l| l["current_a"].is_f64()
            && l["rms_error_n"].is_f64()
            && l["max_error_n"].is_f64()));
        for png in [
            "force_velocity.png",
            "force_displacement.png",
            "force_current.png",
        ] {
            assert!(std::fs::read(out.join(png))
                .unwrap()
                .starts_with(b"\x89PNG"));
        }
        let s = run(&[
            "simulate",
            "--damper",
            out.join("damper.toml").to_str().unwrap(),
            "--format",
            "json",
            "--duration",
            "1.5",
        ]);
        assert!(s.status.success(), "{model}: {}", stderr(&s));
        let v: serde_json::Value = serde_json::from_slice(&s.stdout).unwrap();
        assert_eq!(v["scenarios"][0]["feasible"], true);
    }
    let o = run(&[
        "fit",
        data.join("dataset.csv").to_str().unwrap(),
        "--model",
        "bouc-wen",
        "--method",
        "ls",
        "--out",
        dir.path().join("x").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
}

/// A fitted curve that falls with velocity is found (and `fit` warns about it); the spec's
/// polynomial, which grows with velocity on both branches, is not flagged.
#[test]
fn a_force_that_falls_with_velocity_is_flagged() {
    let good = RigConfig::default().damper.model;
    assert!(non_monotonic(&good, &[0.0, 0.75, 1.5], 0.15).is_empty());
    let DamperModelConfig::Polynomial(p) = good else {
        panic!("the default damper is the polynomial")
    };
    // b1 < 0: the force falls with velocity on the positive-acceleration branch
    let mut bad = p.clone();
    bad.pos_b[1] = -5.0 * p.pos_b[1].abs();
    let found = non_monotonic(&DamperModelConfig::Polynomial(bad), &[0.0], 0.15);
    assert!(!found.is_empty());
    assert_eq!(found[0].0, 0.0);
}

/// `fit --method ga` of the polynomial honours --population and --generations (it ignored
/// them and always ran 80 × 400): the labelled log shows the first generation's size and how
/// far each branch ran.
#[test]
fn polynomial_ga_fit_honours_population_and_generations() {
    let t = tempfile::tempdir().unwrap();
    let data = t.path().join("d");
    let o = run(&["characterize", "--out", data.to_str().unwrap()]);
    super::common::assert_ok(&o);
    let csv = data.join("dataset.csv");
    let log = |extra: &[&str], out: &str| {
        let out = t.path().join(out);
        let mut args = vec![
            "fit",
            csv.to_str().unwrap(),
            "--method",
            "ga",
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        let o = run(&args);
        super::common::assert_ok(&o);
        stderr(&o)
    };
    let small = log(&["--population", "10", "--generations", "5"], "a");
    for branch in ["positive", "negative"] {
        assert!(
            small.contains(&format!(
                "GA fit, {branch}-acceleration branch: generation 0, 10 evaluations"
            )),
            "{small}"
        );
    }
    assert!(!small.contains("generation 20"), "{small}");
    let longer = log(&["--population", "12", "--generations", "25"], "b");
    assert!(
        longer.contains("negative-acceleration branch: generation 20,"),
        "{longer}"
    );
    assert!(longer.contains("generation 0, 12 evaluations"), "{longer}");
}
