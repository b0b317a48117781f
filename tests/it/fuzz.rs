//! Fuzz-style robustness (issue 24): every shipped run config, golden gain set and Pareto file
//! is mutated one field at a time (numbers to boundary and random values, arrays cut or grown,
//! strings and enums swapped, booleans flipped; seeded, so a failure replays) and handed to the
//! command that reads it. Each must end with a documented exit code (0, 1 or 2), never a
//! panic (101), and a refused export leaves no file behind. 1 000+ inputs per run.

use std::path::{Path, PathBuf};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Paths (as index chains) of every leaf and array of a JSON tree.
fn leaves(v: &serde_json::Value, at: &mut Vec<String>, out: &mut Vec<Vec<String>>) {
    match v {
        serde_json::Value::Object(m) => {
            for (k, x) in m {
                at.push(k.clone());
                leaves(x, at, out);
                at.pop();
            }
        }
        serde_json::Value::Array(a) => {
            out.push(at.clone());
            for (i, x) in a.iter().enumerate() {
                at.push(format!("#{i}"));
                leaves(x, at, out);
                at.pop();
            }
        }
        _ => out.push(at.clone()),
    }
}

fn at_mut<'a>(v: &'a mut serde_json::Value, path: &[String]) -> &'a mut serde_json::Value {
    let mut c = v;
    for k in path {
        c = match k.strip_prefix('#') {
            Some(i) => &mut c[i.parse::<usize>().unwrap()],
            None => &mut c[k.as_str()],
        };
    }
    c
}

const NUMBERS: [f64; 14] = [
    0.0, -0.0, -1.0, 1.0, 0.5, 2.0, 1e-300, 1e-9, 1e9, 1e308, -1e308, 4.0e15, 99.0, -5.0,
];
const STRINGS: [&str; 12] = [
    "",
    "nope",
    "pid",
    "fuzzy-pid",
    "scheduled",
    "balance",
    "hard",
    "mean",
    "log",
    "S",
    "B",
    "../nowhere.toml",
];

/// One random mutation of one random field.
fn mutate(v: &mut serde_json::Value, rng: &mut ChaCha8Rng) {
    let mut all = Vec::new();
    leaves(v, &mut Vec::new(), &mut all);
    if all.is_empty() {
        return;
    }
    let path = all[rng.gen_range(0..all.len())].clone();
    let x = at_mut(v, &path);
    match x {
        serde_json::Value::Number(n) => {
            let old = n.as_f64().unwrap_or(0.0);
            let new = match rng.gen_range(0..4) {
                0 => NUMBERS[rng.gen_range(0..NUMBERS.len())],
                1 => -old,
                2 => old * 10f64.powi(rng.gen_range(-6..7)),
                _ => rng.gen_range(-1e4..1e4),
            };
            *x = if n.is_u64() && new >= 0.0 && new.fract() == 0.0 && new < 1e15 {
                serde_json::json!(new as u64)
            } else {
                serde_json::json!(new)
            };
        }
        serde_json::Value::Array(a) => {
            if rng.gen_bool(0.5) && !a.is_empty() {
                let n = rng.gen_range(0..a.len());
                a.truncate(n);
            } else if let Some(last) = a.last().cloned() {
                for _ in 0..rng.gen_range(1..4) {
                    a.push(last.clone());
                }
            }
        }
        serde_json::Value::String(_) => {
            *x = STRINGS[rng.gen_range(0..STRINGS.len())].into();
        }
        serde_json::Value::Bool(b) => *b = !*b,
        _ => {}
    }
}

fn check(args: &[&str], what: &str, out: Option<&Path>) {
    let o = super::cli::run(args);
    let code = o.status.code();
    let e = super::cli::stderr(&o);
    assert!(
        matches!(code, Some(0..=2)) && !e.contains("panicked"),
        "{what}: exit {code:?}: {e}"
    );
    if let (Some(p), false) = (out, o.status.success()) {
        assert!(!p.exists(), "{what}: a refused export left {}", p.display());
    }
}

/// The run configs (through `eval --describe`, the same resolution and validation as
/// `tune`), the gain sets (through `export`) and the Pareto file (through `export --pick`).
#[test]
fn mutated_inputs_never_panic() {
    let t = tempfile::tempdir().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(24);
    let mut count = 0;
    let configs = [
        "quick.toml",
        "pid.toml",
        "fuzzy_pid.toml",
        "isolation_scheduled.toml",
        "isolation_balance.toml",
        "isolation_fuzzy_pid.toml",
        "isolation_fuzzy_rules.toml",
        "pareto_pid.toml",
    ];
    for name in configs {
        let text = std::fs::read_to_string(root().join("configs").join(name))
            .unwrap()
            .replace("../", &format!("{}/", root().display()));
        let v: serde_json::Value =
            serde_json::to_value(toml::from_str::<toml::Value>(&text).unwrap()).unwrap();
        for k in 0..80 {
            let mut m = v.clone();
            for _ in 0..rng.gen_range(1..3) {
                mutate(&mut m, &mut rng);
            }
            let Ok(tv) = serde_json::from_value::<toml::Value>(m) else {
                continue;
            };
            let Ok(s) = toml::to_string(&tv) else {
                continue;
            };
            let p = t.path().join(format!("c{k}.toml"));
            std::fs::write(&p, s).unwrap();
            check(
                &["eval", p.to_str().unwrap(), "--describe"],
                &format!("configs/{name} mutation {k}"),
                None,
            );
            count += 1;
        }
    }
    for (gi, name) in super::common::GOLDEN_SETS.iter().enumerate() {
        let v: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(root().join("results/golden").join(name)).unwrap(),
        )
        .unwrap();
        for k in 0..55 {
            let mut m = v.clone();
            mutate(&mut m, &mut rng);
            let p = t.path().join(format!("g{gi}-{k}.json"));
            std::fs::write(&p, m.to_string()).unwrap();
            let out = t.path().join(format!("g{gi}-{k}.out"));
            let fmt = ["c", "matlab", "fis", "json"][k % 4];
            check(
                &[
                    "export",
                    p.to_str().unwrap(),
                    "--format",
                    fmt,
                    "--out",
                    out.to_str().unwrap(),
                ],
                &format!("results/golden/{name} mutation {k} ({fmt})"),
                Some(&out),
            );
            count += 1;
        }
    }
    let v: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(root().join("results/golden/pareto_pid.json")).unwrap(),
    )
    .unwrap();
    for k in 0..80 {
        let mut m = v.clone();
        mutate(&mut m, &mut rng);
        let p = t.path().join(format!("p{k}.json"));
        std::fs::write(&p, m.to_string()).unwrap();
        let out = t.path().join(format!("p{k}.m"));
        let pick = ["knee", "0", "39"][k % 3];
        let sel = if pick == "knee" { "--pick" } else { "--index" };
        check(
            &[
                "export",
                p.to_str().unwrap(),
                sel,
                pick,
                "--format",
                "matlab",
                "--out",
                out.to_str().unwrap(),
            ],
            &format!("results/golden/pareto_pid.json mutation {k}"),
            Some(&out),
        );
        count += 1;
    }
    assert!(count >= 1000, "{count} inputs");
    eprintln!("{count} mutated inputs, no panic");
}
