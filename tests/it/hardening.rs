//! Regression tests of the hardening issue: misbehaving external workers, the results-folder
//! lock, `--force`, resume before the first checkpoint, and signals while waiting on workers.
//! Each test is named after what broke. None of them measures speed: waits are bounded by
//! generous deadlines, so a loaded machine makes them slower, not red.

use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, Instant};

use super::cli::{mrtune, run, stderr};
pub(super) use super::common::{root, worker_config};

/// configs/quick.toml without plots (see `tune::quick`), optionally edited.
fn quick(dir: &Path, name: &str, edit: impl Fn(String) -> String) -> PathBuf {
    super::tune::quick(dir, name, |t| {
        edit(t.replace("plots = true", "plots = false"))
    })
}

fn failures(out: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(out.join("evaluations.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|v| v["feasible"] == false)
        .collect()
}

/// Starts `mrtune ARGS` in the background with its output discarded.
fn spawn_quiet(args: &[&str]) -> std::process::Child {
    mrtune()
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn mrtune")
}

fn wait_until(what: &str, limit: Duration, mut done: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !done() {
        assert!(t0.elapsed() < limit, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(25));
    }
}

/// Item 1: a worker that printed without a newline grew `tune` without bound. Now the line is
/// capped, the worker is replaced, and the candidate carries the reason; the run completes.
#[test]
fn endless_worker_line_is_capped_and_the_run_completes() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = worker_config(tmp.path(), "endless.toml", &["endless"], 3, 30.0);
    let out = tmp.path().join("o");
    let o = super::common::tune(&cfg, &out);
    super::common::assert_ok(&o);
    let failed = failures(&out);
    assert!(!failed.is_empty(), "x0 > 1.8 occurs in generation 0");
    for f in &failed {
        assert!(f["genes"]["x0"].as_f64().unwrap() > 1.8);
        let why = f["failure"].as_str().unwrap();
        assert!(
            why.contains("longer than 100000 bytes"),
            "the reason names the cap: {why}"
        );
    }
}

/// Item 2: lines with other ids restarted the wait, so the timeout never fired. The deadline
/// now belongs to the request; with no valid answer ever, item 3's abort follows.
/// Items 3: a worker that can never answer ended each candidate as infeasible, forever. Now the
/// run aborts with exit 2, the command, and the stderr tail, and leaves no folder behind.
#[test]
fn worker_that_never_answers_aborts_the_run_with_its_stderr() {
    let tmp = tempfile::tempdir().unwrap();
    for (mode, last, tail) in [
        (
            "chatty",
            "no answer within 0.5 s",
            "(nothing: the worker wrote nothing",
        ),
        ("dead", "worker exited", "cannot load model 'rig.slx'"),
    ] {
        let cfg = worker_config(tmp.path(), &format!("{mode}.toml"), &[mode], 50, 0.5);
        let out = tmp.path().join(mode);
        let t0 = Instant::now();
        let o = super::common::tune(&cfg, &out);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{mode}: {e}");
        assert!(e.contains("never gave a valid answer"), "{mode}: {e}");
        assert!(
            e.contains("rosenbrock_worker.py"),
            "{mode}: names the command: {e}"
        );
        assert!(e.contains(last), "{mode}: {e}");
        assert!(e.contains(tail), "{mode}: stderr tail: {e}");
        assert!(!out.exists(), "{mode}: no results folder is left behind");
        // 50 generations x 30 candidates at 0.5 s each would be minutes
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "{mode}: aborted early"
        );
    }
}

fn alive(pid: u32) -> bool {
    // a zombie (State: Z) has exited; only its parent, now init, has still to reap it
    std::fs::read_to_string(format!("/proc/{pid}/status")).is_ok_and(|s| {
        !s.lines()
            .any(|l| l.starts_with("State:") && l.contains('Z'))
    })
}

/// Item 4: SIGKILL of `tune` left its workers running. Now they die with it.
#[test]
#[cfg(target_os = "linux")]
fn workers_die_when_tune_is_killed() {
    let tmp = tempfile::tempdir().unwrap();
    let pids = tmp.path().join("pids");
    let cfg = worker_config(
        tmp.path(),
        "pid.toml",
        &["pid", pids.to_str().unwrap()],
        100_000,
        30.0,
    );
    let mut child = mrtune()
        .args(["tune", cfg.to_str().unwrap(), "--out"])
        .arg(tmp.path().join("o"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let read_pids = || -> Vec<u32> {
        std::fs::read_to_string(&pids)
            .unwrap_or_default()
            .lines()
            .filter_map(|l| l.trim().parse().ok())
            .collect()
    };
    wait_until("two workers", Duration::from_secs(60), || {
        read_pids().len() >= 2
    });
    let workers = read_pids();
    assert!(workers.iter().all(|&p| alive(p)));
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    wait_until("the workers to die", Duration::from_secs(30), || {
        workers.iter().all(|&p| !alive(p))
    });
}

/// Item 5: one invalid UTF-8 line ended `eval` with exit 3. It is now a bad line like any other.
#[test]
fn invalid_utf8_line_gets_an_error_answer_and_eval_keeps_serving() {
    use std::io::Write;
    let tmp = tempfile::tempdir().unwrap();
    let cfg = quick(tmp.path(), "q.toml", |t| t);
    let mut child = super::common::spawn_eval(&cfg);
    let mut stdin = child.stdin.take().unwrap();
    stdin
        .write_all(b"{\"id\":1,\"genes\":[10,2000]}\n\xff\xfe\n{\"id\":3,\"genes\":[10,2000]}\n")
        .unwrap();
    drop(stdin);
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let lines: Vec<serde_json::Value> = String::from_utf8(o.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 3);
    assert_eq!(lines[0]["id"], 1);
    assert!(lines[0]["cost"].is_f64());
    assert_eq!(lines[1]["line"], 2);
    assert!(lines[1]["error"].as_str().unwrap().contains("UTF-8"));
    assert_eq!(lines[2]["id"], 3);
    assert_eq!(lines[2]["cost"], lines[0]["cost"]);
}

/// Item 6: two runs could write one folder at once. The second is refused with the holder's pid.
#[test]
fn a_results_folder_is_locked_for_the_whole_run() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = worker_config(tmp.path(), "ok.toml", &["ok"], 100_000, 30.0);
    let out = tmp.path().join("o");
    let mut first = spawn_quiet(&super::common::tune_args(&cfg, &out));
    wait_until("the first checkpoint", Duration::from_secs(60), || {
        out.join("checkpoint.bin").exists()
    });
    let pid = first.id().to_string();
    for args in [
        vec![
            "tune",
            cfg.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        vec![
            "tune",
            cfg.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--force",
            "--seed",
            "9",
        ],
        vec!["tune", "--resume", out.to_str().unwrap()],
    ] {
        let o = run(&args);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {e}");
        assert!(e.contains("in use by another mrtune run"), "{e}");
        assert!(e.contains(&format!("pid {pid}")), "{e}");
    }
    assert!(first.try_wait().unwrap().is_none(), "the owner runs on");
    // the owner's files were not touched by the refused --force (same seed in its config)
    let resolved = std::fs::read_to_string(out.join("config.resolved.toml")).unwrap();
    assert!(resolved.contains("seed = 3"));
    first.kill().unwrap();
    first.wait().unwrap();
    // the kernel released the lock with the process: the folder can be resumed
    let o = super::common::resume(&out, &["--max-time", "1s"]);
    super::common::assert_ok(&o);
}

/// Item 7: `--force` kept the old run's files, and `verify` passed a stale `best.json`. It now
/// removes what a run writes, and leaves the user's own files alone.
#[test]
fn force_clears_the_previous_runs_files_only() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = quick(tmp.path(), "q.toml", |t| t);
    let out = tmp.path().join("o");
    let o = super::common::tune(&cfg, &out);
    super::common::assert_ok(&o);
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    std::fs::write(out.join("time_99Hz.png"), "stale plot").unwrap();
    // a forced run that is stopped before it writes best.json
    let long = quick(tmp.path(), "long.toml", |t| {
        t.replace("max_generations = 12", "max_generations = 100000")
    });
    let mut child = mrtune()
        .args([
            "tune",
            long.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .args(["--force", "--seed", "11"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    wait_until(
        "the forced run's checkpoint",
        Duration::from_secs(120),
        || {
            std::fs::read_to_string(out.join("config.resolved.toml"))
                .is_ok_and(|t| t.contains("seed = 11"))
                && out.join("checkpoint.bin").exists()
        },
    );
    child.kill().unwrap();
    child.wait().unwrap();
    for stale in ["best.json", "summary.md", "time_99Hz.png"] {
        assert!(!out.join(stale).exists(), "{stale} of the old run is gone");
    }
    assert_eq!(
        std::fs::read_to_string(out.join("notes.txt")).unwrap(),
        "mine"
    );
    let o = run(&["verify", out.join("best.json").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "nothing stale left to verify");
}

/// Item 9: a run killed before its first checkpoint could neither be resumed nor rerun. It now
/// resumes from generation 0 and ends exactly where an uninterrupted run does.
#[test]
fn resume_before_the_first_checkpoint_starts_from_generation_zero() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = quick(tmp.path(), "q.toml", |t| {
        t.replace("checkpoint_every = 2", "checkpoint_every = 1000")
    });
    let full = tmp.path().join("full");
    assert!(super::common::tune(&cfg, &full).status.success());
    // what a kill before the first checkpoint leaves: the resolved config, a partial log
    let cut = tmp.path().join("cut");
    std::fs::create_dir(&cut).unwrap();
    std::fs::copy(
        full.join("config.resolved.toml"),
        cut.join("config.resolved.toml"),
    )
    .unwrap();
    let first_line = std::fs::read_to_string(full.join("evaluations.jsonl"))
        .unwrap()
        .lines()
        .next()
        .unwrap()
        .to_string();
    std::fs::write(cut.join("evaluations.jsonl"), first_line + "\n").unwrap();
    let o = super::common::tune(&cfg, &cut);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("stopped before its first checkpoint"));
    assert!(stderr(&o).contains("--resume"));
    let o = super::common::resume(&cut, &[]);
    super::common::assert_ok(&o);
    assert!(stderr(&o).contains("from generation 0"));
    for f in ["best.json", "history.csv", "evaluations.jsonl"] {
        assert_eq!(
            std::fs::read_to_string(full.join(f)).unwrap(),
            std::fs::read_to_string(cut.join(f)).unwrap(),
            "{f}"
        );
    }
}

/// Item 10: with a hung worker, SIGTERM took the whole worker timeout to act. The wait now
/// watches the cancel flag: exit 143 with a checkpoint, long before the 120 s timeout.
#[test]
fn sigterm_while_waiting_on_a_hung_worker_acts_at_once() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = worker_config(tmp.path(), "hang.toml", &["hang"], 5, 120.0);
    let out = tmp.path().join("o");
    let mut child = spawn_quiet(&super::common::tune_args(&cfg, &out));
    // generation 0 holds candidates with x0 > 1.8, so a worker hangs within a moment
    std::thread::sleep(Duration::from_millis(1500));
    let t0 = Instant::now();
    let ok = std::process::Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(ok.success());
    let st = child.wait().unwrap();
    assert_eq!(st.code(), Some(143));
    assert!(
        t0.elapsed() < Duration::from_secs(60),
        "acted long before the 120 s worker timeout"
    );
    assert!(out.join("checkpoint.bin").exists());
}

/// Item 8: `verify` simulated `controller_config` while `export` wrote `parameters[]`; an edit
/// of one copy passed `verify` and reached the C header. Both now refuse a gain set whose
/// copies disagree, naming both values.
#[test]
fn gain_set_whose_two_copies_disagree_is_refused_by_verify_and_export() {
    let tmp = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(root().join("results/golden/pid.json")).unwrap();
    let mut g: serde_json::Value = serde_json::from_str(&text).unwrap();
    let kp = g["controller_config"]["kp"].as_f64().unwrap();
    g["parameters"][0]["value"] = serde_json::json!(56.4);
    let bad = tmp.path().join("edited.json");
    std::fs::write(&bad, serde_json::to_string(&g).unwrap()).unwrap();
    for args in [
        vec!["verify", bad.to_str().unwrap()],
        vec!["export", bad.to_str().unwrap(), "--format", "c"],
    ] {
        let o = run(&args);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {e}");
        assert!(o.stdout.is_empty(), "{args:?} wrote nothing");
        assert!(
            e.contains("kp = 56.4") && e.contains(&format!("kp = {kp}")),
            "{e}"
        );
        assert_eq!(e.matches("error:").count(), 1, "printed once: {e}");
    }
    // the untouched golden set still exports
    let o = run(&[
        "export",
        root().join("results/golden/pid.json").to_str().unwrap(),
        "--format",
        "c",
    ]);
    super::common::assert_ok(&o);
}

/// Items 11 and 12: inputs that were accepted (or blamed on the wrong key) and now get exit 2
/// with the right key or flag named, writing nothing.
#[test]
fn unchecked_inputs_are_refused_with_the_key_named() {
    let tmp = tempfile::tempdir().unwrap();
    let t = tmp.path();
    let rig = std::fs::read_to_string(root().join("configs/rig.toml")).unwrap();
    let dup = t.join("dup.toml");
    std::fs::write(&dup, rig.replacen("name = \"back\"", "name = \"front\"", 1)).unwrap();
    let fine_dt = t.join("dt.toml");
    std::fs::write(&fine_dt, rig.replacen("dt_s = 1.0e-4", "dt_s = 1e-12", 1)).unwrap();
    assert!(
        std::fs::read_to_string(&fine_dt).unwrap().contains("1e-12"),
        "the rig file spells dt_s as the test expects"
    );
    let cfg = |name: &str, from: &str, to: &str| {
        quick(t, name, |s| {
            assert!(s.contains(from), "{from}");
            s.replace(from, to)
        })
    };
    let pop = cfg("pop.toml", "population = 16", "population = 100000000000");
    let every = cfg("every.toml", "checkpoint_every = 2", "checkpoint_every = 0");
    let frozen = cfg(
        "frozen.toml",
        "kp = { lo = 0.0, hi = 30.0 }\nki = { lo = 10.0, hi = 5000.0, scale = \"log\" }",
        "kp = { value = 10.0 }\nki = { value = 2000.0 }",
    );
    let quickp = quick(t, "q.toml", |s| s);
    let out = t.join("never");
    let o = out.to_str().unwrap();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["tune", pop.to_str().unwrap(), "--out", o],
            "population",
        ),
        (
            vec!["tune", every.to_str().unwrap(), "--out", o],
            "output.checkpoint_every",
        ),
        (
            vec!["tune", frozen.to_str().unwrap(), "--out", o],
            "no free gene",
        ),
        (
            vec![
                "tune",
                quickp.to_str().unwrap(),
                "--out",
                o,
                "--threads",
                "10000",
            ],
            "--threads",
        ),
        (
            vec![
                "tune",
                quickp.to_str().unwrap(),
                "--out",
                o,
                "--threads",
                "-1",
            ],
            "--threads",
        ),
        (
            vec!["tune", quickp.to_str().unwrap(), "--out", o, "--seed", "-3"],
            "--seed",
        ),
        (
            vec![
                "tune",
                quickp.to_str().unwrap(),
                "--out",
                o,
                "--max-time",
                "-5s",
            ],
            "--max-time",
        ),
        (
            vec!["simulate", "--freq", "10000"],
            "excitation.frequencies_hz[0]",
        ),
        (
            vec!["simulate", "--freq", "-5"],
            "excitation.frequencies_hz[0]",
        ),
        (
            vec!["simulate", "--duration", "-1"],
            "simulation.duration_s",
        ),
        (
            vec!["simulate", "--config", fine_dt.to_str().unwrap()],
            "simulation.dt_s",
        ),
        (
            vec!["simulate", "--config", dup.to_str().unwrap()],
            "plant.mounts[1].name",
        ),
        (
            vec!["verify", "results/golden/pid.json", "--rtol", "-1"],
            "--rtol",
        ),
        (
            vec!["fit", "nope.csv", "--cutoff-hz", "-5", "--out", o],
            "--cutoff-hz",
        ),
        (
            vec!["fit", "nope.csv", "--population", "0", "--out", o],
            "--population",
        ),
    ];
    for (args, needle) in cases {
        let r = super::cli::mrtune()
            .current_dir(root())
            .args(&args)
            .output()
            .unwrap();
        let e = stderr(&r);
        assert_eq!(r.status.code(), Some(2), "{args:?}: {e}");
        assert!(e.contains(needle), "{args:?}: names `{needle}`: {e}");
        assert!(!e.contains("tip: to pass"), "{args:?}: no clap tip: {e}");
        assert!(!out.exists(), "{args:?} wrote {}", out.display());
    }
    // --out naming a regular file is not "not empty"
    let file = t.join("file.txt");
    std::fs::write(&file, "x").unwrap();
    let r = super::common::tune(&quickp, &file);
    assert_eq!(r.status.code(), Some(2));
    assert!(
        stderr(&r).contains("is a file, not a results folder"),
        "{}",
        stderr(&r)
    );
}

/// Item 11: a worker's negative violation made a candidate the feasible best.
#[test]
fn worker_negative_violation_is_not_a_feasible_best() {
    let tmp = tempfile::tempdir().unwrap();
    let worker = tmp.path().join("cheat.py");
    std::fs::write(
        &worker,
        r#"import json, sys
for line in sys.stdin:
    r = json.loads(line)
    x = r["genes"]
    if x[0] > 1.5:
        print(json.dumps({"id": r["id"], "cost": -1e308, "violation": -5}), flush=True)
    else:
        print(json.dumps({"id": r["id"], "cost": x[0] ** 2 + x[1] ** 2}), flush=True)
"#,
    )
    .unwrap();
    let cfg = worker_config(tmp.path(), "cheat.toml", &[], 5, 30.0);
    let text = std::fs::read_to_string(&cfg).unwrap().replace(
        &format!(
            "{:?}",
            root()
                .join("tests/fixtures/rosenbrock_worker.py")
                .to_str()
                .unwrap()
        ),
        &format!("{:?}", worker.to_str().unwrap()),
    );
    std::fs::write(&cfg, text).unwrap();
    let out = tmp.path().join("o");
    let o = super::common::tune(&cfg, &out);
    super::common::assert_ok(&o);
    let best: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("best.json")).unwrap()).unwrap();
    assert!(best["cost"].as_f64().unwrap() >= 0.0, "{best}");
    assert_eq!(best["feasible"], true);
    let failed = failures(&out);
    assert!(!failed.is_empty());
    assert!(failed
        .iter()
        .all(|f| f["failure"].as_str().unwrap().contains("violation")));
}

/// Item 12: a checkpoint refused because the seed changed was blamed on "genes or objective".
#[test]
fn checkpoint_refused_for_a_changed_seed_says_so() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = quick(tmp.path(), "q.toml", |s| s);
    let out = tmp.path().join("o");
    assert!(super::common::tune(&cfg, &out).status.success());
    let rp = out.join("config.resolved.toml");
    let text = std::fs::read_to_string(&rp).unwrap();
    std::fs::write(&rp, text.replacen("seed = 7", "seed = 8", 1)).unwrap();
    let o = super::common::resume(&out, &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("seed 7"), "{}", stderr(&o));
    std::fs::write(&rp, text.replacen("population = 16", "population = 18", 1)).unwrap();
    let o = super::common::resume(&out, &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("GA settings"), "{}", stderr(&o));
}

/// Item 11: a fit of forces around 1e300 exited 0 with RMS error inf and R² NaN and wrote a
/// damper file. It is now exit 2, naming the data file, and writes nothing.
#[test]
fn fit_of_out_of_range_forces_is_refused_and_writes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    let o = run(&["characterize", "--out", data.to_str().unwrap()]);
    super::common::assert_ok(&o);
    let text = std::fs::read_to_string(data.join("dataset.csv")).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    let k = header.split(',').position(|c| c == "force_n").unwrap();
    let mut big = format!("{header}\n");
    for l in lines {
        let mut v: Vec<String> = l.split(',').map(String::from).collect();
        let f: f64 = v[k].parse().unwrap();
        v[k] = format!("{:e}", f * 1e298);
        big.push_str(&v.join(","));
        big.push('\n');
    }
    let csv = tmp.path().join("big.csv");
    std::fs::write(&csv, big).unwrap();
    let out = tmp.path().join("fit");
    let o = run(&["fit", csv.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("big.csv") && stderr(&o).contains("nothing written"));
    assert!(!out.join("damper.toml").exists());
}
