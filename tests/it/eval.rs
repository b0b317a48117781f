//! `mrtune eval` (JSON lines in, JSON lines out) and external command objectives (issue 6).

use std::io::Write;
use std::path::{Path, PathBuf};

use super::cli::{run, stderr};

fn quick(dir: &Path) -> PathBuf {
    super::common::quick(dir, "quick.toml", |t| {
        t.replace("plots = true", "plots = false")
    })
}

fn eval(cfg: &Path, input: &str) -> (Vec<serde_json::Value>, std::process::Output) {
    let mut child = super::common::spawn_eval(cfg);
    child
        .stdin
        .take()
        .unwrap()
        .write_all(input.as_bytes())
        .unwrap();
    let o = child.wait_with_output().unwrap();
    let lines = String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    (lines, o)
}

/// Costs from `eval` equal, bit for bit, the costs `tune` recorded for the same genomes, for
/// single requests and for a batch; bad lines get error lines and the evaluator keeps serving.
#[test]
fn eval_round_trip_matches_tune_and_survives_bad_lines() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = quick(tmp.path());
    let out = tmp.path().join("run");
    let o = super::common::tune(&cfg, &out);
    super::common::assert_ok(&o);
    let recs: Vec<serde_json::Value> = std::fs::read_to_string(out.join("evaluations.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .filter(|v: &serde_json::Value| v["generation"].as_u64().unwrap() % 4 == 1)
        .take(12)
        .collect();
    let mut input = String::new();
    for (k, r) in recs.iter().enumerate() {
        input.push_str(&serde_json::json!({"id": k, "params": {"kp": r["genes"]["kp"], "ki": r["genes"]["ki"]}}).to_string());
        input.push('\n');
    }
    input.push_str("this is not json\n");
    input.push_str("{\"id\": \"x\", \"params\": {\"kq\": 1}}\n");
    input.push_str("{\"id\": \"y\", \"genes\": [1, 2, 3]}\n");
    let batch: Vec<serde_json::Value> = recs
        .iter()
        .enumerate()
        .map(|(k, r)| serde_json::json!({"id": format!("b{k}"), "genes": [r["genes"]["kp"], r["genes"]["ki"]]}))
        .collect();
    input.push_str(&serde_json::Value::Array(batch).to_string());
    input.push('\n');
    let (lines, o) = eval(&cfg, &input);
    super::common::assert_ok(&o);
    assert_eq!(lines.len(), recs.len() + 4);
    for (k, r) in recs.iter().enumerate() {
        assert_eq!(lines[k]["id"], k);
        assert_eq!(lines[k]["error"], serde_json::Value::Null);
        assert_eq!(
            lines[k]["cost"].as_f64().unwrap().to_bits(),
            r["cost"].as_f64().unwrap().to_bits(),
            "request {k}"
        );
    }
    let n = recs.len();
    assert_eq!(lines[n]["line"], n + 1);
    assert!(lines[n]["error"].as_str().unwrap().contains("not JSON"));
    assert_eq!(lines[n + 1]["id"], "x");
    assert!(lines[n + 1]["error"]
        .as_str()
        .unwrap()
        .contains("unknown parameter `kq`"));
    assert!(lines[n + 2]["error"]
        .as_str()
        .unwrap()
        .contains("expected 5 (all) or 2 (free)"));
    let b = lines[n + 3].as_array().unwrap();
    assert_eq!(b.len(), n);
    for (k, r) in recs.iter().enumerate() {
        assert_eq!(b[k]["id"], format!("b{k}"));
        assert_eq!(
            b[k]["cost"].as_f64().unwrap().to_bits(),
            r["cost"].as_f64().unwrap().to_bits()
        );
    }
}

/// `eval` groups only lines that have already arrived: a client that sends one request (or one
/// and a blank line) and waits gets its answer without closing its end, and the answers equal
/// those of the same requests sent all at once.
#[test]
fn eval_answers_a_lone_request_without_waiting_for_more() {
    use std::io::BufRead;
    let tmp = tempfile::tempdir().unwrap();
    let cfg = quick(tmp.path());
    let mut child = super::common::spawn_eval(&cfg);
    let mut stdin = child.stdin.take().unwrap();
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stdout).lines() {
            if tx.send(line.unwrap()).is_err() {
                break;
            }
        }
    });
    let req = |k: usize| format!("{{\"id\": {k}, \"params\": {{\"kp\": {}}}}}\n", 5 + k);
    let mut one_by_one = Vec::new();
    for (k, tail) in [(0, ""), (1, "\n"), (2, "\n\n")] {
        stdin
            .write_all(format!("{}{tail}", req(k)).as_bytes())
            .unwrap();
        stdin.flush().unwrap();
        // generous: a lost answer would hang here for ever; a slow machine answers in seconds
        let line = rx
            .recv_timeout(std::time::Duration::from_secs(120))
            .unwrap_or_else(|_| panic!("no answer to request {k} while the input stays open"));
        one_by_one.push(line);
    }
    drop(stdin);
    assert!(child.wait().unwrap().success());
    let all: String = (0..3).map(req).collect();
    let (together, o) = eval(&cfg, &all);
    super::common::assert_ok(&o);
    let one_by_one: Vec<serde_json::Value> = one_by_one
        .iter()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(one_by_one, together);
}

#[test]
fn describe_lists_the_genome() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = quick(tmp.path());
    let o = run(&["eval", cfg.to_str().unwrap(), "--describe"]);
    assert!(o.status.success());
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["free"], serde_json::json!(["kp", "ki"]));
    let ki = &v["genes"][1];
    assert_eq!(
        (
            ki["name"].as_str(),
            ki["unit"].as_str(),
            ki["scale"].as_str()
        ),
        (Some("ki"), Some("N·s/m"), Some("log"))
    );
    assert_eq!(
        (ki["lo"].as_f64(), ki["hi"].as_f64(), ki["default"].as_f64()),
        (Some(10.0), Some(5000.0), Some(2000.0))
    );
    assert_eq!(v["genes"][2]["kind"], "frozen");
}

/// The fixture worker's Rosenbrock run (`common::worker_config`) with a Nelder–Mead polish.
fn external_config(dir: &Path, mode: &str, gens: u32, timeout: f64) -> PathBuf {
    let name = format!("ext-{mode}.toml");
    let p = super::common::worker_config(dir, &name, &[mode], gens, timeout);
    let text = std::fs::read_to_string(&p).unwrap().replace(
        "population = 30\n",
        "population = 30\npolish = { kind = \"nelder-mead\", max_evaluations = 400 }\n",
    );
    std::fs::write(&p, text).unwrap();
    p
}

/// `mrtune tune` solves Rosenbrock through external Python workers, reproducibly.
#[test]
fn external_command_objective_solves_rosenbrock() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = external_config(tmp.path(), "ok", 60, 10.0);
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    let o = super::common::tune(&cfg, &a);
    super::common::assert_ok(&o);
    let best: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(a.join("best.json")).unwrap()).unwrap();
    assert!(best["cost"].as_f64().unwrap() < 1e-4, "{}", best["cost"]);
    let x: Vec<f64> = best["parameters"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["value"].as_f64().unwrap())
        .collect();
    assert!(
        (x[0] - 1.0).abs() < 0.02 && (x[1] - 1.0).abs() < 0.04,
        "{x:?}"
    );
    let o = super::common::tune_with(&cfg, &b, &["--threads", "1"]);
    assert!(o.status.success());
    assert_eq!(
        std::fs::read_to_string(a.join("history.csv")).unwrap(),
        std::fs::read_to_string(b.join("history.csv")).unwrap()
    );
}

/// A worker that hangs (killed at the timeout) and one that crashes: both are restarted, their
/// candidates come back infeasible with the reason, and the run completes.
#[test]
fn hanging_and_crashing_workers_are_handled() {
    let tmp = tempfile::tempdir().unwrap();
    for (mode, reason) in [("hang", "no answer within"), ("crash", "worker")] {
        // 2 s, not less: the first request's deadline includes the worker's start-up, which
        // on a loaded machine can take a second (a 0.5 s timeout failed under load)
        let cfg = external_config(tmp.path(), mode, 3, 2.0);
        let out = tmp.path().join(mode);
        let o = super::common::tune(&cfg, &out);
        assert!(o.status.success(), "{mode}: {}", stderr(&o));
        let ev = std::fs::read_to_string(out.join("evaluations.jsonl")).unwrap();
        let failed: Vec<serde_json::Value> = ev
            .lines()
            .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
            .filter(|v| v["feasible"] == false)
            .collect();
        assert!(
            !failed.is_empty(),
            "{mode}: some candidates must have failed"
        );
        for f in &failed {
            let why = f["failure"].as_str().unwrap();
            assert!(why.contains(reason), "{mode}: {why}");
            let x = &f["genes"];
            match mode {
                "hang" => assert!(x["x0"].as_f64().unwrap() > 1.8),
                _ => assert!(x["x1"].as_f64().unwrap() < -1.8),
            }
        }
        let feasible = ev
            .lines()
            .filter(|l| l.contains("\"feasible\":true"))
            .count();
        assert!(feasible > 0, "{mode}: the restarted workers kept serving");
    }
}

#[test]
fn external_objective_rejects_model_keys_and_missing_program() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = external_config(tmp.path(), "ok", 2, 1.0);
    let text = std::fs::read_to_string(&cfg).unwrap();
    let bad = tmp.path().join("bad.toml");
    std::fs::write(&bad, format!("controller = \"pid\"\n{text}")).unwrap();
    let o = run(&[
        "tune",
        bad.to_str().unwrap(),
        "--out",
        tmp.path().join("x").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("no meaning with an external objective"));
    let missing = tmp.path().join("missing.toml");
    std::fs::write(
        &missing,
        text.replace("\"python3\"", "\"/nonexistent/python\""),
    )
    .unwrap();
    let o = run(&[
        "tune",
        missing.to_str().unwrap(),
        "--out",
        tmp.path().join("y").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("cannot start the external objective"),
        "{}",
        stderr(&o)
    );
    assert!(!tmp.path().join("y").exists());
}

/// A gain set of an external objective works with the tools: `verify` re-runs its command on
/// the recorded genes (and catches a tampered cost), `export` writes its parameters, `status`
/// reads the folder, `study` refuses it with a reason, and the progress line shows the
/// worker's metrics instead of NaN reductions.
#[test]
fn external_gain_sets_work_with_verify_export_status_and_study() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = external_config(tmp.path(), "ok", 8, 10.0);
    let out = tmp.path().join("a");
    let o = super::common::tune(&cfg, &out);
    super::common::assert_ok(&o);
    let log = String::from_utf8_lossy(&o.stdout).into_owned() + &stderr(&o);
    assert!(!log.contains("NaN"), "{log}");
    let best = out.join("best.json");
    let o = run(&["verify", best.to_str().unwrap()]);
    super::common::assert_ok(&o);
    assert!(String::from_utf8_lossy(&o.stdout).starts_with("ok "));
    for (format, needle) in [
        ("csv", "x0,"),
        ("c", "MRTUNE_X0 = "),
        ("json", "\"x1\""),
        ("matlab", "gains.x0 = "),
    ] {
        let o = run(&["export", best.to_str().unwrap(), "--format", format]);
        assert!(o.status.success(), "{format}: {}", stderr(&o));
        assert!(
            String::from_utf8_lossy(&o.stdout).contains(needle),
            "{format}"
        );
    }
    let o = run(&["status", out.to_str().unwrap()]);
    super::common::assert_ok(&o);
    let o = run(&["study", best.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("external objective"));
    // a tampered cost is a regression
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&best).unwrap()).unwrap();
    v["cost"] = serde_json::json!(v["cost"].as_f64().unwrap() * 1.01);
    let bad = tmp.path().join("bad.json");
    std::fs::write(&bad, v.to_string()).unwrap();
    let o = run(&["verify", bad.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("FAIL"));
}
