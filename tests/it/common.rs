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
    let text = std::fs::read_to_string(root().join("configs/quick.toml")).unwrap();
    let obj = root().join("objectives/thesis_rms_peak.toml");
    let text = text.replace(
        "\"../objectives/thesis_rms_peak.toml\"",
        &format!("{:?}", obj.to_str().unwrap()),
    );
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
