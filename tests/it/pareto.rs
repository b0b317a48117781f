//! NSGA-II: known fronts (ZDT1, ZDT2, constrained BNH), thread independence and exact resume.

use mrtune::ga::checkpoint;
use mrtune::ga::nsga2::{hypervolume, Nsga2Config};
use mrtune::ga::samples::{MultiFunction, MultiProblem};
use mrtune::ga::*;

use super::observers::{in_pool, SnapAt};

fn config(population: usize, generations: u64) -> GaConfig {
    GaConfig {
        population,
        algorithm: Algorithm::Nsga2(Nsga2Config::default()),
        termination: Termination {
            max_generations: Some(generations),
            ..Default::default()
        },
        ..Default::default()
    }
}

fn run(f: MultiFunction, dim: usize, cfg: GaConfig, seed: u64, threads: usize) -> Engine {
    in_pool(threads, || {
        let p = MultiProblem::new(f, dim);
        let mut e = Engine::new(cfg, p.genes().clone(), seed, &[]).unwrap();
        e.run(&p, &mut Quiet, None);
        e
    })
}

fn front_hv(e: &Engine, p: &MultiProblem) -> f64 {
    let pts: Vec<Vec<f64>> = e
        .pareto_front()
        .into_iter()
        .map(|i| i.eval.objectives)
        .collect();
    hypervolume(&pts, &p.reference())
}

fn front_bits(e: &Engine) -> Vec<u64> {
    e.pareto_front()
        .iter()
        .flat_map(|i| {
            i.genes
                .iter()
                .chain(&i.eval.objectives)
                .map(|x| x.to_bits())
        })
        .collect()
}

fn hv_history(e: &Engine) -> Vec<u64> {
    e.state
        .history
        .iter()
        .map(|h| h.hypervolume.to_bits())
        .collect()
}

/// Population 100, 100 generations (10 000 evaluations), seeds 0..10, the front of everything
/// evaluated. Measured fractions of the optimal hypervolume (docs/guide.md, "Pareto fronts"): ZDT1
/// 0.955–0.972, BNH 0.9995–0.9996, ZDT2 0.876–0.920 on seven seeds, while three seeds (1, 2
/// and 8) lose the front's extent early and end at 0.23–0.43 (NSGA-II's known weakness on
/// ZDT2's concave front). The bounds sit below the measured worst cases.
#[test]
fn nsga2_reaches_known_hypervolume_fractions() {
    for (f, dim, worst, good_seeds) in [
        (MultiFunction::Zdt1, 30, 0.94, 10),
        (MultiFunction::Bnh, 2, 0.999, 10),
        (MultiFunction::Zdt2, 30, 0.85, 7),
    ] {
        let p = MultiProblem::new(f, dim);
        let opt = p.optimal_hypervolume();
        let fractions: Vec<f64> = (0..10)
            .map(|seed| front_hv(&run(f, dim, config(100, 100), seed, 2), &p) / opt)
            .collect();
        let good = fractions.iter().filter(|&&x| x >= worst).count();
        assert!(good >= good_seeds, "{f:?}: {fractions:.4?}");
        assert!(
            fractions.iter().all(|&x| x <= 1.0 + 1e-12),
            "{f:?}: {fractions:?}"
        );
    }
    // the front of a constrained problem is feasible
    let p = MultiProblem::new(MultiFunction::Bnh, 2);
    let e = run(MultiFunction::Bnh, 2, config(40, 30), 3, 1);
    assert!(e.pareto_front().iter().all(|i| p.value(&i.genes).1 == 0.0));
}

/// The history's hypervolume never falls (NSGA-II is elitist and the set is non-dominated
/// over parents and offspring), and it is NaN for the single-objective algorithms.
#[test]
fn hypervolume_history_is_monotone() {
    let e = run(MultiFunction::Zdt1, 10, config(40, 40), 1, 2);
    let hv: Vec<f64> = e.state.history.iter().map(|h| h.hypervolume).collect();
    assert_eq!(hv.len(), 40);
    // the random first population lies beyond the reference point (g ≈ 5.5)
    assert!(hv[39] > 0.5, "{hv:?}");
    for w in hv.windows(2) {
        assert!(w[1] >= w[0], "{hv:?}");
    }
    let mut ga = config(40, 3);
    ga.algorithm = Algorithm::Ga;
    let e = run(MultiFunction::Zdt1, 10, ga, 1, 2);
    assert!(e.state.history.iter().all(|h| h.hypervolume.is_nan()));
}

#[test]
fn identical_fronts_at_1_2_and_8_threads() {
    let runs: Vec<Engine> = [1, 2, 8]
        .iter()
        .map(|&t| run(MultiFunction::Bnh, 2, config(40, 25), 9, t))
        .collect();
    for e in &runs[1..] {
        assert_eq!(front_bits(e), front_bits(&runs[0]));
        assert_eq!(hv_history(e), hv_history(&runs[0]));
    }
    assert!(!runs[0].pareto_front().is_empty());
}

#[test]
fn resume_from_a_checkpoint_ends_with_the_same_front() {
    let p = MultiProblem::new(MultiFunction::Zdt1, 8);
    let cfg = config(24, 30);
    let mut full = Engine::new(cfg.clone(), p.genes().clone(), 4, &[]).unwrap();
    let rf = full.run(&p, &mut Quiet, None);
    for k in [0, 1, 13, 29] {
        let mut e = Engine::new(cfg.clone(), p.genes().clone(), 4, &[]).unwrap();
        let mut snap = SnapAt::at(k);
        e.run(&p, &mut snap, None);
        let mut resumed = checkpoint::from_bytes(&snap.1.unwrap(), "fp").unwrap();
        let rr = resumed.run(&p, &mut Quiet, None);
        assert_eq!(rf, rr, "resume at {k}");
        assert_eq!(
            front_bits(&full),
            front_bits(&resumed),
            "front after resume at {k}"
        );
        assert_eq!(
            hv_history(&full),
            hv_history(&resumed),
            "history after resume at {k}"
        );
    }
}

#[test]
fn nsga2_refuses_a_polish_and_restarts() {
    let mut c = config(20, 5);
    c.polish = Some(Polish::NelderMead {
        max_evaluations: 10,
        step: 0.05,
    });
    assert!(c.validate().unwrap_err().to_string().contains("polish"));
    let mut c = config(20, 5);
    c.restarts = Some(mrtune::ga::restarts::Restarts { runs: 3 });
    assert!(c.validate().unwrap_err().to_string().contains("restarts"));
    // too small a population for NSGA-II; the plain config is valid
    assert!(config(3, 5)
        .validate()
        .unwrap_err()
        .to_string()
        .contains("population"));
    assert!(config(20, 5).validate().is_ok());
}

/// configs/pareto_pid.toml made small: population 16, `generations`, runs of 1.5 s, no plots.
fn pareto_config(dir: &std::path::Path, generations: u64) -> std::path::PathBuf {
    super::common::shipped_short(dir, "pareto_pid.toml", "pareto.toml", |t| {
        t.replace("population = 40", "population = 16")
            .replace(
                "max_evaluations = 1200",
                &format!("max_generations = {generations}"),
            )
            .replace("plots = true", "plots = false")
    })
}

fn tune(cfg: &std::path::Path, out: &std::path::Path) -> std::process::Output {
    super::common::tune(cfg, out)
}

/// A multi-objective run writes its front; `verify` passes on every member and fails on a
/// member whose recorded metric was changed; `export` picks the knee or an index.
#[test]
fn tune_writes_a_front_that_verifies_and_exports() {
    use super::cli::{run, stderr};
    let tmp = tempfile::tempdir().unwrap();
    let cfg = pareto_config(tmp.path(), 6);
    let out = tmp.path().join("r");
    let o = tune(&cfg, &out);
    super::common::assert_ok(&o);
    let set: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("pareto.json")).unwrap()).unwrap();
    let n = set["members"].as_array().unwrap().len();
    assert!(n >= 3, "{n} members");
    let csv = std::fs::read_to_string(out.join("pareto.csv")).unwrap();
    assert_eq!(csv.lines().count(), n + 1);
    assert!(csv.starts_with("index,knee,rms_ratio,current,cost,kp,ki,kd"));
    let hist = std::fs::read_to_string(out.join("history.csv")).unwrap();
    assert!(hist.lines().next().unwrap().ends_with(",hypervolume"));
    let summary = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(summary.contains("## Pareto front") && summary.contains("(knee)"));
    // the front: non-dominated, ordered by the first term
    let objs: Vec<Vec<f64>> = set["members"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| {
            m["objective"]["objectives"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect()
        })
        .collect();
    for a in &objs {
        for b in &objs {
            assert!(
                !mrtune::ga::nsga2::pareto_dominates(a, b),
                "{a:?} dominates {b:?}"
            );
        }
    }
    assert!(objs.windows(2).all(|w| w[0][0] <= w[1][0]));
    let path = out.join("pareto.json");
    let o = run(&["verify", path.to_str().unwrap()]);
    super::common::assert_ok(&o);
    let ok = String::from_utf8_lossy(&o.stdout).matches("ok    ").count();
    assert_eq!(ok, n);
    // one recorded metric changed: that member fails, exit 1
    let mut bad = set.clone();
    let r = &mut bad["members"][n / 2]["scenarios"][0]["rms"]["bounce"];
    *r = serde_json::json!(r.as_f64().unwrap() * 1.01);
    let bad_path = tmp.path().join("bad.json");
    std::fs::write(&bad_path, serde_json::to_string(&bad).unwrap()).unwrap();
    let o = run(&["verify", bad_path.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains(&format!("bad.json[{}]", n / 2)) && text.contains("FAIL"));
    // export: the knee, an index, and the errors
    let knee = set["knee"].as_u64().unwrap() as usize;
    let export = |args: &[&str]| {
        let mut a = vec!["export", path.to_str().unwrap()];
        a.extend_from_slice(args);
        run(&a)
    };
    let o = export(&["--format", "json", "--pick", "knee"]);
    super::common::assert_ok(&o);
    let g: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for p in set["members"][knee]["parameters"].as_array().unwrap() {
        let name = p["name"].as_str().unwrap();
        assert_eq!(g["parameters"][name]["value"], p["value"], "{name}");
    }
    let o = export(&["--format", "csv", "--index", "0"]);
    super::common::assert_ok(&o);
    for (args, what) in [
        (vec!["--format", "csv"], "--pick knee"),
        (vec!["--format", "csv", "--index", "999"], "--index 999"),
    ] {
        let o = export(&args);
        assert_eq!(o.status.code(), Some(2));
        assert!(stderr(&o).contains(what), "{}", stderr(&o));
    }
}

/// A multi-objective run killed with SIGKILL and resumed ends with the same front, history and
/// evaluations, byte for byte.
#[test]
fn killed_and_resumed_pareto_run_ends_byte_identical() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = pareto_config(tmp.path(), 30);
    let full = tmp.path().join("full");
    let o = tune(&cfg, &full);
    super::common::assert_ok(&o);
    let cut = tmp.path().join("cut");
    let mut child = super::common::spawn_tune_quiet(&cfg, &cut);
    super::tune::wait_for_progress(&cut, 6, &mut child);
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!cut.join("pareto.json").exists(), "killed before the end");
    let o = super::common::resume(&cut, &[]);
    super::common::assert_ok(&o);
    for f in [
        "pareto.json",
        "pareto.csv",
        "history.csv",
        "evaluations.jsonl",
    ] {
        let (a, b) = (
            std::fs::read_to_string(full.join(f)).unwrap(),
            std::fs::read_to_string(cut.join(f)).unwrap(),
        );
        // the recorded folder path differs; nothing else may
        assert!(a == b, "{f} after kill + resume");
    }
}

/// NSGA-II on an objective without `[pareto]` is refused before anything is written.
#[test]
fn nsga2_without_pareto_terms_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = super::tune::quick(tmp.path(), "q.toml", |t| {
        format!("{t}\n[optimizer]\nkind = \"nsga2\"\n")
    });
    let out = tmp.path().join("r");
    let o = tune(&cfg, &out);
    assert_eq!(o.status.code(), Some(2));
    let e = super::cli::stderr(&o);
    assert!(e.contains("[pareto]"), "{e}");
    assert!(!out.join("history.csv").exists());
}

/// NSGA-II over an external objective whose answer metrics are the Pareto terms: the front is
/// written, every member re-verifies through the command, and export picks the knee.
#[test]
fn external_objective_metrics_are_pareto_terms() {
    use super::cli::{run, stderr};
    let tmp = tempfile::tempdir().unwrap();
    let root = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let worker = root.join("tests/fixtures/zdt1_worker.py");
    let text = |pareto: &str| {
        format!(
            r#"objective = {{ kind = "command", command = ["python3", {:?}], workers = 2{pareto} }}
seed = 4
warm_start = false

[genome]
x0 = {{ lo = 0.0, hi = 1.0 }}
x1 = {{ lo = 0.0, hi = 1.0 }}
x2 = {{ lo = 0.0, hi = 1.0 }}

[optimizer]
kind = "nsga2"

[ga]
population = 16

[ga.termination]
max_generations = 10

[output]
plots = false
"#,
            worker.to_str().unwrap()
        )
    };
    let cfg = tmp.path().join("ext.toml");
    std::fs::write(
        &cfg,
        text(r#", pareto = { terms = ["f1", "f2"], reference = [1.1, 10.0] }"#),
    )
    .unwrap();
    let out = tmp.path().join("r");
    let o = tune(&cfg, &out);
    super::common::assert_ok(&o);
    let path = out.join("pareto.json");
    let set: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    assert_eq!(set["kind"], "pareto-external");
    let n = set["members"].as_array().unwrap().len();
    assert!(n >= 3, "{n}");
    // each member's objectives are its metrics f1, f2
    for m in set["members"].as_array().unwrap() {
        assert_eq!(m["objectives"][0], m["metrics"]["f1"]);
        assert_eq!(m["objectives"][1], m["metrics"]["f2"]);
    }
    assert!(std::fs::read_to_string(out.join("history.csv"))
        .unwrap()
        .lines()
        .next()
        .unwrap()
        .ends_with(",hypervolume"));
    let o = run(&["verify", path.to_str().unwrap()]);
    super::common::assert_ok(&o);
    assert_eq!(
        String::from_utf8_lossy(&o.stdout).matches("ok    ").count(),
        n
    );
    let o = run(&[
        "export",
        path.to_str().unwrap(),
        "--format",
        "csv",
        "--pick",
        "knee",
    ]);
    super::common::assert_ok(&o);
    // without objective.pareto, NSGA-II is refused
    std::fs::write(&cfg, text("")).unwrap();
    let o = tune(&cfg, &tmp.path().join("r2"));
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("objective.pareto"), "{}", stderr(&o));
}
