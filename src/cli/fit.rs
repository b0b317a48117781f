//! `mrtune fit`: a dataset → a damper model file, the fit report and the loop plots. The
//! command line and the plan it resolves to are in `fit_args`.

use std::fs;
use std::path::Path;
use std::process::ExitCode;

use anyhow::{anyhow, Context};

use super::fit_args::{plan_of, FitArgs, Method};
use super::fit_plots::{fit_plots, Part};
use super::util::{read_text, write_atomic};
use super::{input, io, CliResult, Failure};
use mrtune::config::{DamperConfig, DamperModelConfig};
use mrtune::fit::data::{
    check_levels, dwell_levels, is_levelled, parse_record, Dataset, ReadOptions, Sample,
};
use mrtune::fit::models::{
    fit_hard_point, fit_polynomial_ga, fit_polynomial_joint, fit_polynomial_ls, report, FitReport,
};
use mrtune::fit::plan::{FitPlan, ModelFit};
use mrtune::fit::predict::{filtered_currents, score_damper, Drive};
use mrtune::fit::spencer;
use mrtune::ga::{Control, Engine, GenerationStats, Observer, Timing};

/// The fit's log: which fit, generation, evaluations, best RMS residual, speed and an ETA
/// against the evaluation budget: every 20 generations, or every 2 s for a fit with an
/// evaluation budget (Bouc–Wen, whose generations are few and slow).
struct Progress {
    algorithm: &'static str,
    labels: &'static [&'static str],
    run: usize,
    every: u64,
    budget: Option<u64>,
    last: Option<std::time::Instant>,
}

impl Progress {
    fn new(
        algorithm: &'static str,
        labels: &'static [&'static str],
        every: u64,
        budget: Option<u64>,
    ) -> Self {
        Progress {
            algorithm,
            labels,
            run: 0,
            every,
            budget,
            last: None,
        }
    }
}

impl Observer for Progress {
    fn on_generation(&mut self, s: &GenerationStats, _: &Engine, t: &Timing) -> Control {
        // a line every `every` generations, or (with a budget) every 2 s and at the start
        let due = match self.budget {
            Some(_) => self.last.is_none_or(|t| t.elapsed().as_secs_f64() >= 2.0),
            None => s.generation.is_multiple_of(self.every),
        };
        if due {
            self.last = Some(std::time::Instant::now());
            let label = self.labels.get(self.run).copied().unwrap_or("fit");
            let eta = match self.budget {
                Some(b) if t.evals_per_s > 0.0 && b > s.evaluations => {
                    format!(", ETA {:.0} s", (b - s.evaluations) as f64 / t.evals_per_s)
                }
                _ => String::new(),
            };
            eprintln!(
                "  {} fit, {label}: generation {}, {} evaluations, best RMS error {:.2} N ({:.0} evaluations/s{eta})",
                self.algorithm, s.generation, s.evaluations, s.best_cost, t.evals_per_s
            );
        }
        Control::Continue
    }
    fn on_finish(&mut self, _: &mrtune::ga::GaResult) {
        self.run += 1;
    }
}

fn read_record(path: &Path, opt: &ReadOptions) -> Result<Dataset, Failure> {
    let text = read_text(path)?;
    let ds = parse_record(&text, opt)
        .with_context(|| format!("invalid data file {}", path.display()))
        .map_err(input)?;
    if ds.clamped > 0 {
        eprintln!(
            "warning: {}: {} of {} samples had a current (or command) outside the driver's range [0, {}] A and were clamped",
            path.display(),
            ds.clamped,
            ds.samples.len(),
            opt.i_max_a.map_or("∞".to_string(), |i| format!("{i}"))
        );
    }
    Ok(ds)
}

pub fn fit_cmd(a: FitArgs) -> CliResult {
    let (plan, data_path, validate) = plan_of(&a)?;
    let method = a.method;
    let opt = plan.data.options();
    let ds = read_record(&data_path, &opt)?;
    if matches!(
        plan.model,
        ModelFit::Polynomial { .. } | ModelFit::HardPoint { .. }
    ) {
        check_levels(&ds)
            .with_context(|| format!("invalid data file {}", data_path.display()))
            .map_err(input)?;
    }
    let target = a.out.join("damper.toml");
    if target.exists() && !a.force {
        return Err(input(anyhow!(
            "{} exists; refusing to overwrite it (pass --force)",
            target.display()
        )));
    }
    let all = &ds.samples;
    let (est, held): (&[Sample], &[Sample]) = match plan.validation.holdout {
        Some(h) => {
            let cut = ((1.0 - h) * all.len() as f64).round() as usize;
            all.split_at(cut.clamp(1, all.len()))
        }
        None => (all, &[]),
    };
    let val_ds = match &validate {
        Some(p) => Some(read_record(p, &opt)?),
        None => None,
    };
    let val: &[Sample] = match &val_ds {
        Some(v) => &v.samples,
        None => held,
    };
    let levels = dwell_levels(est);
    describe_record(&data_path, &ds, est, val, &levels);
    let i_max = plan
        .data
        .i_max_a
        .unwrap_or_else(|| all.iter().map(|x| x.current).fold(0.0, f64::max))
        .max(1e-3);
    let Fit {
        damper,
        mut rep,
        pred,
        name,
        method_name,
        fit_time,
    } = fit_checked(&plan, method, &a, (&data_path, ds.derived), est, i_max)?;
    let val_pred = if val.is_empty() {
        None
    } else {
        let (sc, p) = score_damper(&damper, val).map_err(|e| {
            input(anyhow!(
                "the fitted damper diverges on the validation data at t = {} s",
                e.t
            ))
        })?;
        rep.validation = Some(sc);
        Some(p)
    };
    let comparison = compare_models(
        &plan.compare,
        &a,
        &rep,
        (name, method_name),
        (est, val),
        i_max,
    )?;
    let step_change = substep_change(&damper, est, rep.fit.rms_error_n);
    warn_non_monotonic(&damper, &levels, est);
    fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot create {}", a.out.display()))
        .map_err(io)?;
    let toml_text = damper_toml(&damper, &rep, name, &data_path)?;
    write_atomic(&target, toml_text.as_bytes())?;
    let extra = serde_json::json!({
        "fit_time_s": fit_time,
        "substep_halving_change_n": step_change,
        "clamped_samples": ds.clamped,
        "data": data_path.display().to_string(),
    });
    write_fit_report(&a.out, &rep, &plan, extra, &comparison)?;
    let mut parts = vec![Part {
        name: "fitted",
        samples: est,
        pred: &pred,
    }];
    if let Some(p) = &val_pred {
        parts.push(Part {
            name: "validation",
            samples: val,
            pred: p,
        });
    }
    fit_plots(&a.out, &parts).map_err(|e| io(e.context("rendering fit plots")))?;
    print_fit(&rep, name, fit_time, step_change, &comparison);
    println!(
        "wrote {}, fit_report.json and plots in {}",
        target.display(),
        a.out.display()
    );
    Ok(ExitCode::SUCCESS)
}

/// A fitted damper with its report on the estimation samples.
struct Fit {
    damper: DamperConfig,
    rep: FitReport,
    /// The model's force at each estimation sample.
    pred: Vec<f64>,
    name: &'static str,
    method_name: &'static str,
    fit_time: f64,
}

/// Fits the plan's model to `est` and checks the result: a valid damper that does not diverge
/// on the data and fits it with finite error. `record` is the data file and whether its
/// kinematics were derived.
fn fit_checked(
    plan: &FitPlan,
    method: Option<Method>,
    a: &FitArgs,
    (data_path, derived): (&Path, bool),
    est: &[Sample],
    i_max: f64,
) -> Result<Fit, Failure> {
    let started = std::time::Instant::now();
    let (mut damper, name, method_name, seed, evals) =
        fit_model(&plan.model, method, a, est, i_max)?;
    if derived {
        // what the fitted terms were identified with; `score` derives the same way
        damper.test_machine.cutoff_hz = Some(plan.data.cutoff_hz);
    }
    let fit_time = started.elapsed().as_secs_f64();
    damper.validate("").map_err(|e| {
        input(anyhow!(
            "the fitted model is not valid ({e}); check the data"
        ))
    })?;
    let (mut rep, pred) = report(&damper, est, name, method_name)
        .ok_or_else(|| input(anyhow!("the fitted model diverges on the data")))?;
    if !(rep.fit.rms_error_n.is_finite() && rep.fit.r2.is_finite()) {
        return Err(input(anyhow!(
            "{}: the fit has RMS error {} N and R² {}: the forces are out of the range a damper model can represent (largest |force| {:e} N); nothing written",
            data_path.display(),
            rep.fit.rms_error_n,
            rep.fit.r2,
            est.iter().map(|x| x.force.abs()).fold(0.0, f64::max)
        )));
    }
    rep.derived_kinematics = derived;
    rep.seed = seed;
    rep.evaluations = evals;
    Ok(Fit {
        damper,
        rep,
        pred,
        name,
        method_name,
        fit_time,
    })
}

/// One line on stderr about the record: its samples, how they are split, its current levels
/// and its columns.
fn describe_record(data_path: &Path, ds: &Dataset, est: &[Sample], val: &[Sample], levels: &[f64]) {
    let all = &ds.samples;
    eprintln!(
        "{}: {} samples ({} to fit{}), {} ({}), columns {}{}",
        data_path.display(),
        all.len(),
        est.len(),
        if val.is_empty() {
            String::new()
        } else {
            format!(", {} to validate", val.len())
        },
        if is_levelled(est) {
            format!("{} current levels", levels.len())
        } else {
            "a varying command".to_string()
        },
        levels
            .iter()
            .map(|c| format!("{c:.3} A"))
            .collect::<Vec<_>>()
            .join(", "),
        ds.columns.join(", "),
        if ds.derived {
            "; velocity or acceleration derived"
        } else {
            ""
        }
    );
}

/// The fitted model first, then each model of the plan's `compare` list fitted to the same
/// samples and scored on the same parts.
fn compare_models(
    models: &[ModelFit],
    a: &FitArgs,
    rep: &FitReport,
    (name, method_name): (&str, &str),
    (est, val): (&[Sample], &[Sample]),
    i_max: f64,
) -> Result<Vec<Compared>, Failure> {
    let mut comparison = vec![Compared {
        model: name.to_string(),
        method: method_name.to_string(),
        fit_rms_error_n: rep.fit.rms_error_n,
        validation_rms_error_n: rep.validation.as_ref().map(|v| v.rms_error_n),
        validation_r2: rep.validation.as_ref().map(|v| v.r2),
    }];
    for m in models {
        let (d, n, meth, _, _) = fit_model(m, None, a, est, i_max)?;
        let (fit, _) = score_damper(&d, est)
            .map_err(|e| input(anyhow!("the compared {n} fit diverges at t = {} s", e.t)))?;
        let v = if val.is_empty() {
            None
        } else {
            Some(score_damper(&d, val).map_err(|e| {
                input(anyhow!(
                    "the compared {n} fit diverges on the validation data at t = {} s",
                    e.t
                ))
            })?)
        };
        comparison.push(Compared {
            model: n.to_string(),
            method: meth.to_string(),
            fit_rms_error_n: fit.rms_error_n,
            validation_rms_error_n: v.as_ref().map(|v| v.0.rms_error_n),
            validation_r2: v.as_ref().map(|v| v.0.r2),
        });
    }
    Ok(comparison)
}

/// How far the RMS error moves when the record is integrated at half the sub-step: the
/// figure a converged integration must not move.
fn substep_change(damper: &DamperConfig, est: &[Sample], rms: f64) -> f64 {
    let model = mrtune::model::DamperModel::from(&damper.model);
    let fine = mrtune::fit::predict::rms_error(
        &model,
        &Drive {
            step_factor: 0.5 * Drive::of(damper).step_factor,
            ..Drive::of(damper)
        },
        est,
    )
    .unwrap_or(f64::NAN);
    (fine - rms).abs()
}

/// A warning for every stretch where the fitted force falls as the velocity grows.
fn warn_non_monotonic(damper: &DamperConfig, levels: &[f64], est: &[Sample]) {
    let v_max = est.iter().map(|x| x.v.abs()).fold(0.0, f64::max);
    let branched = mrtune::model::DamperModel::from(&damper.model).uses_branch();
    for (i, w, v0, v1) in mrtune::fit::models::non_monotonic(&damper.model, levels, v_max) {
        eprintln!(
            "warning: the fitted force falls with velocity at {i} A{} between v = {v0:.4} and {v1:.4} m/s; a damper's force should grow with velocity, so check the data there (or try --model hard-point)",
            if branched {
                if w > 0.5 { ", positive-acceleration branch" } else { ", negative-acceleration branch" }
            } else {
                ""
            }
        );
    }
}

/// `damper.toml`: the fitted model, headed by where it came from and how well it fits.
fn damper_toml(
    damper: &DamperConfig,
    rep: &FitReport,
    name: &str,
    data_path: &Path,
) -> Result<String, Failure> {
    let vtext = rep.validation.as_ref().map_or(String::new(), |v| {
        format!(
            "\n# validation ({} samples the fit never saw): RMS error {:.4} N, R² {:.6}",
            v.samples, v.rms_error_n, v.r2
        )
    });
    Ok(format!(
        "# damper model fitted by mrtune {} from {} ({name}, {})\n# RMS error {:.4} N, max {:.4} N, R² {:.6} on the {} samples fitted{vtext}\n{}",
        env!("CARGO_PKG_VERSION"),
        data_path.display(),
        rep.method,
        rep.fit.rms_error_n,
        rep.fit.max_error_n,
        rep.fit.r2,
        rep.fit.samples,
        toml::to_string(damper).map_err(io)?
    ))
}

/// The fit's figures on stdout: the fitted part, the validation part, the sub-step check
/// and the comparison.
fn print_fit(
    rep: &FitReport,
    name: &str,
    fit_time: f64,
    step_change: f64,
    comparison: &[Compared],
) {
    println!(
        "{name} fit ({}, {fit_time:.1} s): RMS error {:.3} N, max {:.3} N, R² {:.5} on the {} samples fitted",
        rep.method, rep.fit.rms_error_n, rep.fit.max_error_n, rep.fit.r2, rep.fit.samples
    );
    print_levels(&rep.fit);
    if let Some(v) = &rep.validation {
        println!(
            "validation ({} samples the fit never saw): RMS error {:.3} N, max {:.3} N, R² {:.5}, E_t {:.4}, E_x {:.4}, E_v {:.4}",
            v.samples, v.rms_error_n, v.max_error_n, v.r2, v.e_t, v.e_x, v.e_v
        );
        print_levels(v);
    }
    println!("integration: halving the sub-step moves the RMS error by {step_change:.2e} N");
    if comparison.len() > 1 {
        print_comparison(comparison);
    }
}

/// `fit_report.json`: the report, the run's facts in `extra`, the plan and the comparison.
fn write_fit_report(
    out: &Path,
    rep: &FitReport,
    plan: &FitPlan,
    extra: serde_json::Value,
    comparison: &[Compared],
) -> Result<(), Failure> {
    let mut json = serde_json::to_value(rep).map_err(io)?;
    if let (Some(o), serde_json::Value::Object(e)) = (json.as_object_mut(), extra) {
        o.extend(e);
    }
    json["plan"] = serde_json::to_value(plan).map_err(io)?;
    if comparison.len() > 1 {
        json["comparison"] = serde_json::to_value(comparison).map_err(io)?;
    }
    write_atomic(
        &out.join("fit_report.json"),
        format!("{}\n", serde_json::to_string_pretty(&json).map_err(io)?).as_bytes(),
    )
}

/// One row of the model comparison.
#[derive(serde::Serialize)]
struct Compared {
    model: String,
    method: String,
    fit_rms_error_n: f64,
    validation_rms_error_n: Option<f64>,
    validation_r2: Option<f64>,
}

fn print_comparison(rows: &[Compared]) {
    println!("model comparison (the first is the one written to damper.toml):");
    println!("  model         method   RMS fitted [N]   RMS validation [N]   R² validation");
    for r in rows {
        println!(
            "  {:<13} {:<8} {:>14.3}   {:>18}   {:>13}",
            r.model,
            r.method,
            r.fit_rms_error_n,
            r.validation_rms_error_n
                .map_or("-".to_string(), |v| format!("{v:.3}")),
            r.validation_r2
                .map_or("-".to_string(), |v| format!("{v:.5}"))
        );
    }
    let best = |key: &dyn Fn(&Compared) -> f64| {
        rows.iter()
            .min_by(|a, b| key(a).total_cmp(&key(b)))
            .map(|r| r.model.clone())
            .unwrap_or_default()
    };
    if rows.iter().all(|r| r.validation_rms_error_n.is_some()) {
        println!(
            "generalises best (lowest RMS error on the data the fits never saw): {}",
            best(&|r| r.validation_rms_error_n.unwrap_or(f64::INFINITY))
        );
    } else {
        println!(
            "fits best (no validation data, so this says nothing of generalisation): {}",
            best(&|r| r.fit_rms_error_n)
        );
    }
}

fn print_levels(s: &mrtune::fit::predict::Score) {
    for l in &s.per_current {
        println!(
            "  {:>6.3} A ({:>6} samples): RMS {:>8.3} N ({:>5.1} %), max {:>8.3} N ({:>5.1} %)",
            l.current_a, l.samples, l.rms_error_n, l.rms_error_pct, l.max_error_n, l.max_error_pct
        );
    }
    if let Some(l) = &s.between_levels {
        println!(
            "  between levels ({:>6} samples): RMS {:>8.3} N, max {:>8.3} N",
            l.samples, l.rms_error_n, l.max_error_n
        );
    }
}

type Fitted = (
    DamperConfig,
    &'static str,
    &'static str,
    Option<u64>,
    Option<u64>,
);

fn fit_model(
    m: &ModelFit,
    method: Option<Method>,
    a: &FitArgs,
    s: &[Sample],
    i_max: f64,
) -> Result<Fitted, Failure> {
    let plain = |model, lag: f64| DamperConfig {
        i_max_a: i_max,
        coil_lag_per_s: lag,
        slew_limit_a_per_s: None,
        test_machine: Default::default(),
        model,
    };
    // the static models see the command through the coil lag they will be scored with
    let filtered = |lag: f64| -> Vec<Sample> {
        let c = filtered_currents(s, lag);
        s.iter()
            .zip(c)
            .map(|(x, c)| Sample { current: c, ..*x })
            .collect()
    };
    Ok(match m {
        ModelFit::Polynomial { coil_lag_per_s } => {
            let f = filtered(*coil_lag_per_s);
            match method {
                Some(Method::Ga) => {
                    let r = fit_polynomial_ga(
                        &f,
                        a.seed.unwrap_or(1),
                        a.population.unwrap_or(80),
                        a.generations.unwrap_or(400),
                        &mut Progress::new(
                            "GA",
                            &[
                                "positive-acceleration branch",
                                "negative-acceleration branch",
                            ],
                            20,
                            None,
                        ),
                    );
                    (
                        plain(r.model, *coil_lag_per_s),
                        "polynomial",
                        "ga",
                        Some(r.seed),
                        Some(r.evaluations),
                    )
                }
                _ => {
                    let p = if is_levelled(&f) {
                        fit_polynomial_ls(&f)
                    } else {
                        fit_polynomial_joint(&f)
                    };
                    (
                        plain(DamperModelConfig::Polynomial(p), *coil_lag_per_s),
                        "polynomial",
                        "ls",
                        None,
                        None,
                    )
                }
            }
        }
        ModelFit::HardPoint { coil_lag_per_s } => {
            let f = filtered(*coil_lag_per_s);
            let h = fit_hard_point(&f).map_err(|e| input(anyhow!("{e}")))?;
            (
                plain(DamperModelConfig::HardPoint(h), *coil_lag_per_s),
                "hard-point",
                "ls",
                None,
                None,
            )
        }
        ModelFit::BoucWen(b) => {
            let algo = match b.algorithm {
                mrtune::ga::Algorithm::Cmaes(_) => "CMA-ES",
                mrtune::ga::Algorithm::Ga => "GA",
                _ => "search",
            };
            let mut progress = Progress::new(algo, &["Bouc–Wen"], 1, Some(b.max_evaluations));
            let r = spencer::fit(s, b, i_max, &mut progress).map_err(|e| input(anyhow!(e)))?;
            (
                r.damper,
                "bouc-wen",
                b.algorithm.name(),
                Some(b.seed),
                Some(r.result.evaluations),
            )
        }
    })
}
