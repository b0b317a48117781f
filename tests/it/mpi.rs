//! `mpirun -n N mrtune tune` (feature `mpi`): the same bits as one process for 1, 2 and 3
//! ranks, with and without islands and over an external objective; SIGTERM to rank 0 saves and
//! exits 143; a dead rank takes the job down, and a resume under another rank count ends
//! exactly where an uninterrupted run does. Built without the feature, `tune` refuses to run
//! under an MPI launcher.
//!
//! The tests run `mpirun` from the PATH (Open MPI or MPICH). Waits are bounded by generous
//! deadlines, never by timing.

use crate::common::stderr;

#[cfg(feature = "mpi")]
mod ranks {
    use std::path::Path;
    use std::process::{Command, Stdio};

    use super::stderr;

    fn mpirun(ranks: usize, args: &[&str]) -> Command {
        let mut c = Command::new("mpirun");
        // Open MPI refuses root (CI containers) and more ranks than cores without these; other
        // MPIs ignore them
        c.env("OMPI_ALLOW_RUN_AS_ROOT", "1")
            .env("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
            .env("OMPI_MCA_rmaps_base_oversubscribe", "1")
            .args(["-n", &ranks.to_string(), env!("CARGO_BIN_EXE_mrtune")])
            .args(args);
        c
    }

    /// `mpirun -n ranks mrtune tune cfg --out out --threads 1`.
    fn tune_cmd(ranks: usize, cfg: &Path, out: &Path) -> Command {
        mpirun(
            ranks,
            &[
                "tune",
                cfg.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
                "--threads",
                "1",
            ],
        )
    }

    fn tune_mpi(ranks: usize, cfg: &Path, out: &Path) -> std::process::Output {
        tune_cmd(ranks, cfg, out)
            .output()
            .expect("mpirun (install Open MPI: apt-get install openmpi-bin libopenmpi-dev)")
    }

    fn tune_one(cfg: &Path, out: &Path) -> std::process::Output {
        crate::common::tune_with(cfg, out, &["--threads", "2"])
    }

    fn same_results(a: &Path, b: &Path, what: &str) {
        for f in ["best.json", "history.csv", "evaluations.jsonl"] {
            let (x, y) = (
                std::fs::read(a.join(f)).unwrap(),
                std::fs::read(b.join(f)).unwrap(),
            );
            assert!(x == y, "{f} differs: {what}");
        }
    }

    fn quick(dir: &Path, name: &str, extra: &str) -> std::path::PathBuf {
        crate::common::quick_short(dir, name, |t| {
            t.replace("plots = true", "plots = false") + extra
        })
    }

    /// 16 genomes a generation (most generations fewer after the cache): 3 ranks never divide it.
    #[test]
    fn one_two_and_three_ranks_give_the_single_process_bits() {
        let tmp = tempfile::tempdir().unwrap();
        let islands = "\n[ga.islands]\ncount = 3\nmigration_every = 3\nmigrants = 1\n";
        for (name, extra) in [("plain", ""), ("islands", islands)] {
            let cfg = quick(tmp.path(), &format!("{name}.toml"), extra);
            let one = tmp.path().join(format!("{name}-single"));
            let o = tune_one(&cfg, &one);
            crate::common::assert_ok(&o);
            for ranks in [1, 2, 3] {
                let out = tmp.path().join(format!("{name}-{ranks}"));
                let o = tune_mpi(ranks, &cfg, &out);
                assert!(o.status.success(), "{name}, {ranks} ranks: {}", stderr(&o));
                same_results(&one, &out, &format!("{name}, {ranks} ranks"));
                if ranks > 1 {
                    let said = String::from_utf8_lossy(&o.stderr);
                    assert!(said.contains(&format!("mpi: {ranks} rank(s)")), "{said}");
                }
            }
            let best: serde_json::Value =
                serde_json::from_slice(&std::fs::read(one.join("best.json")).unwrap()).unwrap();
            assert_eq!(best["best_island"].is_u64(), !extra.is_empty(), "{name}");
            // the progress line names the island of the best
            let said = stderr(&o);
            assert_eq!(
                said.contains(" (island "),
                !extra.is_empty(),
                "{name}: {said}"
            );
        }
        // a run rank 0 refuses (the folder holds a run) releases the other ranks: exit 2,
        // not a hang, and the folder is left as it was
        let cfg = tmp.path().join("plain.toml");
        let out = tmp.path().join("plain-2");
        let before = std::fs::read(out.join("best.json")).unwrap();
        let o = tune_mpi(2, &cfg, &out);
        assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
        assert!(stderr(&o).contains("not empty"), "{}", stderr(&o));
        assert_eq!(std::fs::read(out.join("best.json")).unwrap(), before);
    }

    /// Without `--threads`, the ranks on one node share its cores instead of each taking
    /// all of them; threads never change results.
    #[test]
    fn without_threads_the_ranks_of_a_node_share_its_cores() {
        let tmp = tempfile::tempdir().unwrap();
        let cfg = quick(tmp.path(), "q.toml", "");
        let one = tmp.path().join("single");
        assert!(tune_one(&cfg, &one).status.success());
        let out = tmp.path().join("two");
        let o = mpirun(2, &crate::common::tune_args(&cfg, &out))
            .output()
            .unwrap();
        crate::common::assert_ok(&o);
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let share = (cores / 2).max(1);
        let said = stderr(&o);
        assert!(
            said.contains(&format!("({share} thread(s) on rank 0)")),
            "{cores} cores: {said}"
        );
        same_results(&one, &out, "2 ranks, default threads");
        let info: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("run.json")).unwrap()).unwrap();
        assert_eq!(info["ranks"], 2);
        assert_eq!(info["threads"], share as u64);
    }

    /// External objectives start their workers on every rank.
    #[test]
    fn an_external_objective_runs_under_mpi_with_workers_on_every_rank() {
        let tmp = tempfile::tempdir().unwrap();
        let cfg = crate::common::worker_config(tmp.path(), "ext.toml", &[], 6, 30.0);
        let one = tmp.path().join("single");
        let o = tune_one(&cfg, &one);
        crate::common::assert_ok(&o);
        let out = tmp.path().join("three");
        let o = tune_mpi(3, &cfg, &out);
        crate::common::assert_ok(&o);
        same_results(&one, &out, "external objective, 3 ranks");
    }

    fn long(dir: &Path) -> std::path::PathBuf {
        crate::common::quick_short(dir, "long.toml", |t| {
            t.replace("max_generations = 12", "max_generations = 60")
                .replace("plots = true", "plots = false")
                + "\n[ga.islands]\ncount = 2\nmigration_every = 4\nmigrants = 1\n"
        })
    }

    /// A `ranks`-rank job on `cfg`, once it has checkpointed after a few generations.
    fn started(ranks: usize, cfg: &Path, out: &Path) -> std::process::Child {
        let mut job = tune_cmd(ranks, cfg, out)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        crate::common::wait_for_progress(out, 6, &mut job);
        job
    }

    /// Rank 0's pid, from the run.json it writes.
    fn rank0_pid(dir: &Path) -> u32 {
        let v: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.join("run.json")).unwrap()).unwrap();
        v["pid"].as_u64().unwrap() as u32
    }

    /// The mrtune processes that are children of `parent` (mpirun starts the ranks of one node).
    fn children(parent: u32) -> Vec<u32> {
        let mut out = Vec::new();
        for e in std::fs::read_dir("/proc").unwrap().flatten() {
            let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else {
                continue;
            };
            let Ok(stat) = std::fs::read_to_string(e.path().join("stat")) else {
                continue;
            };
            // pid (comm) state ppid ...
            let Some(rest) = stat.rsplit_once(") ").map(|(_, r)| r) else {
                continue;
            };
            let ppid: u32 = rest
                .split(' ')
                .nth(1)
                .and_then(|p| p.parse().ok())
                .unwrap_or(0);
            if ppid == parent && stat.contains("(mrtune)") {
                out.push(pid);
            }
        }
        out
    }

    fn kill(sig: &str, pid: u32) {
        let ok = Command::new("kill")
            .args([&format!("-{sig}"), &pid.to_string()])
            .status()
            .unwrap();
        assert!(ok.success());
    }

    #[test]
    fn a_dead_rank_takes_the_job_down_and_a_resume_under_another_rank_count_ends_exactly() {
        let tmp = tempfile::tempdir().unwrap();
        let cfg = long(tmp.path());
        let full = tmp.path().join("full");
        let o = tune_one(&cfg, &full);
        crate::common::assert_ok(&o);

        let cut = tmp.path().join("cut");
        let mut job = started(3, &cfg, &cut);
        let leader = rank0_pid(&cut);
        let worker = children(job.id())
            .into_iter()
            .find(|&p| p != leader)
            .expect("a worker rank");
        kill("KILL", worker);
        let st = job.wait().unwrap();
        assert!(!st.success(), "the job went down with its rank");
        assert!(!cut.join("summary.md").exists(), "nothing was finished");
        // resumed under 2 ranks: the result of the uninterrupted single-process run
        let o = mpirun(
            2,
            &["tune", "--resume", cut.to_str().unwrap(), "--threads", "1"],
        )
        .output()
        .unwrap();
        crate::common::assert_ok(&o);
        same_results(&full, &cut, "killed under 3 ranks, resumed under 2");
    }

    #[test]
    fn sigterm_to_rank_0_saves_exits_143_and_resumes_in_one_process() {
        let tmp = tempfile::tempdir().unwrap();
        let cfg = long(tmp.path());
        let full = tmp.path().join("full");
        assert!(tune_one(&cfg, &full).status.success());
        let dir = tmp.path().join("term");
        let mut job = started(2, &cfg, &dir);
        kill("TERM", rank0_pid(&dir));
        let st = job.wait().unwrap();
        assert_eq!(st.code(), Some(143), "the job ends with rank 0's status");
        assert!(dir.join("checkpoint.bin").exists() && dir.join("summary.md").exists());
        let run_info = std::fs::read_to_string(dir.join("run.json")).unwrap();
        assert!(run_info.contains("interrupted"), "{run_info}");
        let o = crate::common::resume(&dir, &[]);
        crate::common::assert_ok(&o);
        same_results(&full, &dir, "SIGTERM under 2 ranks, resumed in one process");
    }
}

/// A binary built without the feature, started as one of several MPI ranks, would run N
/// independent copies of the job; it refuses instead, and writes nothing.
#[cfg(not(feature = "mpi"))]
#[test]
fn without_the_feature_tune_refuses_to_run_as_one_of_several_ranks() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = crate::common::quick(tmp.path(), "q.toml", |t| t);
    let out = tmp.path().join("r");
    for var in ["OMPI_COMM_WORLD_SIZE", "PMI_SIZE"] {
        let o = crate::common::mrtune()
            .env(var, "4")
            .args([
                "tune",
                cfg.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
            ])
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2), "{var}");
        let e = stderr(&o);
        assert!(
            e.contains("--features mpi") && e.contains("4 MPI ranks"),
            "{e}"
        );
        assert!(!out.exists(), "nothing written");
    }
}
