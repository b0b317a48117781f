//! End to end on configs/quick.toml: results folder, thread independence, kill + resume,
//! signals, verify, export, and bad run configs.

use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, Instant};

use super::cli::{mrtune, run, stderr};
pub use super::common::{quick, root, wait_for_progress};

fn tune(cfg: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "tune",
        cfg.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    run(&args)
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn quick_run_writes_a_complete_results_folder_and_threads_do_not_matter() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = quick(tmp.path(), "quick.toml", |t| t);
    let (a, b) = (tmp.path().join("t1"), tmp.path().join("t2"));
    let o = tune(&cfg, &a, &["--threads", "1"]);
    super::common::assert_ok(&o);
    let o2 = tune(&cfg, &b, &["--threads", "2"]);
    super::common::assert_ok(&o2);
    for f in [
        "best.json",
        "history.csv",
        "evaluations.jsonl",
        "config.resolved.toml",
    ] {
        assert_eq!(
            read(&a.join(f)),
            read(&b.join(f)),
            "{f} differs between 1 and 2 threads"
        );
    }
    // every file exists and parses
    let best: serde_json::Value = serde_json::from_str(&read(&a.join("best.json"))).unwrap();
    assert_eq!(best["controller"], "pid");
    assert_eq!(best["seed"], 7);
    assert_eq!(best["scenarios"].as_array().unwrap().len(), 2);
    assert!(best["objective"]["feasible"].as_bool().unwrap());
    let names: Vec<&str> = best["parameters"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["kp", "ki", "kd", "force_kp", "force_ki"]);
    let hist = read(&a.join("history.csv"));
    assert_eq!(
        hist.lines().count(),
        1 + 12,
        "header + one row per generation"
    );
    let evals = read(&a.join("evaluations.jsonl"));
    assert_eq!(evals.lines().count(), 12 * 16);
    for l in evals.lines() {
        let v: serde_json::Value = serde_json::from_str(l).unwrap();
        assert!(v["genes"]["kp"].is_f64() && v["metrics"].is_object());
    }
    let resolved: toml::Value = toml::from_str(&read(&a.join("config.resolved.toml"))).unwrap();
    assert_eq!(resolved["seed"].as_integer(), Some(7));
    assert!(read(&a.join("summary.md")).contains("| 10Hz | tuned |"));
    for png in [
        "convergence.png",
        "reductions.png",
        "time_5Hz.png",
        "time_10Hz.png",
    ] {
        let bytes = std::fs::read(a.join(png)).unwrap();
        assert!(bytes.len() > 1000 && bytes.starts_with(b"\x89PNG"), "{png}");
    }
    // warm start + elitism: the tuned gains are never worse than the untuned defaults
    let summary = read(&a.join("summary.md"));
    let untuned: f64 = summary
        .split("untuned base gains: J = ")
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .and_then(|x| x.parse().ok())
        .expect("summary states the untuned J");
    assert!(best["objective"]["cost"].as_f64().unwrap() <= untuned);

    // verify accepts the run's own gain set and rejects a perturbed one
    let v = run(&["verify", a.join("best.json").to_str().unwrap()]);
    assert_eq!(
        v.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&v.stdout)
    );
    let mut g: serde_json::Value = best.clone();
    let kp = g["controller_config"]["kp"].as_f64().unwrap();
    // both copies of kp move together (a gain set whose copies disagree is invalid, exit 2)
    g["controller_config"]["kp"] = serde_json::json!(kp * 1.01);
    g["parameters"][0]["value"] = serde_json::json!(kp * 1.01);
    let bad = tmp.path().join("perturbed.json");
    std::fs::write(&bad, serde_json::to_string(&g).unwrap()).unwrap();
    let v = run(&["verify", bad.to_str().unwrap()]);
    assert_eq!(v.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&v.stdout).contains("FAIL"));

    // export round trips (text formats parse back to the same values, bit for bit)
    let values: Vec<f64> = best["parameters"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["value"].as_f64().unwrap())
        .collect();
    let exp = |f: &str| {
        let o = run(&[
            "export",
            a.join("best.json").to_str().unwrap(),
            "--format",
            f,
        ]);
        assert!(o.status.success(), "{f}: {}", stderr(&o));
        String::from_utf8(o.stdout).unwrap()
    };
    let j: serde_json::Value = serde_json::from_str(&exp("json")).unwrap();
    let t: toml::Value = toml::from_str(&exp("toml")).unwrap();
    let c = exp("csv");
    let rows: Vec<Vec<&str>> = c.lines().skip(1).map(|l| l.split(',').collect()).collect();
    for (k, name) in names.iter().enumerate() {
        assert_eq!(
            j["parameters"][name]["value"].as_f64().unwrap().to_bits(),
            values[k].to_bits()
        );
        assert_eq!(
            t["parameters"][name].as_float().unwrap().to_bits(),
            values[k].to_bits()
        );
        assert_eq!(rows[k][0], *name);
        assert_eq!(
            rows[k][1].parse::<f64>().unwrap().to_bits(),
            values[k].to_bits()
        );
    }
    let m = exp("matlab");
    assert!(m.contains("gains = struct();") && m.contains("gains.kp = "));
    let h = exp("c");
    assert!(h.contains("#ifndef MRTUNE_GAINS_H") && h.contains("static const double MRTUNE_KI = "));
    // export never overwrites a file
    let out = tmp.path().join("g.h");
    std::fs::write(&out, "mine").unwrap();
    let o = run(&[
        "export",
        a.join("best.json").to_str().unwrap(),
        "--format",
        "c",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(read(&out), "mine");

    // an existing results folder is never overwritten without --force
    let o = tune(&cfg, &a, &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("refusing to overwrite"));
    assert_eq!(read(&a.join("history.csv")), hist);
}

/// The quick run over 40 generations, with short runs (`common::quick_short`): a run to
/// interrupt.
fn longer(dir: &Path) -> PathBuf {
    super::common::quick_short(dir, "long.toml", |t| {
        t.replace("max_generations = 12", "max_generations = 40")
            .replace("plots = true", "plots = false")
    })
}

#[test]
fn killed_and_resumed_run_ends_bit_identical() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = longer(tmp.path());
    let full = tmp.path().join("full");
    let o = tune(&cfg, &full, &["--threads", "2"]);
    super::common::assert_ok(&o);

    let cut = tmp.path().join("cut");
    let mut child = mrtune()
        .args([
            "tune",
            cfg.to_str().unwrap(),
            "--out",
            cut.to_str().unwrap(),
            "--threads",
            "1",
        ])
        .stderr(Stdio::null())
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    wait_for_progress(&cut, 8, &mut child);
    child.kill().unwrap(); // SIGKILL: no chance to save anything
    child.wait().unwrap();
    assert!(!cut.join("best.json").exists(), "killed before the end");
    let o = super::common::resume(&cut, &["--threads", "2"]);
    super::common::assert_ok(&o);
    for f in ["best.json", "history.csv", "evaluations.jsonl"] {
        assert_eq!(
            read(&full.join(f)),
            read(&cut.join(f)),
            "{f} after kill + resume"
        );
    }
}

/// `checkpoint.cache` and `history.csv`, which a run appends to, removed under it: the run
/// writes them again whole from what it holds, ends as an untouched run does, and resumes.
#[test]
fn a_run_whose_appended_files_are_removed_under_it_writes_them_again() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = longer(tmp.path());
    let full = tmp.path().join("full");
    assert!(tune(&cfg, &full, &[]).status.success());
    let cut = tmp.path().join("cut");
    let mut child = super::common::spawn_tune_quiet(&cfg, &cut);
    wait_for_progress(&cut, 8, &mut child);
    std::fs::remove_file(cut.join("checkpoint.cache")).unwrap();
    std::fs::remove_file(cut.join("history.csv")).unwrap();
    assert!(child.wait().unwrap().success());
    for f in ["best.json", "history.csv"] {
        assert_eq!(read(&full.join(f)), read(&cut.join(f)), "{f}");
    }
    super::common::assert_ok(&super::common::resume(&cut, &[]));
    assert_eq!(
        read(&full.join("history.csv")),
        read(&cut.join("history.csv"))
    );
}

#[test]
fn sigint_and_sigterm_save_and_exit_130_and_143() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = longer(tmp.path());
    let full = tmp.path().join("full");
    assert!(tune(&cfg, &full, &[]).status.success());
    for (sig, code) in [("INT", 130), ("TERM", 143)] {
        let dir = tmp.path().join(format!("sig{sig}"));
        let mut child = super::common::spawn_tune_quiet(&cfg, &dir);
        wait_for_progress(&dir, 4, &mut child);
        let ok = std::process::Command::new("kill")
            .args([&format!("-{sig}"), &child.id().to_string()])
            .status()
            .unwrap();
        assert!(ok.success());
        let st = child.wait().unwrap();
        assert_eq!(st.code(), Some(code), "SIG{sig}");
        assert!(dir.join("summary.md").exists() && dir.join("checkpoint.bin").exists());
        let o = super::common::resume(&dir, &[]);
        super::common::assert_ok(&o);
        assert_eq!(
            read(&full.join("best.json")),
            read(&dir.join("best.json")),
            "SIG{sig} + resume"
        );
    }
}

#[test]
fn truncated_checkpoint_is_a_clear_error_and_is_left_alone() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = super::common::quick_no_plots(tmp.path());
    let out = tmp.path().join("r");
    assert!(tune(&cfg, &out, &[]).status.success());
    let cp = out.join("checkpoint.bin");
    let bytes = std::fs::read(&cp).unwrap();
    std::fs::write(&cp, &bytes[..bytes.len() / 2]).unwrap();
    let o = super::common::resume(&out, &[]);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(
        e.contains("checkpoint.bin") && e.contains("truncated"),
        "{e}"
    );
    assert_eq!(std::fs::read(&cp).unwrap().len(), bytes.len() / 2);
}

/// The checkpoint's cache log cut short or deleted: a clear error naming both files, exit 2,
/// and both left as they were; a tail past the checkpoint's mark (a save killed between its
/// two writes) is dropped and the resumed run ends where the uninterrupted one did.
#[test]
fn a_damaged_cache_log_is_a_clear_error_and_is_left_alone() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = super::common::quick_no_plots(tmp.path());
    let out = tmp.path().join("r");
    assert!(tune(&cfg, &out, &[]).status.success());
    let (cp, log) = (out.join("checkpoint.bin"), out.join("checkpoint.cache"));
    let (cp_bytes, log_bytes) = (std::fs::read(&cp).unwrap(), std::fs::read(&log).unwrap());
    let best = read(&out.join("best.json"));
    std::fs::write(&log, &log_bytes[..log_bytes.len() - 5]).unwrap();
    let o = super::common::resume(&out, &[]);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(
        e.contains("checkpoint.bin") && e.contains("checkpoint.cache") && e.contains("truncated"),
        "{e}"
    );
    assert_eq!(std::fs::read(&log).unwrap().len(), log_bytes.len() - 5);
    std::fs::remove_file(&log).unwrap();
    let o = super::common::resume(&out, &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("missing"), "{}", stderr(&o));
    assert!(!log.exists() && std::fs::read(&cp).unwrap() == cp_bytes);
    // a torn record past the mark
    let mut torn = log_bytes.clone();
    torn.extend_from_slice(&[7u8; 13]);
    std::fs::write(&log, &torn).unwrap();
    let o = super::common::resume(&out, &[]);
    super::common::assert_ok(&o);
    assert_eq!(read(&out.join("best.json")), best);
    assert_eq!(
        std::fs::read(&log).unwrap(),
        log_bytes,
        "the tail was dropped"
    );
}

/// `history.csv` grows by the rows since the last checkpoint at each one: the file is byte
/// for byte the one a single save at the end writes, for the GA and for NSGA-II (whose
/// hypervolume column appears with its first non-NaN value), and the same after a resume.
#[test]
fn history_csv_appended_per_checkpoint_is_the_whole_file() {
    let tmp = tempfile::tempdir().unwrap();
    for (config, budget) in [("quick.toml", None), ("pareto_pid.toml", Some(240))] {
        let with_every = |every: u32| {
            move |t: String| {
                t.lines()
                    .map(|l| {
                        if l.starts_with("checkpoint_every") {
                            format!("checkpoint_every = {every}")
                        } else if l.starts_with("max_evaluations") && budget.is_some() {
                            format!("max_evaluations = {}", budget.unwrap())
                        } else {
                            l.replace("plots = true", "plots = false")
                        }
                    })
                    .collect::<Vec<_>>()
                    .join("\n")
            }
        };
        let each = super::common::shipped_short(tmp.path(), config, "each.toml", with_every(1));
        let once =
            super::common::shipped_short(tmp.path(), config, "once.toml", with_every(100_000));
        let (a, b) = (tmp.path().join("each"), tmp.path().join("once"));
        assert!(tune(&each, &a, &[]).status.success(), "{config}");
        assert!(tune(&once, &b, &[]).status.success(), "{config}");
        let h = read(&a.join("history.csv"));
        assert!(h.lines().count() > 5, "{config}: {h}");
        assert_eq!(h, read(&b.join("history.csv")), "{config}");
        // resumed (the run is finished: its results are rewritten), the same file again
        super::common::assert_ok(&super::common::resume(&a, &[]));
        assert_eq!(read(&a.join("history.csv")), h, "{config} after a resume");
        if budget.is_some() {
            assert!(h.lines().next().unwrap().ends_with(",hypervolume"), "{h}");
        }
        std::fs::remove_dir_all(&a).unwrap();
        std::fs::remove_dir_all(&b).unwrap();
    }
}

/// Each bad run config: a clear error naming the problem, exit 2, and nothing written.
#[test]
fn bad_run_configs_fail_cleanly_and_write_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    type Edit = Box<dyn Fn(String) -> String>;
    let cases: Vec<(&str, Edit, Vec<&str>, &str)> = vec![
        (
            "unknown.toml",
            Box::new(|t: String| {
                t.replace("warm_start = true", "warm_start = true\nwarm_stat = 1")
            }),
            vec![],
            "warm_stat",
        ),
        (
            "bounds.toml",
            Box::new(|t: String| {
                t.replace(
                    "kp = { lo = 0.0, hi = 30.0 }",
                    "kp = { lo = 40.0, hi = 30.0 }",
                )
            }),
            vec![],
            "genome.kp",
        ),
        (
            "gene.toml",
            Box::new(|t: String| t.replace("kd = { value = 0.0 }", "kq = { value = 0.0 }")),
            vec![],
            "genome.kq",
        ),
        (
            "missing.toml",
            Box::new(|t: String| t.replace("thesis_rms_peak.toml", "nope.toml")),
            vec![],
            "nope.toml",
        ),
        (
            "budget.toml",
            Box::new(|t: String| t),
            vec!["--max-time", "eight hours"],
            "--max-time",
        ),
        (
            "ga.toml",
            Box::new(|t: String| t.replace("population = 16", "population = 1")),
            vec![],
            "population",
        ),
    ];
    for (name, edit, extra, needle) in cases {
        let cfg = quick(tmp.path(), name, edit);
        let out = tmp.path().join(format!("out-{name}"));
        let o = tune(&cfg, &out, &extra);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{name}: {e}");
        assert!(
            e.contains(needle),
            "{name}: message must contain `{needle}`: {e}"
        );
        assert!(!out.exists(), "{name}: wrote {}", out.display());
    }
    let o = run(&[
        "tune",
        "/nonexistent/run.toml",
        "--out",
        tmp.path().join("x").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("/nonexistent/run.toml"));
}

/// The committed golden gain sets still reproduce bit for bit.
#[test]
fn golden_gain_sets_verify() {
    let dir = root().join("results/golden");
    let files: Vec<String> = std::fs::read_dir(&dir)
        .map(|d| {
            d.filter_map(|e| e.ok())
                .map(|e| e.path())
                .filter(|p| p.extension().is_some_and(|x| x == "json"))
                .map(|p| p.to_str().unwrap().to_string())
                .collect()
        })
        .unwrap_or_default();
    assert!(
        files.len() >= 2,
        "golden PID and fuzzy-PID gain sets are committed"
    );
    let mut args = vec!["verify"];
    args.extend(files.iter().map(String::as_str));
    let o = run(&args);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        stderr(&o)
    );
}

/// A run stopped by its wall-clock budget says so, and `--resume --max-time` continues it to
/// its generation limit.
#[test]
fn time_budget_stops_and_a_new_budget_continues() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = super::common::quick_no_plots(tmp.path());
    let out = tmp.path().join("r");
    let o = tune(&cfg, &out, &["--max-time", "1ms"]);
    super::common::assert_ok(&o);
    let best: serde_json::Value = serde_json::from_str(&read(&out.join("best.json"))).unwrap();
    assert_eq!(best["termination"], "wall-clock budget spent");
    assert!(best["generations"].as_u64().unwrap() < 12);
    let o = super::common::resume(&out, &["--max-time", "1h"]);
    super::common::assert_ok(&o);
    let best: serde_json::Value = serde_json::from_str(&read(&out.join("best.json"))).unwrap();
    assert_eq!(best["termination"], "maximum generations reached");
    assert_eq!(best["generations"], 12);
    assert_eq!(read(&out.join("history.csv")).lines().count(), 13);
}

/// `[optimizer] kind = "cmaes"` and `"shade"` run through the same executor: the results
/// folder is complete, the summary and `best.json` name the algorithm, the gain set verifies,
/// and 1 and 2 threads give the same files. Setting it twice is refused, and so are bad
/// CMA-ES settings.
#[test]
fn optimizer_section_selects_the_algorithm() {
    let tmp = tempfile::tempdir().unwrap();
    for kind in ["cmaes", "shade"] {
        let cfg = super::common::quick_short(tmp.path(), &format!("{kind}.toml"), |t| {
            t.replace(
                "[genome]",
                &format!("[optimizer]\nkind = \"{kind}\"\n\n[genome]"),
            )
            .replace("plots = true", "plots = false")
        });
        let (a, b) = (
            tmp.path().join(format!("{kind}1")),
            tmp.path().join(format!("{kind}2")),
        );
        let o = tune(&cfg, &a, &["--threads", "1"]);
        assert!(o.status.success(), "{kind}: {}", stderr(&o));
        assert!(tune(&cfg, &b, &["--threads", "2"]).status.success());
        for f in ["best.json", "history.csv", "evaluations.jsonl"] {
            assert_eq!(read(&a.join(f)), read(&b.join(f)), "{kind}: {f}");
        }
        let best: serde_json::Value = serde_json::from_str(&read(&a.join("best.json"))).unwrap();
        assert_eq!(best["optimizer"]["kind"], kind);
        assert!(read(&a.join("summary.md")).contains(&format!("algorithm `{kind}`")));
        let v = run(&["verify", a.join("best.json").to_str().unwrap()]);
        assert_eq!(v.status.code(), Some(0));
    }
    let twice = quick(tmp.path(), "twice.toml", |t| {
        t.replace("[genome]", "[optimizer]\nkind = \"cmaes\"\n\n[genome]")
            .replace(
                "population = 16",
                "population = 16\nalgorithm = { kind = \"shade\" }",
            )
    });
    let o = tune(&twice, &tmp.path().join("x"), &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("set twice"), "{}", stderr(&o));
    // CMA-ES's own settings: an unknown restart policy and an out-of-range factor
    for (name, line, needle) in [
        (
            "policy",
            "restarts = \"bipopp\"",
            "unknown variant `bipopp`",
        ),
        (
            "factor",
            "population_factor = 50.0",
            "population_factor = 50 must be in [1, 10]",
        ),
    ] {
        let cfg = quick(tmp.path(), &format!("{name}.toml"), |t| {
            t.replace(
                "[genome]",
                &format!("[optimizer]\nkind = \"cmaes\"\n{line}\n\n[genome]"),
            )
        });
        let out = tmp.path().join(name);
        let o = tune(&cfg, &out, &[]);
        assert_eq!(o.status.code(), Some(2), "{name}");
        assert!(stderr(&o).contains(needle), "{name}: {}", stderr(&o));
        assert!(!out.exists(), "{name}: nothing written");
    }
}

/// `mrtune status` reads a run in progress without disturbing it, then the stopped and the
/// finished run; a default results folder is linked as `results/latest`, and `run.json`
/// records the wall time.
#[test]
fn status_reports_a_running_and_a_finished_run() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = quick(tmp.path(), "long.toml", |t| {
        t.replace("max_generations = 12", "max_generations = 100000")
            .replace("checkpoint_every = 2", "checkpoint_every = 1")
            .replace("plots = true", "plots = false")
    });
    let mut child = mrtune()
        .current_dir(tmp.path())
        .args(["tune", cfg.to_str().unwrap()])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let latest = tmp.path().join("results/latest");
    let t0 = Instant::now();
    while std::fs::read_to_string(latest.join("history.csv")).map_or(0, |h| h.lines().count()) < 3 {
        assert!(t0.elapsed() < Duration::from_secs(120), "no progress");
        std::thread::sleep(Duration::from_millis(50));
    }
    let o = run(&["status", latest.to_str().unwrap()]);
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    super::common::assert_ok(&o);
    assert!(
        out.contains(&format!("running (pid {})", child.id())),
        "{out}"
    );
    assert!(
        out.contains("of 100000") && out.contains("best J = "),
        "{out}"
    );
    assert!(out.contains("kp = "), "{out}");
    assert!(
        child.try_wait().unwrap().is_none(),
        "the run was not disturbed"
    );
    child.kill().unwrap();
    child.wait().unwrap();
    let o = run(&["status", latest.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&o.stdout).contains("not running"));
    // a finished run
    let q = super::common::quick_no_plots(tmp.path());
    let dir = tmp.path().join("done");
    assert!(tune(&q, &dir, &[]).status.success());
    let o = run(&["status", dir.to_str().unwrap()]);
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        out.contains("finished: maximum generations reached"),
        "{out}"
    );
    assert!(out.contains("generation 12 of 12"), "{out}");
    let info: serde_json::Value = serde_json::from_str(&read(&dir.join("run.json"))).unwrap();
    assert!(info["wall_time_s"].as_f64().unwrap() > 0.0);
    let o = run(&["status", tmp.path().to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "not a results folder");
}

/// Every results folder gets a self-contained `report.html`: its sections, the tuned row
/// against every baseline, the sensitivity rows (4 per tuned gene), every SVG plot inline,
/// balanced tags and no reference to anything outside the page. `mrtune report DIR` rewrites
/// the same bytes from the folder's files. `summary.md` carries the baseline comparison.
#[test]
fn report_html_is_complete_self_contained_and_reproducible() {
    let t = tempfile::tempdir().unwrap();
    let cfg = quick(t.path(), "q.toml", |s| s);
    let out = t.path().join("out");
    let o = tune(&cfg, &out, &[]);
    super::common::assert_ok(&o);
    let page = read(&out.join("report.html"));
    for id in ["run", "gains", "baselines", "sensitivity", "plots"] {
        assert!(
            page.contains(&format!("<section id=\"{id}\">")),
            "section {id}"
        );
    }
    assert!(page.contains("class=\"tuned\""));
    assert!(page.contains("passive-on (I_max)") && page.contains("best constant current"));
    let svgs = std::fs::read_dir(&out)
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .file_name()
                .to_string_lossy()
                .ends_with(".svg")
        })
        .count();
    assert!(svgs >= 4, "{svgs} SVG plots");
    // the plots plus the tornado
    assert_eq!(page.matches("<svg").count(), svgs + 1);
    let sens: serde_json::Value =
        serde_json::from_str(&read(&out.join("sensitivity.json"))).unwrap();
    let best: serde_json::Value = serde_json::from_str(&read(&out.join("best.json"))).unwrap();
    let tuned = best["parameters"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|p| p["tuned"] == true)
        .count();
    assert_eq!(sens["rows"].as_array().unwrap().len(), 4 * tuned);
    for tag in ["section", "table", "tr", "figure", "svg", "ul", "p"] {
        let open =
            page.matches(&format!("<{tag}>")).count() + page.matches(&format!("<{tag} ")).count();
        let close = page.matches(&format!("</{tag}>")).count();
        assert_eq!(open, close, "<{tag}> balanced");
    }
    for attr in ["src=", "href=", "<link", "<script", "url("] {
        assert!(!page.contains(attr), "external reference `{attr}`");
    }
    let summary = read(&out.join("summary.md"));
    assert!(summary.contains("## Against every baseline on the same objective"));
    assert!(summary.contains("| range | on a bound |"));
    std::fs::remove_file(out.join("report.html")).unwrap();
    let o = run(&["report", out.to_str().unwrap()]);
    super::common::assert_ok(&o);
    assert_eq!(
        read(&out.join("report.html")),
        page,
        "report DIR rewrites the same page"
    );
}
