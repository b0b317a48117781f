//! One validation path (issue 24): a regression test per numbered defect of the bad-input
//! corpus, each named after it. Every bad input is exit 2 naming the key, and leaves no folder.

use std::path::{Path, PathBuf};

use super::cli::{run, stderr};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn golden(name: &str) -> serde_json::Value {
    serde_json::from_str(
        &std::fs::read_to_string(root().join("results/golden").join(name)).unwrap(),
    )
    .unwrap()
}

/// Runs `args` and expects exit 2 with every needle in stderr.
fn refused(args: &[&str], needles: &[&str]) -> String {
    let o = run(args);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {e}");
    for n in needles {
        assert!(e.contains(n), "{args:?}: `{n}` not in: {e}");
    }
    assert!(!e.contains("panicked"), "{args:?}: {e}");
    e
}

/// A run config beside the shipped ones (paths inside it are relative to `configs/`).
fn config(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text.replace("../", &format!("{}/", root().display()))).unwrap();
    p
}

#[test]
fn defect_1_a_tuned_fuzzy_rule_table_of_4_rows_is_refused_not_a_panic() {
    let t = tempfile::tempdir().unwrap();
    let base = std::fs::read_to_string(root().join("configs/isolation_fuzzy_rules.toml")).unwrap();
    // drop the last row of [base] kp_rules (one line: five rows of five labels)
    let row = ", [\"S\", \"S\", \"S\", \"S\", \"S\"]]";
    let line = base.lines().find(|l| l.starts_with("kp_rules")).unwrap();
    assert!(line.ends_with(row), "{line}");
    let out = base.replacen(line, &format!("{}]", &line[..line.len() - row.len()]), 1);
    assert_ne!(out, base, "the test removed a row");
    let cfg = config(t.path(), "rules4.toml", &out);
    let dir = t.path().join("o");
    refused(&super::common::tune_args(&cfg, &dir), &["kp_rules"]);
    assert!(!dir.exists());
}

#[test]
fn defect_2_a_pareto_file_with_a_knee_outside_its_members_is_refused() {
    let t = tempfile::tempdir().unwrap();
    type Edit = Box<dyn Fn(&mut serde_json::Value)>;
    let cases: Vec<(&str, Edit, &str)> = vec![
        (
            "knee.json",
            Box::new(|v| v["knee"] = 99.into()),
            "`knee` = 99",
        ),
        (
            "reference.json",
            Box::new(|v| v["reference"] = serde_json::json!([1.0])),
            "`reference` has 1 values",
        ),
        (
            "terms.json",
            Box::new(|v| v["terms"][0] = "loudness".into()),
            "`loudness`",
        ),
    ];
    for (name, edit, needle) in cases {
        let mut v = golden("pareto_pid.json");
        edit(&mut v);
        let p = t.path().join(name);
        std::fs::write(&p, v.to_string()).unwrap();
        refused(&["verify", p.to_str().unwrap()], &[needle]);
        let out = t.path().join(format!("{name}.m"));
        refused(
            &[
                "export",
                p.to_str().unwrap(),
                "--pick",
                "knee",
                "--format",
                "matlab",
                "--out",
                out.to_str().unwrap(),
            ],
            &[needle],
        );
        assert!(!out.exists());
    }
}

/// A full disk (a 16 KiB tmpfs) under `simulate --mat`: exit 3 naming the file, nothing left
/// behind. Needs the right to mount; skipped, saying so, without it.
#[test]
fn defect_3_a_mat_file_on_a_full_disk_is_an_io_error_not_a_panic() {
    let t = tempfile::tempdir().unwrap();
    let mnt = t.path().join("full");
    std::fs::create_dir(&mnt).unwrap();
    let ok = std::process::Command::new("mount")
        .args([
            "-t",
            "tmpfs",
            "-o",
            "size=16k",
            "tmpfs",
            mnt.to_str().unwrap(),
        ])
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        eprintln!("SKIPPED: cannot mount a small tmpfs here (needs root and CAP_SYS_ADMIN)");
        return;
    }
    let target = mnt.join("x.mat");
    let o = run(&[
        "simulate",
        "--gains",
        root().join("results/golden/pid.json").to_str().unwrap(),
        "--mat",
        target.to_str().unwrap(),
    ]);
    let left: Vec<_> = std::fs::read_dir(&mnt).unwrap().flatten().collect();
    let _ = std::process::Command::new("umount").arg(&mnt).status();
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(3), "{e}");
    assert!(e.contains("x.mat") && !e.contains("panicked"), "{e}");
    assert!(left.is_empty(), "left behind: {left:?}");
}

/// Gain sets whose two copies agree but whose values are outside the physical limits are
/// invalid (exit 2) for verify, export and simulate, not a regression (exit 1) or "ok".
#[test]
fn defect_4_gain_sets_are_range_checked_even_when_both_copies_agree() {
    let t = tempfile::tempdir().unwrap();
    let set = |file: &str, param: &str, key: &[&str], value: f64| {
        let mut v = golden(file);
        for p in v["parameters"].as_array_mut().unwrap() {
            if p["name"] == param {
                p["value"] = value.into();
            }
        }
        let mut c = &mut v["controller_config"];
        for k in &key[..key.len() - 1] {
            c = &mut c[*k];
        }
        c[key[key.len() - 1]] = value.into();
        v
    };
    let mut sched = golden("isolation_scheduled.json");
    for p in sched["parameters"].as_array_mut().unwrap() {
        if p["name"] == "value1" {
            p["value"] = 99.0.into();
        }
    }
    sched["controller_config"]["values"][0] = 99.0.into();
    let cases = vec![
        ("sched.json", sched, "values[0]"),
        (
            "tau.json",
            set(
                "isolation_scheduled.json",
                "envelope_tau",
                &["envelope_tau_s"],
                -0.1,
            ),
            "envelope_tau_s",
        ),
        (
            "balance.json",
            set("isolation_balance.json", "gain", &["gain"], 2.0),
            "gain",
        ),
    ];
    for (name, v, needle) in cases {
        let p = t.path().join(name);
        std::fs::write(&p, serde_json::to_string_pretty(&v).unwrap()).unwrap();
        let e = refused(&["verify", p.to_str().unwrap()], &[needle]);
        assert!(e.contains("invalid controller"), "{e}");
        let out = t.path().join(format!("{name}.h"));
        refused(
            &[
                "export",
                p.to_str().unwrap(),
                "--format",
                "c",
                "--out",
                out.to_str().unwrap(),
            ],
            &[needle],
        );
        assert!(!out.exists());
        refused(&["simulate", "--gains", p.to_str().unwrap()], &[needle]);
    }
}

#[test]
fn defect_5_a_run_up_ramp_of_zero_seconds_is_refused() {
    refused(
        &["simulate", "--run-up-from", "0", "--ramp", "0"],
        &["ramp_s"],
    );
}

#[test]
fn defect_6_base_tables_get_the_rigs_controller_validation() {
    let t = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(root().join("configs/isolation_balance.toml")).unwrap();
    assert!(text.contains("[base]"));
    let bad = text.replacen("gain = 1.0", "gain = 2.0", 1);
    assert_ne!(bad, text, "the shipped base has gain = 1.0");
    let cfg = config(t.path(), "bal.toml", &bad);
    let dir = t.path().join("o");
    refused(&super::common::tune_args(&cfg, &dir), &["base.gain"]);
    assert!(!dir.exists());
}

#[test]
fn defect_7_all_zero_frequency_weights_are_refused() {
    let t = tempfile::tempdir().unwrap();
    let obj = std::fs::read_to_string(root().join("objectives/thesis_rms_peak.toml")).unwrap();
    let n = obj
        .lines()
        .find(|l| l.starts_with("frequencies_hz"))
        .map(|l| l.matches(',').count() + 1)
        .unwrap();
    let zeros = vec!["0.0"; n].join(", ");
    let p = t.path().join("zero.toml");
    let bad = obj.replacen(
        "aggregate = \"weighted-sum\"",
        &format!("frequency_weights = [{zeros}]\naggregate = \"mean\""),
        1,
    );
    assert_ne!(bad, obj);
    std::fs::write(&p, bad).unwrap();
    refused(
        &["study", "--objective", p.to_str().unwrap()],
        &["frequency_weights"],
    );
}

/// Restarts and the last generation never spend past `max_evaluations` (6 runs of 30
/// evaluations spent 48; 625 of 600 without a local phase), and `runs` has a bound.
#[test]
fn defect_8_restarts_and_the_last_generation_never_overspend() {
    use mrtune::ga::samples::{Function, TestProblem};
    use mrtune::ga::{Engine, GaConfig, Problem, Quiet, Termination};
    for (pop, runs, budget) in [
        (5usize, Some(6u32), 30u64),
        (25, None, 600),
        (40, None, 700),
    ] {
        let p = TestProblem::new(Function::Sphere, 4);
        let cfg = GaConfig {
            population: pop,
            restarts: runs.map(|r| mrtune::ga::restarts::Restarts { runs: r }),
            termination: Termination {
                max_evaluations: Some(budget),
                ..Termination::default()
            },
            ..GaConfig::default()
        };
        let mut e = Engine::new(cfg, p.genes().clone(), 3, &[]).unwrap();
        let r = e.run(&p, &mut Quiet, None);
        assert!(
            r.evaluations <= budget,
            "population {pop}, runs {runs:?}: {} of {budget}",
            r.evaluations
        );
    }
    let too_many = GaConfig {
        population: 10,
        restarts: Some(mrtune::ga::restarts::Restarts { runs: 6 }),
        termination: Termination {
            max_evaluations: Some(30),
            ..Termination::default()
        },
        ..GaConfig::default()
    };
    let e = too_many.validate().unwrap_err().to_string();
    assert!(e.contains("restarts.runs") && e.contains("60"), "{e}");
    let huge = GaConfig {
        restarts: Some(mrtune::ga::restarts::Restarts { runs: 5_000_000 }),
        termination: Termination {
            max_generations: Some(3),
            ..Termination::default()
        },
        ..GaConfig::default()
    };
    let e = huge.validate().unwrap_err().to_string();
    assert!(e.contains("1000"), "the bound is stated: {e}");
}

#[test]
fn defect_9_gene_ranges_beyond_physical_limits_are_refused() {
    let t = tempfile::tempdir().unwrap();
    for (file, from, to, key) in [
        (
            "isolation_scheduled.toml",
            "value1 = { lo = 0.0, hi = 1.5 }",
            "value1 = { lo = 0.0, hi = 2.0 }",
            "genome.value1",
        ),
        (
            "isolation_scheduled.toml",
            "envelope_tau = { lo = 0.005, hi = 0.5, scale = \"log\" }",
            "envelope_tau = { lo = 0.0, hi = 0.5 }",
            "genome.envelope_tau",
        ),
    ] {
        let text = std::fs::read_to_string(root().join("configs").join(file)).unwrap();
        assert!(text.contains(from), "{file} holds `{from}`");
        let cfg = config(t.path(), "g.toml", &text.replace(from, to));
        let dir = t.path().join("o");
        refused(&super::common::tune_args(&cfg, &dir), &[key]);
        assert!(!dir.exists());
    }
}

#[test]
fn defect_10_silently_accepted_values_are_refused() {
    let t = tempfile::tempdir().unwrap();
    let quick = std::fs::read_to_string(root().join("configs/quick.toml")).unwrap();
    for (edit, key) in [
        ("max_generations = 12", "target_cost = nan"),
        ("max_generations = 12", "max_evaluations = 0"),
    ] {
        let cfg = config(
            t.path(),
            "q.toml",
            &quick.replace(edit, &format!("{edit}\n{key}")),
        );
        let dir = t.path().join("o");
        let k = key.split(' ').next().unwrap();
        refused(&super::common::tune_args(&cfg, &dir), &[k]);
        assert!(!dir.exists());
    }
    let obj = std::fs::read_to_string(root().join("objectives/pareto_rms_current.toml")).unwrap();
    let p = t.path().join("ref.toml");
    let bad = if obj.contains("reference") {
        obj.lines()
            .map(|l| {
                if l.trim_start().starts_with("reference") {
                    "reference = [-1.0, -1.0]".to_string()
                } else {
                    l.to_string()
                }
            })
            .collect::<Vec<_>>()
            .join("\n")
    } else {
        obj.replace("[pareto]", "[pareto]\nreference = [-1.0, -1.0]")
    };
    std::fs::write(&p, bad).unwrap();
    refused(
        &["study", "--objective", p.to_str().unwrap()],
        &["pareto.reference[0]"],
    );
    refused(
        &[
            "sweep",
            root().join("results/golden/pid.json").to_str().unwrap(),
            "--points",
            "100000000",
        ],
        &["--points"],
    );
}

#[test]
fn defect_11_a_run_with_no_feasible_point_exits_non_zero_with_the_reasons() {
    let t = tempfile::tempdir().unwrap();
    let cfg = super::hardening::worker_config(t.path(), "inf.toml", &["infeasible"], 3, 30.0);
    let dir = t.path().join("o");
    let o = super::common::tune(&cfg, &dir);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(e.contains("no feasible point"), "{e}");
    assert!(e.contains("× violation 1"), "the reasons are counted: {e}");
}

#[test]
fn defect_13_messages_name_what_was_expected() {
    let t = tempfile::tempdir().unwrap();
    // a rule label typo names the labels
    let text = std::fs::read_to_string(root().join("configs/fuzzy_pid.toml")).unwrap();
    if let Some(i) = text.find("\"M\"") {
        let mut bad = text.clone();
        bad.replace_range(i..i + 3, "\"X\"");
        let cfg = config(t.path(), "label.toml", &bad);
        refused(
            &[
                "tune",
                cfg.to_str().unwrap(),
                "--out",
                t.path().join("a").to_str().unwrap(),
            ],
            &["unknown rule label `X`", "\"S\", \"M\" or \"B\""],
        );
    }
    // an external objective table with a typo names the key
    let cfg = super::hardening::worker_config(t.path(), "ext.toml", &[], 3, 30.0);
    let text = std::fs::read_to_string(&cfg)
        .unwrap()
        .replace("retries = 1", "retrys = 1");
    std::fs::write(&cfg, text).unwrap();
    let e = refused(
        &[
            "tune",
            cfg.to_str().unwrap(),
            "--out",
            t.path().join("b").to_str().unwrap(),
        ],
        &["retrys"],
    );
    assert!(!e.contains("did not match any variant"), "{e}");
    // report of a missing folder: bad input, not an I/O failure about the lock
    let e = refused(
        &["report", t.path().join("nope").to_str().unwrap()],
        &["no such results folder"],
    );
    assert!(!e.contains(".mrtune.lock"), "{e}");
}

/// SIGTERM during a tuning run of the band objective (whose baselines, sensitivity and
/// report take seconds): exit 143 soon after the signal, with the checkpoint, best.json and a
/// short summary written, and `mrtune report` completing the folder afterwards. The bound is
/// generous (10 s; about 10 s before the change, 0.35 s measured after it: the lane batches
/// already running finish, the rest of the generation is given up, best.json is re-scored),
/// so a loaded machine does not make it flaky.
#[test]
fn defect_12_sigterm_ends_a_run_promptly_and_report_finishes_it() {
    use std::process::Stdio;
    use std::time::{Duration, Instant};
    let t = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(root().join("configs/isolation_scheduled.toml")).unwrap();
    let cfg = config(
        t.path(),
        "band.toml",
        &text
            .replace("max_generations = 30", "max_generations = 400")
            .replace("checkpoint_every = 5", "checkpoint_every = 1")
            .replace("plots = true", "plots = false"),
    );
    let dir = t.path().join("o");
    let mut child = super::cli::mrtune()
        .args([
            "tune",
            cfg.to_str().unwrap(),
            "--out",
            dir.to_str().unwrap(),
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    super::tune::wait_for_progress(&dir, 2, &mut child);
    let sent = Instant::now();
    unsafe {
        libc::kill(child.id() as i32, libc::SIGTERM);
    }
    let status = child.wait().unwrap();
    let took = sent.elapsed();
    assert_eq!(status.code(), Some(143));
    assert!(took < Duration::from_secs(10), "exit took {took:?}");
    for f in ["checkpoint.bin", "best.json", "summary.md"] {
        assert!(dir.join(f).exists(), "{f}");
    }
    assert!(!dir.join("report.html").exists());
    let summary = std::fs::read_to_string(dir.join("summary.md")).unwrap();
    assert!(summary.contains("mrtune report"), "{summary}");
    let o = run(&["report", dir.to_str().unwrap()]);
    super::common::assert_ok(&o);
    assert!(dir.join("report.html").exists());
    eprintln!("SIGTERM to exit: {took:?}");
}
