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
