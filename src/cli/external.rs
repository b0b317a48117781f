//! External objective: worker processes of a user's command speaking the `mrtune eval`
//! JSON-lines protocol. A worker that crashes or exceeds the timeout is killed and restarted;
//! its candidate is retried up to `retries` times, then marked infeasible with the reason.
//! Results do not depend on which worker answers, so determinism holds as long as the worker
//! is deterministic.

use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::sync::Mutex;
use std::time::Duration;

use mrtune::ga::{Evaluation, GeneSet, Problem, Report};
use mrtune::objective::run::CommandObjective;

struct Worker {
    child: Child,
    stdin: ChildStdin,
    lines: Receiver<String>,
    next_id: u64,
}

/// Starts one worker process with a reader thread feeding its stdout lines into a channel.
fn spawn(cmd: &[String], cwd: &PathBuf) -> std::io::Result<Worker> {
    let mut child = Command::new(&cmd[0])
        .args(&cmd[1..])
        .current_dir(cwd)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()?;
    let stdin = child.stdin.take().expect("piped stdin");
    let stdout = child.stdout.take().expect("piped stdout");
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines() {
            match line {
                Ok(l) => {
                    if tx.send(l).is_err() {
                        break;
                    }
                }
                Err(_) => break,
            }
        }
    });
    Ok(Worker {
        child,
        stdin,
        lines: rx,
        next_id: 0,
    })
}

impl Drop for Worker {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Why one attempt failed.
enum Attempt {
    Answer(serde_json::Value),
    /// The worker is dead or hung and must be replaced.
    Broken(String),
}

/// The problem: genes from the run config, cost from the workers.
pub struct CommandProblem {
    genes: GeneSet,
    names: Vec<String>,
    cfg: CommandObjective,
    cmd: Vec<String>,
    cwd: PathBuf,
    workers: Vec<Mutex<Option<Worker>>>,
}

impl CommandProblem {
    /// Starts `workers` processes; fails if the program cannot be started.
    pub fn new(
        genes: GeneSet,
        cfg: &CommandObjective,
        cmd: Vec<String>,
        cwd: PathBuf,
        workers: usize,
    ) -> std::io::Result<Self> {
        let names = genes.genes.iter().map(|g| g.name.clone()).collect();
        let mut ws = Vec::new();
        for _ in 0..workers.max(1) {
            ws.push(Mutex::new(Some(spawn(&cmd, &cwd)?)));
        }
        Ok(CommandProblem {
            genes,
            names,
            cfg: cfg.clone(),
            cmd,
            cwd,
            workers: ws,
        })
    }

    fn attempt(&self, slot: &mut Option<Worker>, genome: &[f64]) -> Attempt {
        if slot.is_none() {
            match spawn(&self.cmd, &self.cwd) {
                Ok(w) => *slot = Some(w),
                Err(e) => return Attempt::Broken(format!("cannot restart worker: {e}")),
            }
        }
        let w = slot.as_mut().expect("worker present");
        w.next_id += 1;
        let id = w.next_id;
        let params: serde_json::Map<String, serde_json::Value> = self
            .names
            .iter()
            .cloned()
            .zip(genome.iter().map(|v| serde_json::json!(v)))
            .collect();
        let req = serde_json::json!({"id": id, "genes": genome, "params": params});
        if writeln!(w.stdin, "{req}")
            .and_then(|_| w.stdin.flush())
            .is_err()
        {
            return Attempt::Broken("worker closed its input (crashed?)".into());
        }
        let deadline = Duration::from_secs_f64(self.cfg.timeout_s);
        loop {
            match w.lines.recv_timeout(deadline) {
                Ok(line) => {
                    let Ok(v) = serde_json::from_str::<serde_json::Value>(&line) else {
                        return Attempt::Broken(format!("unparsable answer {line:?}"));
                    };
                    // answers to earlier (timed-out) requests are skipped
                    if v["id"].as_u64() == Some(id) {
                        return Attempt::Answer(v);
                    }
                }
                Err(RecvTimeoutError::Timeout) => {
                    return Attempt::Broken(format!(
                        "no answer within {} s (killed)",
                        self.cfg.timeout_s
                    ))
                }
                Err(RecvTimeoutError::Disconnected) => {
                    let status = w.child.wait().map(|s| s.to_string()).unwrap_or_default();
                    return Attempt::Broken(format!("worker exited ({status})"));
                }
            }
        }
    }

    fn eval_on(&self, k: usize, genome: &[f64]) -> Evaluation {
        let mut slot = self.workers[k].lock().unwrap_or_else(|p| p.into_inner());
        let mut last = String::new();
        for _ in 0..=self.cfg.retries {
            match self.attempt(&mut slot, genome) {
                Attempt::Answer(v) => return to_evaluation(&v),
                Attempt::Broken(why) => {
                    // kill and forget: the next attempt starts a fresh worker
                    *slot = None;
                    last = why;
                }
            }
        }
        Evaluation::failed(1.0, format!("external worker: {last}"))
    }
}

/// Maps a worker's answer to an evaluation; a worker-reported error is an infeasible candidate.
pub fn to_evaluation(v: &serde_json::Value) -> Evaluation {
    if let Some(e) = v.get("error").filter(|e| !e.is_null()) {
        return Evaluation::failed(
            1.0,
            format!(
                "worker error: {}",
                e.as_str().map_or(e.to_string(), String::from)
            ),
        );
    }
    let Some(cost) = v["cost"].as_f64() else {
        return Evaluation::failed(1.0, "worker answer has no numeric `cost`");
    };
    let mut violation = v["violation"].as_f64().unwrap_or(0.0).max(0.0);
    if v["feasible"].as_bool() == Some(false) && violation == 0.0 {
        violation = 1.0;
    }
    let mut report = Report::new();
    if let Some(m) = v["metrics"].as_object() {
        for (k, x) in m {
            if let Some(f) = x.as_f64() {
                report.insert(k.clone(), f);
            }
        }
    }
    Evaluation {
        cost,
        objectives: Vec::new(),
        violation,
        failure: None,
        report,
    }
}

impl Problem for CommandProblem {
    fn genes(&self) -> &GeneSet {
        &self.genes
    }

    fn evaluate(&self, genome: &[f64]) -> Evaluation {
        self.eval_on(0, genome)
    }

    /// Round-robin over the workers, one thread per worker; answers in input order.
    fn evaluate_batch(&self, genomes: &[Vec<f64>]) -> Vec<Evaluation> {
        let n = self.workers.len();
        let mut out: Vec<Option<Evaluation>> = vec![None; genomes.len()];
        std::thread::scope(|s| {
            let handles: Vec<_> = (0..n)
                .map(|k| {
                    s.spawn(move || {
                        (k..genomes.len())
                            .step_by(n)
                            .map(|i| (i, self.eval_on(k, &genomes[i])))
                            .collect::<Vec<_>>()
                    })
                })
                .collect();
            for h in handles {
                for (i, e) in h.join().unwrap_or_default() {
                    out[i] = Some(e);
                }
            }
        });
        out.into_iter()
            .map(|e| e.unwrap_or_else(|| Evaluation::failed(1.0, "external worker thread failed")))
            .collect()
    }
}
