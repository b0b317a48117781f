//! The real binary on real files: output contracts and every bad-input path (exit 2).

use std::path::{Path, PathBuf};

pub use super::common::{mrtune, run, stderr};

fn rig_text() -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/rig.toml")).unwrap()
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn simulate_json_has_the_contract_keys() {
    let o = run(&["simulate", "--format", "json", "--duration", "1.5"]);
    super::common::assert_ok(&o);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let sc = v["scenarios"].as_array().unwrap();
    assert_eq!(sc.len(), 2);
    assert_eq!(sc[0]["frequency_hz"], 5.0);
    assert_eq!(sc[1]["frequency_hz"], 10.0);
    for s in sc {
        assert_eq!(s["controller"], "pid");
        assert_eq!(s["feasible"], true);
        for k in [
            "rms",
            "peak",
            "passive_rms",
            "passive_peak",
            "rms_reduction_pct",
            "peak_reduction_pct",
        ] {
            for d in ["bounce", "pitch", "roll"] {
                assert!(s[k][d].is_f64(), "{k}.{d}");
            }
        }
        for k in ["mean_current_a", "max_current_a", "force_tracking_rms_n"] {
            assert!(s[k].is_f64(), "{k}");
        }
    }
}

#[test]
fn simulate_trace_writes_csv_and_never_overwrites() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("t.csv");
    let ps = p.to_str().unwrap();
    let simulate = |trace: &str, extra: &[&str]| {
        let mut args = vec![
            "simulate",
            "--freq",
            "10",
            "--duration",
            "1.2",
            "--trace",
            trace,
        ];
        args.extend_from_slice(extra);
        run(&args)
    };
    let o = simulate(ps, &[]);
    super::common::assert_ok(&o);
    let text = std::fs::read_to_string(&p).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    assert!(header.starts_with("frequency_hz,time_s,speed_hz,z_m,theta_rad,phi_rad,z_acc_m_s2"));
    assert!(header.contains("v_front_m_s,f_front_n,i_front_a,icmd_front_a,fdes_front_n"));
    assert!(header.ends_with("read_force_right_n,read_speed_hz"));
    assert_eq!(lines.count(), 12000);
    // the geometry beside it: the mounts by name, with positions
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("t.json")).unwrap()).unwrap();
    assert_eq!(meta["dampers"][0]["name"], "front");
    assert!(meta["mounts"][0]["position_m"][0].is_number());
    assert_eq!(
        meta["columns"].as_array().unwrap().len(),
        header.split(',').count()
    );
    let o = simulate(ps, &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("refusing to overwrite"));
    assert_eq!(std::fs::read_to_string(&p).unwrap(), text);
    // every 10th step: the same rows, a tenth of them
    let q = dir.path().join("t10.csv");
    let o = simulate(q.to_str().unwrap(), &["--trace-every", "10"]);
    super::common::assert_ok(&o);
    let every: Vec<String> = text.lines().skip(1).step_by(10).map(String::from).collect();
    let thin = std::fs::read_to_string(&q).unwrap();
    let thin: Vec<&str> = thin.lines().skip(1).collect();
    assert_eq!(thin.len(), 1200);
    assert_eq!(thin, every);
}

/// Each bad input: exit 2 and a message that names the file and the key.
#[test]
fn bad_rig_configs_name_file_and_key() {
    let dir = tempfile::tempdir().unwrap();
    let base = rig_text();
    // (file, what is replaced, by what, the key the message must name)
    let cases: [(&str, &str, &str, &str); 9] = [
        (
            "unknown.toml",
            "engine_mass_kg =",
            "engine_mass_kgs =",
            "engine_mass_kgs",
        ),
        (
            "mass.toml",
            "engine_mass_kg = 40.0",
            "engine_mass_kg = -40.0",
            "plant.engine_mass_kg",
        ),
        (
            "inertia.toml",
            "pitch_inertia_kg_m2 = 1.3",
            "pitch_inertia_kg_m2 = -1.3",
            "plant.pitch_inertia_kg_m2",
        ),
        ("dt0.toml", "dt_s = 1.0e-4", "dt_s = 0.0", "simulation.dt_s"),
        (
            "dtneg.toml",
            "dt_s = 1.0e-4",
            "dt_s = -1.0e-4",
            "simulation.dt_s",
        ),
        (
            "window.toml",
            "window_s = [1.0, 3.0]",
            "window_s = [1.0, 4.0]",
            "simulation.window_s",
        ),
        (
            "imax.toml",
            "i_max_a = 1.5",
            "i_max_a = 0.0",
            "damper.i_max_a",
        ),
        (
            "vlim.toml",
            "v_lim_m_s = 0.15",
            "v_lim_m_s = -0.15",
            "damper.model.v_lim_m_s",
        ),
        ("syntax.toml", "[plant]", "[plant", "syntax.toml"),
    ];
    for (name, from, to, key) in cases {
        let text = base.replace(from, to);
        assert_ne!(text, base, "{name}: replacement did not apply");
        let p = write(dir.path(), name, &text);
        let o = run(&["simulate", "--config", p.to_str().unwrap()]);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{name}: {e}");
        assert!(e.contains(key), "{name}: message must name `{key}`: {e}");
        assert!(e.contains(name), "{name}: message must name the file: {e}");
        assert!(o.stdout.is_empty(), "{name}: nothing on stdout");
    }
}

#[test]
fn unreadable_files_are_bad_input() {
    let o = run(&["simulate", "--config", "/nonexistent/rig.toml"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("/nonexistent/rig.toml"));
    let o = run(&["simulate", "--damper", "/nonexistent/damper.toml"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("/nonexistent/damper.toml"));
}

#[test]
fn bad_command_line_values_are_bad_input() {
    let o = run(&["simulate", "--dt", "0"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("simulation.dt_s"), "{}", stderr(&o));
    let o = run(&["simulate", "--controller", "nonsense"]);
    assert_eq!(o.status.code(), Some(2));
}

/// `--damper FILE` takes a damper model file: a hard-point table changes the result.
#[test]
fn damper_file_replaces_the_model() {
    let dir = tempfile::tempdir().unwrap();
    let mut hp = mrtune::config::DamperConfig::default();
    hp.model = mrtune::config::DamperModelConfig::HardPoint(Default::default());
    let p = write(dir.path(), "hp.toml", &toml::to_string(&hp).unwrap());
    let simulate = |extra: &[&str]| {
        let mut args = vec![
            "simulate",
            "--format",
            "json",
            "--freq",
            "5",
            "--duration",
            "1.5",
        ];
        args.extend_from_slice(extra);
        run(&args)
    };
    let a = simulate(&[]);
    let b = simulate(&["--damper", p.to_str().unwrap()]);
    super::common::assert_ok(&b);
    let va: serde_json::Value = serde_json::from_slice(&a.stdout).unwrap();
    let vb: serde_json::Value = serde_json::from_slice(&b.stdout).unwrap();
    assert_ne!(va["scenarios"][0]["rms"], vb["scenarios"][0]["rms"]);
    assert_eq!(
        va["scenarios"][0]["passive_rms"],
        vb["scenarios"][0]["passive_rms"]
    );
}

/// Small error paths a literal user hit: a duration that ends before the metric window, a
/// current above I_max (clamped without a word before), a coarse step (accuracy warning).
#[test]
fn simulate_explains_short_durations_out_of_range_currents_and_coarse_steps() {
    let o = run(&["simulate", "--duration", "1"]);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(
        e.contains("--duration 1 s ends before the metric window"),
        "{e}"
    );
    assert!(e.contains("simulation.window_s"), "{e}");
    let o = run(&["simulate", "--current", "3"]);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(
        e.contains("--current 3 A") && e.contains("damper.i_max_a"),
        "{e}"
    );
    let o = run(&[
        "simulate",
        "--dt",
        "0.0002",
        "--freq",
        "5",
        "--duration",
        "1.5",
    ]);
    super::common::assert_ok(&o);
    assert!(stderr(&o).contains("warning: --dt 0.0002 s is coarser"));
    let o = run(&[
        "simulate",
        "--dt",
        "0.00005",
        "--freq",
        "5",
        "--duration",
        "1.5",
    ]);
    assert!(o.status.success() && !stderr(&o).contains("warning"));
}

/// `completions` and `man` print what they promise; every subcommand's long help has examples.
#[test]
fn completions_man_page_and_help_examples() {
    let o = run(&["completions", "bash"]);
    assert!(o.status.success());
    let s = String::from_utf8_lossy(&o.stdout);
    assert!(s.contains("complete") && s.contains("mrtune"));
    let o = run(&["man"]);
    assert!(o.status.success());
    assert!(String::from_utf8_lossy(&o.stdout).starts_with(".ie"));
    for sub in [
        "simulate",
        "tune",
        "verify",
        "export",
        "study",
        "characterize",
        "fit",
        "status",
        "sweep",
        "zn",
        "eval",
    ] {
        let o = run(&[sub, "--help"]);
        let h = String::from_utf8_lossy(&o.stdout);
        assert!(
            h.contains("Examples:\n  mrtune "),
            "{sub} --help has no examples"
        );
        // each subcommand has the page the top-level one refers to
        let o = run(&["man", sub]);
        assert!(o.status.success(), "man {sub}");
        let page = String::from_utf8_lossy(&o.stdout);
        assert!(
            page.contains(&format!(".TH mrtune-{sub} 1")) && page.contains("Examples:"),
            "man {sub}"
        );
    }
    let top = String::from_utf8_lossy(&run(&["man"]).stdout).into_owned();
    let dir = tempfile::tempdir().unwrap();
    let o = run(&["man", "--out", dir.path().to_str().unwrap()]);
    super::common::assert_ok(&o);
    for name in [
        "mrtune.1",
        "mrtune-tune.1",
        "mrtune-simulate.1",
        "mrtune-eval.1",
    ] {
        assert!(dir.path().join(name).is_file(), "{name}");
    }
    // every page the top-level page names exists
    for line in top.lines().filter(|l| l.contains("mrtune\\-")) {
        let sub = line.split("mrtune\\-").nth(1).unwrap();
        let sub: String = sub
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric())
            .collect();
        assert!(
            dir.path().join(format!("mrtune-{sub}.1")).is_file(),
            "mrtune(1) names mrtune-{sub}(1)"
        );
    }
    let o = run(&["man", "--out", dir.path().to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "never overwrites without --force");
    let o = run(&["man", "nope"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("the pages are"));
}

/// `configs/characterize.toml` is the documented default of `characterize`: the same dataset,
/// byte for byte, and the default output folder is `data`, not the source tree.
#[test]
fn the_characterize_template_is_the_default() {
    let t = tempfile::tempdir().unwrap();
    let (a, b) = (t.path().join("a"), t.path().join("b"));
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let o = run(&["characterize", "--out", a.to_str().unwrap()]);
    super::common::assert_ok(&o);
    let tpl = root.join("configs/characterize.toml");
    let o = run(&[
        "characterize",
        "--config",
        tpl.to_str().unwrap(),
        "--out",
        b.to_str().unwrap(),
    ]);
    super::common::assert_ok(&o);
    assert_eq!(
        std::fs::read(a.join("dataset.csv")).unwrap(),
        std::fs::read(b.join("dataset.csv")).unwrap()
    );
    let o = mrtune()
        .current_dir(t.path())
        .args(["characterize"])
        .output()
        .unwrap();
    super::common::assert_ok(&o);
    assert!(t.path().join("data/dataset.csv").exists());
}
