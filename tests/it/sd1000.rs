//! Measured dampers (issue 22): a varying command scored sample by sample, the record formats,
//! bad records and damper files, and the shipped fit of the SD-1000 record from the shared
//! data (skipped, with a message, where that folder is absent).

use std::path::{Path, PathBuf};

use mrtune::config::{DamperConfig, DamperModelConfig, RigConfig};
use mrtune::fit::data::{parse_record, to_csv, ReadOptions, Sample};
use mrtune::fit::predict::{drive, score_damper, Drive};
use mrtune::fit::rig::{characterize, RigTestConfig};
use mrtune::model::DamperModel;

use super::cli::{run, stderr};

/// The characterisation matrix at 0, 0.75 and 1.5 A, as one record per level.
fn matrix() -> Vec<Sample> {
    characterize(&RigTestConfig {
        currents_a: vec![0.0, 0.75, 1.5],
        cycles: 3,
        ..RigTestConfig::default()
    })
}

fn poly_damper() -> DamperConfig {
    DamperConfig {
        coil_lag_per_s: 0.0,
        ..RigConfig::default().damper
    }
}

/// One record whose command switches (the three constant-current tests put end to end under
/// one test id) and the same rows split into constant-current tests give the same forces and
/// scores: each sample is scored at its own current, not at the first sample's (the old
/// `predict` held the first, and reported 377.7 N where the split gave 295.4 N).
#[test]
fn a_switching_record_scores_as_its_constant_current_split() {
    let split = matrix();
    let mut joined = split.clone();
    let mut t = 0.0;
    for s in joined.iter_mut() {
        s.test = 0;
        s.t = t;
        t += 1.0 / 2000.0;
    }
    let d = poly_damper();
    let (a, pa) = score_damper(&d, &split).unwrap();
    let (b, pb) = score_damper(&d, &joined).unwrap();
    assert_eq!(pa, pb, "a static model's force is the sample's own");
    assert_eq!(a.rms_error_n, b.rms_error_n);
    assert_eq!(a.r2, b.r2);
    assert_eq!(a.per_current.len(), 3);
    // and through the CLI, from files
    let dir = tempfile::tempdir().unwrap();
    let damper = dir.path().join("d.toml");
    std::fs::write(&damper, toml::to_string(&d).unwrap()).unwrap();
    let mut out = Vec::new();
    for (name, s) in [("split.csv", &split), ("joined.csv", &joined)] {
        let p = dir.path().join(name);
        std::fs::write(&p, to_csv(s)).unwrap();
        let o = run(&[
            "score",
            damper.to_str().unwrap(),
            p.to_str().unwrap(),
            "--format",
            "json",
        ]);
        super::common::assert_ok(&o);
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        out.push((
            v["rms_error_n"].as_f64().unwrap(),
            v["r2"].as_f64().unwrap(),
        ));
    }
    assert_eq!(out[0], out[1]);
    assert!((out[0].0 - a.rms_error_n).abs() < 1e-9);
}

/// The coil lag filters the command: a step of the command reaches the model through
/// u̇ = η (I_cmd − u), so the force after the step approaches the new level's at rate η.
#[test]
fn the_coil_lag_filters_a_commanded_step() {
    let mut s = Vec::new();
    for k in 0..400 {
        s.push(Sample {
            test: 0,
            t: k as f64 * 1e-3,
            x: 0.0,
            v: 0.1,
            a: 0.0,
            current: if k < 100 { 0.0 } else { 1.5 },
            force: 0.0,
        });
    }
    let d = DamperConfig {
        coil_lag_per_s: 50.0,
        ..poly_damper()
    };
    let m = DamperModel::from(&d.model);
    let mut f = vec![0.0; s.len()];
    drive(&m, &Drive::of(&d), &s, |k, x| f[k] = x).unwrap();
    let (lo, hi) = (f[99], m.force_at(1.5, 0.0, 0.1, 0.0, &[]));
    // the sampled command ramps over the step's interval (1 ms), reaching u₁₀₀/1.5 =
    // 1 − (1 − e^(−ηΔ))/(ηΔ); one time constant (20 ms) later the rest has fallen by e⁻¹.
    // The polynomial is linear in the current, so the force follows the same fraction.
    let ed: f64 = 50.0 * 1e-3;
    let u100 = 1.0 - (1.0 - (-ed).exp()) / ed;
    let frac = (f[120] - lo) / (hi - lo);
    let want = 1.0 - (1.0 - u100) * (-1.0f64).exp();
    assert!((frac - want).abs() < 1e-9, "{frac} vs {want}");
    assert!((f[399] - hi).abs() < 1e-3 * hi.abs());
}

/// Spencer's parameters and their unit conversion: the published model, driven with its
/// own η = 190 s⁻¹ and a −k1·x0 preload, reproduces the published force level on a 2.5 Hz,
/// 1.5 cm test (about ±1.5 kN at 2.25 V, spec §3.2's note on the unscaled model), and
/// halving the integration sub-step changes nothing measurable.
#[test]
fn spencer_published_model_is_converged_in_the_sub_step() {
    let mut p = mrtune::fit::spencer::SD1000.to_vec();
    p[13] = -500.0 * 0.143;
    let d = mrtune::fit::spencer::damper_of(&p, 1.0, 2.25, None);
    let mut s = Vec::new();
    let w = 2.0 * std::f64::consts::PI * 2.5;
    for k in 0..3000 {
        let t = k as f64 / 3000.0;
        s.push(Sample {
            test: 0,
            t,
            x: 0.015 * (w * t).sin(),
            v: 0.015 * w * (w * t).cos(),
            a: -0.015 * w * w * (w * t).sin(),
            current: 2.25,
            force: 0.0,
        });
    }
    let m = DamperModel::from(&d.model);
    let run = |factor: f64| {
        let mut f = vec![0.0; s.len()];
        let dr = Drive {
            step_factor: factor,
            ..Drive::of(&d)
        };
        drive(&m, &dr, &s, |k, x| f[k] = x).unwrap();
        f
    };
    let (a, b) = (run(2.0), run(0.25));
    let peak = a[1000..].iter().fold(0.0f64, |m, f| m.max(f.abs()));
    assert!((1200.0..2000.0).contains(&peak), "peak {peak} N");
    let worst = a
        .iter()
        .zip(&b)
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
    assert!(worst < 0.5, "sub-step halving moves the force by {worst} N");
}

fn nees(rows: &[[f64; 5]], fs: bool) -> String {
    let mut s = String::from("\"t\",\"A\",\"D\",\"Y\",\"fs\",\"V\",\"F\",\n");
    for (k, r) in rows.iter().enumerate() {
        let f = if k == 0 && fs {
            "3004.8".to_string()
        } else {
            String::new()
        };
        s.push_str(&format!(
            "{},0,{},{},{f},{},{},\n",
            r[0], r[1], r[2], r[3], r[4]
        ));
    }
    s
}

/// The NEES layout is read with its units (cm, cm/s, V) and its exact sampling rate; a part
/// cut from it (no rate in its first row, the time rounded to 4–5 digits) gets a uniform
/// step; small negative commands are clamped to 0 and counted.
#[test]
fn the_nees_layout_reads_with_units_rate_and_clamping() {
    let rows: Vec<[f64; 5]> = (0..50)
        .map(|k| {
            let t = k as f64 / 3004.8;
            [
                (t * 1e4).round() / 1e4,
                0.5,
                if k % 10 == 0 { -0.01 } else { 2.25 },
                3.0,
                -150.0,
            ]
        })
        .collect();
    let ds = parse_record(&nees(&rows, true), &ReadOptions::default()).unwrap();
    let s = &ds.samples;
    assert_eq!(s.len(), 50);
    assert_eq!(s[0].x, 0.005);
    assert!((s[0].v - 0.03).abs() < 1e-15);
    assert_eq!(ds.clamped, 5);
    assert_eq!(s[0].current, 0.0);
    assert!((s[49].t - 49.0 / 3004.8).abs() < 1e-15);
    let part = parse_record(&nees(&rows[7..], false), &ReadOptions::default()).unwrap();
    let dt: Vec<f64> = part.samples.windows(2).map(|w| w[1].t - w[0].t).collect();
    let (lo, hi) = dt
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), &d| (a.min(d), b.max(d)));
    assert!(hi - lo < 1e-12, "step jitter {lo}..{hi}");
    assert!((lo - 1.0 / 3004.8).abs() < 2e-6, "{lo}");
}

/// Bad records get exit 2 naming the line, column or key, from `score` and from `fit`.
#[test]
fn bad_records_and_damper_files_name_what_is_wrong() {
    let dir = tempfile::tempdir().unwrap();
    let damper = dir.path().join("d.toml");
    std::fs::write(&damper, toml::to_string(&poly_damper()).unwrap()).unwrap();
    let good = to_csv(&matrix()[..200]);
    let mut l: Vec<String> = good.lines().map(String::from).collect();
    let nan = {
        let mut l = l.clone();
        l[5] = l[5].rsplit_once(',').unwrap().0.to_string() + ",NaN";
        l.join("\n")
    };
    let back = {
        let mut l = l.clone();
        l.swap(30, 31);
        l.join("\n")
    };
    let no_cmd = good.replace("current_a", "coil");
    let typo = good.replace("displacement_m", "displacement_cn");
    l[0] = l[0].replace("force_n", "force_n,command_v");
    let both: String = l
        .iter()
        .enumerate()
        .map(|(k, r)| {
            if k == 0 {
                r.clone()
            } else {
                format!("{r},1.0")
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    let cases: Vec<(&str, String, &[&str])> = vec![
        ("nan.csv", nan, &["line 6", "force_n", "not finite"]),
        ("back.csv", back, &["line 32", "time_s", "backwards"]),
        ("nocmd.csv", no_cmd, &["missing column", "current_a"]),
        ("typo.csv", typo, &["displacement_cn", "unknown unit `cn`"]),
        ("both.csv", both, &["current_a", "command_v", "not both"]),
    ];
    for (name, text, needles) in cases {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        for cmd in ["score", "fit"] {
            let out = dir.path().join(format!("out-{cmd}-{name}"));
            let o = if cmd == "score" {
                run(&["score", damper.to_str().unwrap(), p.to_str().unwrap()])
            } else {
                run(&["fit", p.to_str().unwrap(), "--out", out.to_str().unwrap()])
            };
            let e = stderr(&o);
            assert_eq!(o.status.code(), Some(2), "{cmd} {name}: {e}");
            for n in needles {
                assert!(
                    e.contains(n) && e.contains(name),
                    "{cmd} {name}: `{n}` not in {e}"
                );
            }
            assert!(!out.exists(), "{cmd} {name}: wrote output");
        }
    }
    // damper files of another kind: a rig config, a Bouc–Wen table with polynomial keys
    let data = dir.path().join("good.csv");
    std::fs::write(&data, &good).unwrap();
    let rig = dir.path().join("rig.toml");
    std::fs::write(&rig, include_str!("../../configs/rig.toml")).unwrap();
    let mixed = dir.path().join("mixed.toml");
    std::fs::write(
        &mixed,
        toml::to_string(&poly_damper())
            .unwrap()
            .replace("kind = \"polynomial\"", "kind = \"bouc-wen\""),
    )
    .unwrap();
    for (f, needle) in [(&rig, "plant"), (&mixed, "model")] {
        let o = run(&["score", f.to_str().unwrap(), data.to_str().unwrap()]);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{e}");
        assert!(
            e.contains(needle) && e.contains("invalid damper file"),
            "{e}"
        );
    }
    // a fit config with a bad key names it
    let cfg = dir.path().join("fit.toml");
    std::fs::write(
        &cfg,
        "[data]\nfile = \"good.csv\"\n[validation]\nholdout = 2.0\n[model]\nkind = \"polynomial\"\n",
    )
    .unwrap();
    let out = dir.path().join("o");
    let o = fit_config(&cfg, &out);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(
        e.contains("validation.holdout") && e.contains("fit.toml"),
        "{e}"
    );
    assert!(!out.exists());
}

fn shared_record() -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/sd1000/ranran_50_train.csv");
    if p.exists() {
        Some(p)
    } else {
        eprintln!(
            "SKIPPED: {} is not here (the SD-1000 record lives in the steering repository's shared/ folder)",
            p.display()
        );
        None
    }
}

/// The shipped example end to end: `fit --config configs/fit_sd1000.toml` fits the shared
/// record, validates on the held-out 20 % (measured 125.4 N, R² 0.975; Spencer's published
/// parameters score 190 N there), writes the plots, and its damper is exactly the one
/// `configs/dampers/sd1000_mount.toml` ships scaled to the mount; `score` of the held-out
/// part, cut into a file of its own, gives the fit report's validation figure to 0.1 %.
#[test]
fn the_shipped_sd1000_fit_validates_and_feeds_the_mount_damper() {
    let Some(record) = shared_record() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("fit");
    let cfg = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/fit_sd1000.toml");
    let o = fit_config(&cfg, &out);
    super::common::assert_ok(&o);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains(
            "generalises best (lowest RMS error on the data the fits never saw): bouc-wen"
        ),
        "{stdout}"
    );
    let rep: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("fit_report.json")).unwrap())
            .unwrap();
    let val = &rep["validation"];
    let rms = val["rms_error_n"].as_f64().unwrap();
    assert!(rms < 135.0, "validation RMS {rms} N");
    assert!(val["r2"].as_f64().unwrap() > 0.97);
    assert!(rep["substep_halving_change_n"].as_f64().unwrap() < 0.05);
    let cmp = rep["comparison"].as_array().unwrap();
    assert_eq!(cmp.len(), 3);
    assert!(cmp[1..]
        .iter()
        .all(|c| c["validation_rms_error_n"].as_f64().unwrap() > rms));
    for png in [
        "force_time.png",
        "force_velocity.png",
        "force_displacement.png",
        "residuals.png",
    ] {
        assert!(std::fs::read(out.join(png))
            .unwrap()
            .starts_with(b"\x89PNG"));
    }
    let fitted =
        DamperConfig::from_toml(&std::fs::read_to_string(out.join("damper.toml")).unwrap())
            .unwrap();
    let mount =
        DamperConfig::from_toml(include_str!("../../configs/dampers/sd1000_mount.toml")).unwrap();
    let (DamperModelConfig::BoucWen(f), DamperModelConfig::BoucWen(m)) =
        (&fitted.model, &mount.model)
    else {
        panic!("both are Bouc–Wen")
    };
    assert_eq!(
        (
            f.force_scale,
            f.volts_per_amp,
            m.force_scale,
            m.volts_per_amp
        ),
        (1.0, 1.0, 0.08, 1.5)
    );
    let strip = |b: &mrtune::config::BoucWenConfig| mrtune::config::BoucWenConfig {
        force_scale: 1.0,
        volts_per_amp: 1.0,
        ..b.clone()
    };
    assert_eq!(
        strip(f),
        strip(m),
        "configs/dampers/sd1000_mount.toml is the shipped fit"
    );
    assert_eq!(fitted.coil_lag_per_s, mount.coil_lag_per_s);
    // the held-out 20 % as a file of its own, rate in its first row
    let text = std::fs::read_to_string(&record).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let n = lines.len() - 1;
    let cut = ((1.0 - 0.2) * n as f64).round() as usize;
    let mut part = String::from(lines[0]);
    part.push('\n');
    for (k, l) in lines[1 + cut..].iter().enumerate() {
        let mut f: Vec<&str> = l.split(',').collect();
        if k == 0 {
            f[4] = "3004.8";
        }
        part.push_str(&f.join(","));
        part.push('\n');
    }
    let pf = dir.path().join("part.csv");
    std::fs::write(&pf, part).unwrap();
    let o = run(&[
        "score",
        out.join("damper.toml").to_str().unwrap(),
        pf.to_str().unwrap(),
        "--format",
        "json",
    ]);
    super::common::assert_ok(&o);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    // the same samples and damper; only the derived acceleration's zero-phase filter starts
    // afresh at the part's first sample (measured: 0.016 N apart)
    let (a, b) = (v["rms_error_n"].as_f64().unwrap(), rms);
    assert!((a - b).abs() < 1e-3 * b, "score {a} vs fit report {b}");
    assert!(v["r2"].as_f64().is_some());
}

/// `mrtune fit --config CFG --out OUT`.
fn fit_config(cfg: &Path, out: &Path) -> std::process::Output {
    run(&[
        "fit",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ])
}
