//! External objective: worker processes of a user's command speaking the `mrtune eval`
//! JSON-lines protocol. A worker that crashes, exceeds the request deadline or writes an
//! over-long line is killed and restarted; its candidate is retried up to `retries` times, then
//! marked infeasible with the reason. Results do not depend on which worker answers, so
//! determinism holds as long as the worker is deterministic.
//!
//! Limits that keep a misbehaving worker from taking the run down with it:
//! - an answer line longer than `max_answer_bytes` is a broken worker (memory stays bounded);
//! - the deadline belongs to the request: lines with other ids do not extend it;
//! - a worker that has never given one valid answer when a candidate's retries are spent aborts
//!   the run (exit 2, with the command and the tail of the worker's stderr);
//! - workers die with `tune`, even when `tune` is killed with SIGKILL (Linux: parent-death
//!   signal, set from one long-lived spawner thread, because the signal follows the thread
//!   that forked);
//! - a cancel (SIGINT/SIGTERM) interrupts every wait within 50 ms.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};

use mrtune::ga::{Evaluation, GeneSet, Problem, Report};
use mrtune::objective::run::CommandObjective;

/// Lines of a worker's stderr kept for an error message.
const STDERR_TAIL_LINES: usize = 20;
/// Longest stderr line kept (bytes); longer lines are cut.
const STDERR_LINE_CAP: usize = 4096;
/// How often a wait looks at the cancel flag.
const CANCEL_POLL: Duration = Duration::from_millis(50);

/// What the stdout reader thread hands over.
enum Line {
    Text(String),
    /// The worker wrote more than the cap without a newline; reading stopped.
    TooLong,
}

struct Worker {
    child: Child,
    stdin: ChildStdin,
    lines: Receiver<Line>,
    stderr_tail: Arc<Mutex<VecDeque<String>>>,
    /// Disconnects when the stderr reader has read the worker's stderr to its end.
    stderr_done: Receiver<()>,
    next_id: u64,
    /// Whether this process has answered once: until then its requests also wait for it to
    /// start ([`STARTUP_ALLOWANCE_S`]).
    started: bool,
}

/// What the first request of a new worker may wait beyond `timeout_s` [s]: an interpreter's
/// or a model's start-up (a pyenv shim alone takes 0.5 s, Simulink far longer) is not the
/// request's time, and on a loaded machine it varies.
pub const STARTUP_ALLOWANCE_S: f64 = 10.0;

/// Reads one line of at most `cap` bytes into `buf` (without the newline).
/// `Ok(None)`: end of input with nothing read; `Ok(Some(false))`: the line exceeded `cap`.
/// Then `buf` is empty, and with `skip_rest` the rest of that line is read and dropped (memory
/// stays bounded either way); without it the caller is expected to stop reading.
pub fn read_line_capped<R: BufRead>(
    r: &mut R,
    cap: usize,
    skip_rest: bool,
    buf: &mut Vec<u8>,
) -> std::io::Result<Option<bool>> {
    buf.clear();
    let mut overflow = false;
    loop {
        let avail = match r.fill_buf() {
            Ok(a) => a,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(e),
        };
        if avail.is_empty() {
            return Ok(match (overflow, buf.is_empty()) {
                (true, _) => Some(false),
                (false, true) => None,
                (false, false) => Some(true),
            });
        }
        match avail.iter().position(|&b| b == b'\n') {
            Some(i) => {
                let fits = !overflow && buf.len() + i <= cap;
                if fits {
                    buf.extend_from_slice(&avail[..i]);
                } else {
                    buf.clear();
                }
                r.consume(i + 1);
                return Ok(Some(fits));
            }
            None => {
                let n = avail.len();
                if overflow || buf.len() + n > cap {
                    r.consume(n);
                    buf.clear();
                    if !skip_rest {
                        return Ok(Some(false));
                    }
                    overflow = true;
                } else {
                    buf.extend_from_slice(avail);
                    r.consume(n);
                }
            }
        }
    }
}

type SpawnRequest = (Command, Sender<std::io::Result<Child>>);

/// Every worker is forked from this one thread, which lives as long as the process: on Linux
/// the parent-death signal fires when the *thread* that forked exits, so forking from the
/// evaluation threads (which end with each generation) would kill healthy workers.
fn spawner() -> &'static Mutex<Sender<SpawnRequest>> {
    static SPAWNER: OnceLock<Mutex<Sender<SpawnRequest>>> = OnceLock::new();
    SPAWNER.get_or_init(|| {
        let (tx, rx) = mpsc::channel::<SpawnRequest>();
        std::thread::Builder::new()
            .name("mrtune-spawner".into())
            .spawn(move || {
                for (mut cmd, reply) in rx {
                    die_with_parent(&mut cmd);
                    let _ = reply.send(cmd.spawn());
                }
            })
            .expect("cannot start the worker spawner thread");
        Mutex::new(tx)
    })
}

#[cfg(target_os = "linux")]
#[allow(unsafe_code)]
fn die_with_parent(cmd: &mut Command) {
    use std::os::unix::process::CommandExt;
    let parent = std::process::id() as libc::pid_t;
    // SAFETY: the closure runs in the forked child before exec and calls only the
    // async-signal-safe functions prctl, getppid and _exit; it allocates nothing.
    unsafe {
        cmd.pre_exec(move || {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL as libc::c_ulong) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            // the parent died between fork and prctl: nobody would kill us later
            if libc::getppid() != parent {
                libc::_exit(1);
            }
            Ok(())
        });
    }
}

#[cfg(not(target_os = "linux"))]
fn die_with_parent(_cmd: &mut Command) {}

/// Starts one worker process with reader threads for its stdout (capped lines into a channel)
/// and its stderr (forwarded to ours, the last lines kept).
fn spawn(cmd: &[String], cwd: &PathBuf, cap: usize) -> std::io::Result<Worker> {
    let mut c = Command::new(&cmd[0]);
    c.args(&cmd[1..])
        .current_dir(cwd)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let (reply_tx, reply_rx) = mpsc::channel();
    spawner()
        .lock()
        .unwrap_or_else(|p| p.into_inner())
        .send((c, reply_tx))
        .map_err(|_| std::io::Error::other("worker spawner thread is gone"))?;
    let mut child = reply_rx
        .recv()
        .map_err(|_| std::io::Error::other("worker spawner thread is gone"))??;
    let stdin = child.stdin.take().expect("piped stdin");
    let stdout = child.stdout.take().expect("piped stdout");
    let stderr = child.stderr.take().expect("piped stderr");
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let mut r = BufReader::new(stdout);
        let mut buf = Vec::new();
        loop {
            match read_line_capped(&mut r, cap, false, &mut buf) {
                Ok(Some(true)) => {
                    let text = String::from_utf8_lossy(&buf).into_owned();
                    if tx.send(Line::Text(text)).is_err() {
                        break;
                    }
                }
                Ok(Some(false)) => {
                    let _ = tx.send(Line::TooLong);
                    break;
                }
                Ok(None) | Err(_) => break,
            }
        }
    });
    let tail = Arc::new(Mutex::new(VecDeque::new()));
    let tail2 = Arc::clone(&tail);
    let (done_tx, done_rx) = mpsc::channel::<()>();
    std::thread::spawn(move || {
        // dropped at the end of input: the worker's last words are in the tail
        let _done = done_tx;
        let mut r = BufReader::new(stderr);
        let mut buf = Vec::new();
        loop {
            let line = match read_line_capped(&mut r, STDERR_LINE_CAP, true, &mut buf) {
                Ok(Some(true)) => String::from_utf8_lossy(&buf).into_owned(),
                Ok(Some(false)) => format!("<line longer than {STDERR_LINE_CAP} bytes>"),
                Ok(None) | Err(_) => break,
            };
            eprintln!("[worker] {line}");
            let mut t = tail2.lock().unwrap_or_else(|p| p.into_inner());
            if t.len() == STDERR_TAIL_LINES {
                t.pop_front();
            }
            t.push_back(line);
        }
    });
    Ok(Worker {
        child,
        stdin,
        lines: rx,
        stderr_tail: tail,
        stderr_done: done_rx,
        next_id: 0,
        started: false,
    })
}

impl Worker {
    fn stderr_tail(&self) -> String {
        let t = self.stderr_tail.lock().unwrap_or_else(|p| p.into_inner());
        t.iter().cloned().collect::<Vec<_>>().join("\n")
    }

    /// Ends the worker and returns the last lines of its stderr, read to its end (not a guess
    /// after a fixed pause: a worker that prints its error and exits has its last line read
    /// however loaded the machine is), with a note where the end could not be reached.
    fn finish(&mut self) -> String {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let complete = matches!(
            self.stderr_done.recv_timeout(STDERR_DRAIN),
            Err(RecvTimeoutError::Disconnected)
        );
        let tail = self.stderr_tail();
        match (tail.is_empty(), complete) {
            (true, true) => "(nothing: the worker wrote nothing to its stderr)".into(),
            (true, false) => format!(
                "(nothing read: its stderr stayed open {} s after it was killed; a process it started may hold it)",
                STDERR_DRAIN.as_secs_f64()
            ),
            (false, true) => tail,
            (false, false) => format!(
                "{tail}\n(its stderr stayed open after it was killed; later lines may be missing)"
            ),
        }
    }
}

/// How long a killed worker's stderr may take to reach its end.
const STDERR_DRAIN: Duration = Duration::from_secs(5);

impl Drop for Worker {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// How one attempt ended.
enum Attempt {
    Answer(serde_json::Value),
    /// The worker is dead, hung or misbehaving and must be replaced.
    Broken(String),
    /// The run is being cancelled; the answer no longer matters.
    Cancelled,
}

/// The problem: genes from the run config, cost from the workers.
pub struct CommandProblem {
    genes: GeneSet,
    names: Vec<String>,
    cfg: CommandObjective,
    cmd: Vec<String>,
    cwd: PathBuf,
    workers: Vec<Mutex<Option<Worker>>>,
    cancel: Arc<AtomicBool>,
    /// Some worker has given at least one valid answer.
    answered: AtomicBool,
    /// Why the run must stop (the command never answered).
    fatal: Mutex<Option<String>>,
}

impl CommandProblem {
    /// Starts `workers` processes; fails if the program cannot be started. `cancel` is the
    /// run's cancel flag: waits watch it, and a fatal worker failure sets it.
    pub fn new(
        genes: GeneSet,
        cfg: &CommandObjective,
        cwd: PathBuf,
        workers: usize,
        cancel: Arc<AtomicBool>,
    ) -> std::io::Result<Self> {
        let names = genes.genes.iter().map(|g| g.name.clone()).collect();
        let cmd = cfg.command.clone();
        let mut ws = Vec::new();
        for _ in 0..workers.max(1) {
            ws.push(Mutex::new(Some(spawn(&cmd, &cwd, cfg.max_answer_bytes)?)));
        }
        Ok(CommandProblem {
            genes,
            names,
            cfg: cfg.clone(),
            cmd,
            cwd,
            workers: ws,
            cancel,
            answered: AtomicBool::new(false),
            fatal: Mutex::new(None),
        })
    }

    /// Set when the run was aborted because the command never gave a valid answer.
    pub fn fatal(&self) -> Option<String> {
        self.fatal.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }

    fn attempt(&self, slot: &mut Option<Worker>, genome: &[f64]) -> Attempt {
        if slot.is_none() {
            match spawn(&self.cmd, &self.cwd, self.cfg.max_answer_bytes) {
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
        // the deadline belongs to the request: other lines do not extend it; a new worker's
        // first request also waits for its start-up
        let allowance = if w.started { 0.0 } else { STARTUP_ALLOWANCE_S };
        let deadline = Instant::now() + Duration::from_secs_f64(self.cfg.timeout_s + allowance);
        loop {
            if self.cancel.load(Ordering::SeqCst) {
                return Attempt::Cancelled;
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Attempt::Broken(if allowance > 0.0 {
                    format!(
                        "no answer within {} s (and {allowance} s for its start-up; killed)",
                        self.cfg.timeout_s
                    )
                } else {
                    format!("no answer within {} s (killed)", self.cfg.timeout_s)
                });
            }
            match w.lines.recv_timeout(left.min(CANCEL_POLL)) {
                Ok(Line::Text(line)) => {
                    let Ok(v) = serde_json::from_str::<serde_json::Value>(&line) else {
                        let shown: String = line.chars().take(200).collect();
                        return Attempt::Broken(format!("unparsable answer {shown:?}"));
                    };
                    // answers to earlier (timed-out) requests are skipped
                    if v["id"].as_u64() == Some(id) {
                        w.started = true;
                        return Attempt::Answer(v);
                    }
                }
                Ok(Line::TooLong) => {
                    return Attempt::Broken(format!(
                        "answer line longer than {} bytes (objective.max_answer_bytes; killed)",
                        self.cfg.max_answer_bytes
                    ))
                }
                Err(RecvTimeoutError::Timeout) => {}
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
        let mut tail = String::new();
        for _ in 0..=self.cfg.retries {
            match self.attempt(&mut slot, genome) {
                Attempt::Answer(v) => {
                    self.answered.store(true, Ordering::SeqCst);
                    let mut e = to_evaluation(&v);
                    if let Some(p) = &self.cfg.pareto {
                        pareto_terms(&mut e, &p.terms);
                    }
                    return e;
                }
                Attempt::Cancelled => return Evaluation::failed(1.0, "cancelled"),
                Attempt::Broken(why) => {
                    if let Some(w) = slot.as_mut() {
                        tail = w.finish();
                    }
                    // kill and forget: the next attempt starts a fresh worker
                    *slot = None;
                    last = why;
                }
            }
        }
        if !self.answered.load(Ordering::SeqCst) {
            let mut f = self.fatal.lock().unwrap_or_else(|p| p.into_inner());
            if f.is_none() {
                *f = Some(format!(
                    "the external objective `{}` never gave a valid answer ({} attempt(s); last: {last}); its stderr ended with:\n{}",
                    self.cmd.join(" "),
                    self.cfg.retries + 1,
                    tail
                ));
            }
            self.cancel.store(true, Ordering::SeqCst);
        }
        Evaluation::failed(1.0, format!("external worker: {last}"))
    }
}

/// Maps a worker's answer to an evaluation; a worker-reported error, a missing cost or a
/// negative violation is an infeasible candidate.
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
    let mut violation = match v.get("violation").filter(|x| !x.is_null()) {
        None => 0.0,
        Some(x) => match x.as_f64() {
            Some(x) if x >= 0.0 => x,
            _ => {
                return Evaluation::failed(
                    1.0,
                    format!("worker answer has violation = {x}: it must be a number >= 0"),
                )
            }
        },
    };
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

/// The Pareto terms of an answer from its metrics; a feasible answer without one of them is
/// a failed candidate that names the metric.
fn pareto_terms(e: &mut Evaluation, terms: &[String]) {
    if e.failure.is_some() {
        e.objectives = vec![f64::INFINITY; terms.len()];
        return;
    }
    let mut out = Vec::with_capacity(terms.len());
    for t in terms {
        match e.report.get(t) {
            Some(&x) if x.is_finite() || !e.is_feasible() => out.push(x),
            _ => {
                *e = Evaluation::failed(
                    1.0,
                    format!("worker answer has no finite metric `{t}` (objective.pareto.terms)"),
                );
                e.objectives = vec![f64::INFINITY; terms.len()];
                return;
            }
        }
    }
    e.objectives = out;
}

impl Problem for CommandProblem {
    fn genes(&self) -> &GeneSet {
        &self.genes
    }

    fn reference_point(&self) -> Option<Vec<f64>> {
        self.cfg.pareto.as_ref().map(|p| p.reference.clone())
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

    /// A batch during which the run was cancelled is cut short and discarded, so that the
    /// checkpoint holds the generation still to be evaluated.
    fn evaluate_batch_cancellable(
        &self,
        genomes: &[Vec<f64>],
        cancel: &AtomicBool,
    ) -> Option<Vec<Evaluation>> {
        let out = self.evaluate_batch(genomes);
        (!cancel.load(Ordering::SeqCst) && !self.cancel.load(Ordering::SeqCst)).then_some(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Read;

    #[test]
    fn capped_lines_stop_at_the_cap_and_keep_short_lines() {
        let data = b"short\nxxxxxxxxxxxxxxxxxxxx\nok\nxxxxxxxxxxxx\nlast";
        let lines = |skip: bool| {
            let mut r = BufReader::with_capacity(4, &data[..]);
            let mut buf = Vec::new();
            let mut out = Vec::new();
            while let Some(fits) = read_line_capped(&mut r, 8, skip, &mut buf).unwrap() {
                out.push(if fits {
                    String::from_utf8_lossy(&buf).into_owned()
                } else {
                    "<long>".into()
                });
            }
            out
        };
        // skipping: one marker per over-long line, the others intact
        assert_eq!(lines(true), ["short", "<long>", "ok", "<long>", "last"]);
        // not skipping: the rest of a long line comes back as more lines (the caller stops)
        assert_eq!(lines(false)[..2], ["short", "<long>"]);
        // an endless line is never held in memory
        let endless = std::io::repeat(b'x').take(10 << 20);
        let mut r = BufReader::new(endless);
        let mut buf = Vec::new();
        assert_eq!(
            read_line_capped(&mut r, 1024, true, &mut buf).unwrap(),
            Some(false)
        );
        assert!(buf.capacity() < 1 << 20);
    }

    #[test]
    fn negative_violation_is_not_feasible() {
        let e = to_evaluation(&serde_json::json!({"id": 1, "cost": -1e308, "violation": -5}));
        assert!(!e.is_feasible());
        assert!(e.failure.unwrap().contains("violation"));
        let e = to_evaluation(&serde_json::json!({"id": 1, "cost": 2.0, "violation": 0.5}));
        assert_eq!(e.violation, 0.5);
        let e = to_evaluation(&serde_json::json!({"id": 1, "cost": 2.0}));
        assert!(e.is_feasible());
    }
}
