//! What the integration tests share: the binary, the repository's files, the quick run
//! config, the fixture worker's config and a wait on a run's progress. Included by the `it`
//! binary and by `tests/mpi.rs`, so each helper has one home.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

/// The mrtune binary cargo built for these tests.
pub fn mrtune() -> Command {
    Command::new(env!("CARGO_BIN_EXE_mrtune"))
}

pub fn run(args: &[&str]) -> Output {
    mrtune().args(args).output().expect("spawn mrtune")
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The repository's root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// configs/quick.toml with the objective path made absolute, optionally edited.
pub fn quick(dir: &Path, name: &str, edit: impl Fn(String) -> String) -> PathBuf {
    shipped(dir, "quick.toml", name, edit)
}

/// `configs/quick.toml` as `dir/q.toml`, without plots.
pub fn quick_no_plots(dir: &Path) -> PathBuf {
    quick(dir, "q.toml", |t| {
        t.replace("plots = true", "plots = false")
    })
}

/// `configs/quick.toml` as `dir/<name>` with runs of 1.5 s (`shipped_short`), edited by `edit`.
pub fn quick_short(dir: &Path, name: &str, edit: impl Fn(String) -> String) -> PathBuf {
    shipped_short(dir, "quick.toml", name, edit)
}

/// [`shipped`] with the objective copied beside the config and its runs cut to 1.5 s (metric
/// window (0.5, 1.5]) at the rig's step of 1e-4 s (an objective's own `[simulation]` table is
/// replaced): for the tests of a run's mechanics (kills, resumes, signals, ranks), where
/// simulated time only costs.
pub fn shipped_short(
    dir: &Path,
    config: &str,
    name: &str,
    edit: impl Fn(String) -> String,
) -> PathBuf {
    let text = std::fs::read_to_string(root().join("configs").join(config)).unwrap();
    let from = text
        .find("\"../objectives/")
        .expect("the config names its objective")
        + 1;
    let to = from + text[from..].find('"').unwrap();
    let objective = &text[from..to];
    let short = dir.join(format!("short_{}", &objective["../objectives/".len()..]));
    let mut body = std::fs::read_to_string(root().join("configs").join(objective)).unwrap();
    if let Some(at) = body.find("\n[simulation]") {
        let end = body[at + 1..]
            .find("\n[")
            .map_or(body.len(), |e| at + 1 + e);
        body.replace_range(at..end, "");
    }
    std::fs::write(
        &short,
        format!(
            "{body}\n[simulation]\ndt_s = 1.0e-4\nduration_s = 1.5\nwindow_s = [0.5, 1.5]\n\
             max_displacement_m = 0.05\nmax_angle_rad = 0.5\n"
        ),
    )
    .unwrap();
    let text = format!(
        "{}{}{}",
        &text[..from],
        short.to_str().unwrap(),
        &text[to..]
    );
    let p = dir.join(name);
    std::fs::write(&p, edit(text)).unwrap();
    p
}

/// A copy of the shipped run config `configs/<config>`, written to `dir/<name>` with its
/// objective's path (relative to `configs/`) made absolute, and edited by `edit`.
pub fn shipped(dir: &Path, config: &str, name: &str, edit: impl Fn(String) -> String) -> PathBuf {
    let text = std::fs::read_to_string(root().join("configs").join(config)).unwrap();
    let objectives = format!("{:?}", root().join("objectives").to_str().unwrap());
    // `"…/objectives` without its closing quote, in place of `"../objectives`
    let text = text.replace("\"../objectives", &objectives[..objectives.len() - 1]);
    let p = dir.join(name);
    std::fs::write(&p, edit(text)).unwrap();
    p
}

/// Waits until the run has written a checkpoint and at least `rows` history rows.
pub fn wait_for_progress(dir: &Path, rows: usize, child: &mut std::process::Child) {
    let t0 = Instant::now();
    loop {
        let n = std::fs::read_to_string(dir.join("history.csv")).map_or(0, |h| h.lines().count());
        if n > rows && dir.join("checkpoint.bin").exists() {
            return;
        }
        assert!(
            child.try_wait().unwrap().is_none(),
            "run ended before it could be interrupted"
        );
        assert!(t0.elapsed() < Duration::from_secs(120), "no progress");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// A Rosenbrock run through the fixture worker in `mode` (extra arguments after it).
pub fn worker_config(dir: &Path, name: &str, mode: &[&str], gens: u32, timeout: f64) -> PathBuf {
    let worker = root().join("tests/fixtures/rosenbrock_worker.py");
    let mut cmd = vec![
        "\"python3\"".to_string(),
        format!("{:?}", worker.to_str().unwrap()),
    ];
    cmd.extend(mode.iter().map(|m| format!("{m:?}")));
    let text = format!(
        r#"objective = {{ kind = "command", command = [{}], workers = 2, timeout_s = {timeout}, retries = 1, max_answer_bytes = 100000 }}
seed = 3
warm_start = false

[genome]
x0 = {{ lo = -2.0, hi = 2.0 }}
x1 = {{ lo = -2.0, hi = 2.0 }}

[ga]
population = 30

[ga.termination]
max_generations = {gens}

[output]
checkpoint_every = 1
plots = false
"#,
        cmd.join(", ")
    );
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// The first C compiler that answers `--version`, if any.
pub fn cc() -> Option<String> {
    ["cc", "gcc", "clang"]
        .into_iter()
        .find(|c| {
            Command::new(c)
                .arg("--version")
                .output()
                .is_ok_and(|o| o.status.success())
        })
        .map(String::from)
}

/// Says that a client is missing; under `MRTUNE_REQUIRE_CLIENTS=1` (set by `.ci/run`, which
/// installs them all) a missing client fails the test instead.
pub fn skip(what: &str) {
    assert!(
        std::env::var_os("MRTUNE_REQUIRE_CLIENTS").is_none_or(|v| v != "1"),
        "{what} is missing, and MRTUNE_REQUIRE_CLIENTS=1 requires it"
    );
    eprintln!("SKIPPED: {what} is not installed here (.ci/run installs it)");
}

/// The arguments of `mrtune tune CONFIG --out DIR`.
pub fn tune_args<'a>(cfg: &'a Path, out: &'a Path) -> [&'a str; 4] {
    [
        "tune",
        cfg.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]
}

/// `mrtune tune CONFIG --out DIR`, run to its end.
pub fn tune(cfg: &Path, out: &Path) -> Output {
    run(&tune_args(cfg, out))
}

/// `mrtune eval CONFIG` with its three streams piped.
pub fn spawn_eval(cfg: &Path) -> std::process::Child {
    mrtune()
        .args(["eval", cfg.to_str().unwrap()])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap()
}

/// `mrtune tune CONFIG --out DIR` with more arguments after them.
pub fn tune_with(cfg: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = tune_args(cfg, out).to_vec();
    args.extend_from_slice(extra);
    run(&args)
}

/// `mrtune tune --resume DIR` with more arguments after it.
pub fn resume(dir: &Path, extra: &[&str]) -> Output {
    let mut args = vec!["tune", "--resume", dir.to_str().unwrap()];
    args.extend_from_slice(extra);
    run(&args)
}

/// `mrtune tune CONFIG --out DIR` in the background, its output thrown away.
pub fn spawn_tune_quiet(cfg: &Path, out: &Path) -> std::process::Child {
    mrtune()
        .args(tune_args(cfg, out))
        .stderr(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap()
}

/// Asserts that a command succeeded, showing its stderr when it did not.
#[track_caller]
pub fn assert_ok(o: &Output) {
    assert!(o.status.success(), "{}", stderr(o));
}

/// Every single-controller golden gain set in `results/golden/` (`pareto_pid.json` is a front).
pub const GOLDEN_SETS: [&str; 7] = [
    "pid.json",
    "fuzzy_pid.json",
    "isolation_scheduled.json",
    "isolation_balance.json",
    "isolation_fuzzy_pid.json",
    "isolation_fuzzy_rules.json",
    "isolation_speed.json",
];

/// Compiles header `h` with `compiler` as `-std=<std>` in language `lang` (`c`, `c++`) with
/// `-Wall -Wextra -Werror -fsyntax-only`; fails with the compiler's message, under `name`.
pub fn assert_header_compiles(compiler: &str, std: &str, lang: &str, h: &Path, name: &str) {
    let o = Command::new(compiler)
        .arg(format!("-std={std}"))
        .args(["-Wall", "-Wextra", "-Werror", "-fsyntax-only", "-x", lang])
        .arg(h)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{name}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}
