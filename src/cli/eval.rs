//! `mrtune eval`: a long-lived evaluator of a run config's objective over JSON lines, so any
//! optimiser (scipy, pymoo, MATLAB) can drive mrtune.
//!
//! In: one JSON object per line, `{"id": .., "genes": [..]}` (all genes, or only the free ones
//! in genome order) or `{"id": .., "params": {"kp": ..}}` (named; the rest keep the config's
//! base values). A JSON array on one line is a batch, evaluated in parallel and answered with
//! one array line in the same order. Out: `{"id", "cost", "feasible", "violation", "metrics",
//! "failure", "error": null}` per request, flushed at once; a bad request gets
//! `{"id", "line", "error": "..."}` and the evaluator keeps serving. Exit 0 at end of input.
//!
//! Single-object lines that have already arrived together (they are in the input buffer when
//! the first of them is read) are evaluated as one batch, in the lanes and on every thread, and
//! answered one line each, in order; `eval` never waits for a line that has not arrived, so a
//! client that sends one request and waits gets its answer at once. A batch scores every
//! candidate bit for bit as one at a time.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use serde_json::{json, Value};

use super::external::read_line_capped;
use super::tune::{resolve, Job};

/// Longest request line `eval` reads; a longer one is answered with an error and skipped.
const MAX_REQUEST_BYTES: usize = 64 << 20;
/// Most single-object lines evaluated as one batch.
const MAX_GROUP: usize = 256;
use super::{input, io, CliResult};
use mrtune::ga::{Evaluation, GeneKind, GeneSet, Scale};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Run config whose objective and genome are evaluated.
    config: PathBuf,
    /// Print the genome (names, units, bounds, scales, defaults) as JSON and exit.
    #[arg(long)]
    describe: bool,
    /// Worker threads for batches.
    #[arg(long)]
    threads: Option<usize>,
}

fn base_genome(job: &Job) -> Vec<f64> {
    match job {
        Job::Model { problem, .. } => problem.codec.base_genome(),
        Job::External { problem, .. } => {
            use mrtune::ga::Problem;
            problem.genes().genes.iter().map(|g| g.midpoint()).collect()
        }
    }
}

/// The genome description printed by `--describe`.
pub fn describe(genes: &GeneSet, base: &[f64]) -> Value {
    let list: Vec<Value> = genes
        .genes
        .iter()
        .zip(base)
        .map(|(g, d)| match g.kind {
            GeneKind::Real { lo, hi, scale } => json!({"name": g.name, "unit": g.unit, "kind": "real", "lo": lo, "hi": hi,
                "scale": if scale == Scale::Log { "log" } else { "linear" }, "default": d, "free": true}),
            GeneKind::Integer { lo, hi } => json!({"name": g.name, "unit": g.unit, "kind": "integer", "lo": lo, "hi": hi, "default": d, "free": true}),
            GeneKind::Frozen { value } => json!({"name": g.name, "unit": g.unit, "kind": "frozen", "value": value, "default": d, "free": false}),
        })
        .collect();
    json!({"genes": list, "free": genes.free().iter().map(|&i| genes.genes[i].name.clone()).collect::<Vec<_>>(),
           "ordered_groups": genes.ordered})
}

/// Builds a genome from one request.
pub fn genome_of(req: &Value, genes: &GeneSet, base: &[f64]) -> Result<Vec<f64>, String> {
    let free = genes.free();
    let check = |i: usize, v: f64| -> Result<(), String> {
        let g = &genes.genes[i];
        if !v.is_finite() {
            return Err(format!("{} = {v} is not finite", g.name));
        }
        if g.is_free() && !g.contains(v) {
            if let GeneKind::Real { lo, hi, .. } = g.kind {
                return Err(format!("{} = {v} is outside [{lo}, {hi}]", g.name));
            }
            return Err(format!("{} = {v} is outside its domain", g.name));
        }
        Ok(())
    };
    let mut x = base.to_vec();
    match (req.get("genes"), req.get("params")) {
        (Some(Value::Array(a)), None) => {
            let vals: Vec<f64> = a
                .iter()
                .map(|v| {
                    v.as_f64()
                        .ok_or_else(|| format!("genes: {v} is not a number"))
                })
                .collect::<Result<_, _>>()?;
            if vals.len() == genes.len() {
                for (i, &v) in vals.iter().enumerate() {
                    if !genes.genes[i].is_free() && v != x[i] {
                        return Err(format!(
                            "{} is frozen at {} in this config",
                            genes.genes[i].name, x[i]
                        ));
                    }
                    check(i, v)?;
                    x[i] = v;
                }
            } else if vals.len() == free.len() {
                for (k, &i) in free.iter().enumerate() {
                    check(i, vals[k])?;
                    x[i] = vals[k];
                }
            } else {
                return Err(format!(
                    "genes: {} values, expected {} (all) or {} (free)",
                    vals.len(),
                    genes.len(),
                    free.len()
                ));
            }
        }
        (None, Some(Value::Object(m))) => {
            for (name, v) in m {
                let i = genes
                    .genes
                    .iter()
                    .position(|g| &g.name == name)
                    .ok_or_else(|| format!("params: unknown parameter `{name}`"))?;
                let v = v
                    .as_f64()
                    .ok_or_else(|| format!("params: {name} = {v} is not a number"))?;
                if !genes.genes[i].is_free() {
                    return Err(format!("params: {name} is frozen in this config"));
                }
                check(i, v)?;
                x[i] = v;
            }
        }
        _ => {
            return Err(
                "a request needs exactly one of `genes` (array) or `params` (object)".into(),
            )
        }
    }
    let before = x.clone();
    genes.repair(&mut x);
    if x != before {
        return Err("ordered genes are out of order".into());
    }
    Ok(x)
}

/// The answer line of one evaluation.
pub fn answer(id: &Value, e: &Evaluation) -> Value {
    let mut v = json!({"id": id, "cost": e.cost, "feasible": e.is_feasible(), "violation": e.violation,
           "metrics": e.report, "failure": e.failure, "error": null});
    if !e.objectives.is_empty() {
        // a `[pareto]` objective: its terms, in the objective file's order
        v["objectives"] = json!(e.objectives);
    }
    v
}

pub fn run(a: Args) -> CliResult {
    let threads = super::tune::check_threads(a.threads)?;
    let resolved = resolve(&a.config)?;
    resolved
        .validate_pub()
        .with_context(|| format!("invalid run config {}", a.config.display()))
        .map_err(input)?;
    let job = resolved.into_job(threads, Default::default())?;
    let problem = job.problem();
    let genes = problem.genes().clone();
    let base = base_genome(&job);
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    if a.describe {
        writeln!(
            out,
            "{}",
            serde_json::to_string_pretty(&describe(&genes, &base)).map_err(io)?
        )
        .map_err(io)?;
        return Ok(ExitCode::SUCCESS);
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| input(anyhow::anyhow!("--threads: {e}")))?;
    // our own buffer over stdin, so that what has already arrived can be seen without a read
    let mut input_lines = std::io::BufReader::with_capacity(1 << 16, std::io::stdin().lock());
    let mut buf = Vec::new();
    let mut line_no = 0;
    // single-object requests read but not yet answered: (id, genome)
    let mut group: Vec<(Value, Vec<f64>)> = Vec::new();
    let answer_group = |group: &mut Vec<(Value, Vec<f64>)>, out: &mut std::io::StdoutLock| {
        if group.is_empty() {
            return Ok(());
        }
        let (ids, genomes): (Vec<Value>, Vec<Vec<f64>>) = group.drain(..).unzip();
        let evals = pool.install(|| problem.evaluate_batch(&genomes));
        for (id, e) in ids.iter().zip(&evals) {
            writeln!(out, "{}", answer(id, e)).map_err(io)?;
        }
        out.flush().map_err(io)
    };
    loop {
        let read = read_line_capped(&mut input_lines, MAX_REQUEST_BYTES, true, &mut buf)
            .context("reading standard input")
            .map_err(io)?;
        let Some(fits) = read else {
            answer_group(&mut group, &mut out)?;
            break;
        };
        line_no += 1;
        let bad = |id: &Value, msg: String| json!({"id": id, "line": line_no, "error": msg});
        let text = std::str::from_utf8(&buf);
        let reply = if !fits {
            bad(
                &Value::Null,
                format!("line longer than {MAX_REQUEST_BYTES} bytes"),
            )
        } else if let Err(e) = text {
            bad(&Value::Null, format!("line is not valid UTF-8: {e}"))
        } else {
            let line = text.unwrap_or_default();
            if line.trim().is_empty() {
                // nothing to answer; a group waits only on lines that have arrived
                if !input_lines.buffer().contains(&b'\n') {
                    answer_group(&mut group, &mut out)?;
                }
                continue;
            }
            match serde_json::from_str::<Value>(line) {
                Err(e) => bad(&Value::Null, format!("not JSON: {e}")),
                Ok(Value::Array(reqs)) => {
                    let parsed: Vec<(Value, Result<Vec<f64>, String>)> = reqs
                        .iter()
                        .map(|r| {
                            (
                                r.get("id").cloned().unwrap_or(Value::Null),
                                genome_of(r, &genes, &base),
                            )
                        })
                        .collect();
                    let ok: Vec<Vec<f64>> = parsed
                        .iter()
                        .filter_map(|(_, g)| g.as_ref().ok().cloned())
                        .collect();
                    let evals = pool.install(|| problem.evaluate_batch(&ok));
                    let mut it = evals.into_iter();
                    Value::Array(
                        parsed
                            .iter()
                            .map(|(id, g)| match g {
                                Ok(_) => it.next().map_or_else(
                                    || bad(id, "internal: missing evaluation".into()),
                                    |e| answer(id, &e),
                                ),
                                Err(msg) => bad(id, msg.clone()),
                            })
                            .collect(),
                    )
                }
                Ok(req @ Value::Object(_)) => {
                    let id = req.get("id").cloned().unwrap_or(Value::Null);
                    match genome_of(&req, &genes, &base) {
                        Ok(g) => {
                            group.push((id, g));
                            // more to group only if a whole next line has already arrived
                            let arrived = input_lines.buffer().contains(&b'\n');
                            if !arrived || group.len() >= MAX_GROUP {
                                answer_group(&mut group, &mut out)?;
                            }
                            continue;
                        }
                        Err(msg) => bad(&id, msg),
                    }
                }
                Ok(other) => bad(
                    &Value::Null,
                    format!("expected an object or an array, got {other}"),
                ),
            }
        };
        answer_group(&mut group, &mut out)?;
        writeln!(out, "{reply}").map_err(io)?;
        out.flush().map_err(io)?;
    }
    Ok(ExitCode::SUCCESS)
}
