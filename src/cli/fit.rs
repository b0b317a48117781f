//! `mrtune characterize` (virtual test rig → dataset) and `mrtune fit` (dataset → damper model
//! file, fit report, loop plots).

use std::fs;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{anyhow, Context};
use clap::ValueEnum;
use plotters::prelude::*;

use super::plots::ensure_font;
use super::util::{read_text, write_atomic};
use super::{input, io, CliResult};
use mrtune::config::{parse_toml, DamperConfig, DamperModelConfig};
use mrtune::fit::data::{current_levels, parse_csv, same_level, to_csv, Sample, COLUMNS};
use mrtune::fit::models::{
    fit_bouc_wen_ga, fit_hard_point, fit_polynomial_ga, fit_polynomial_ls, report,
};
use mrtune::fit::rig::{characterize, RigTestConfig};
use mrtune::ga::{Control, Engine, GenerationStats, Observer, Timing};

#[derive(clap::Args, Debug)]
pub struct CharacterizeArgs {
    /// Virtual rig config (TOML; default: spec §3.1.4 test on the scaled Bouc–Wen damper).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Output folder for dataset.csv and dataset.meta.json.
    #[arg(long, default_value = "data")]
    out: PathBuf,
    /// Overwrite an existing dataset.
    #[arg(long)]
    force: bool,
}

pub fn characterize_cmd(a: CharacterizeArgs) -> CliResult {
    let cfg: RigTestConfig = match &a.config {
        Some(p) => parse_toml(&read_text(p)?)
            .with_context(|| format!("invalid test-rig config {}", p.display()))
            .map_err(input)?,
        None => RigTestConfig::default(),
    };
    cfg.validate()
        .with_context(|| {
            format!(
                "invalid test-rig config {}",
                a.config
                    .as_deref()
                    .unwrap_or(Path::new("(defaults)"))
                    .display()
            )
        })
        .map_err(input)?;
    let data = a.out.join("dataset.csv");
    if data.exists() && !a.force {
        return Err(input(anyhow!(
            "{} exists; refusing to overwrite it (pass --force)",
            data.display()
        )));
    }
    let samples = characterize(&cfg);
    fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot create {}", a.out.display()))
        .map_err(io)?;
    write_atomic(&data, to_csv(&samples).as_bytes())?;
    let meta = serde_json::json!({
        "mrtune_version": env!("CARGO_PKG_VERSION"),
        "generator": "mrtune characterize (virtual crank-slider rig)",
        "columns": COLUMNS,
        "units": ["-", "s", "m", "m/s", "m/s^2", "A", "N"],
        "samples": samples.len(),
        "tests": cfg.frequencies_hz.len() * cfg.currents_a.len(),
        "first_cycle_dropped": true,
        "config": cfg,
    });
    write_atomic(
        &a.out.join("dataset.meta.json"),
        serde_json::to_string_pretty(&meta).map_err(io)?.as_bytes(),
    )?;
    println!(
        "wrote {} ({} samples, {} tests) and dataset.meta.json",
        data.display(),
        samples.len(),
        cfg.frequencies_hz.len() * cfg.currents_a.len()
    );
    Ok(ExitCode::SUCCESS)
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Model {
    Polynomial,
    HardPoint,
    BoucWen,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Method {
    Ls,
    Ga,
}

#[derive(clap::Args, Debug)]
pub struct FitArgs {
    /// Test data (CSV: test_id,time_s,displacement_m,[velocity_m_s,acceleration_m_s2,]current_a,force_n).
    data: PathBuf,
    /// Damper model to fit: the thesis' sixth-order polynomial with positive/negative
    /// acceleration branches, a hard-point (look-up) table, or a Bouc–Wen model.
    #[arg(long, value_enum, default_value = "polynomial")]
    model: Model,
    /// Fitting method (default: ls, except bouc-wen which needs ga).
    #[arg(long, value_enum)]
    method: Option<Method>,
    /// Seed of a GA fit.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Population of a GA fit (default: 80 for the polynomial, per branch; 40 for Bouc–Wen).
    #[arg(long)]
    population: Option<usize>,
    /// Generations of a GA fit (default: 400 for the polynomial, per branch; 60 for Bouc–Wen).
    #[arg(long)]
    generations: Option<u64>,
    /// Cut-off of the zero-phase low-pass used when velocity/acceleration must be derived [Hz].
    #[arg(long, default_value_t = 50.0)]
    cutoff_hz: f64,
    /// Output folder for damper.toml, fit_report.json and the plots.
    #[arg(long)]
    out: PathBuf,
    /// Overwrite existing outputs.
    #[arg(long)]
    force: bool,
}

/// The GA fit's log: which fit (a branch of the polynomial, or Bouc–Wen), generation,
/// evaluations, best RMS residual and speed, every 20 generations.
struct Progress {
    labels: &'static [&'static str],
    run: usize,
}

impl Progress {
    fn new(labels: &'static [&'static str]) -> Self {
        Progress { labels, run: 0 }
    }
}

impl Observer for Progress {
    fn on_generation(&mut self, s: &GenerationStats, _: &Engine, t: &Timing) -> Control {
        if s.generation.is_multiple_of(20) {
            let label = self.labels.get(self.run).copied().unwrap_or("fit");
            eprintln!(
                "  GA fit, {label}: generation {}, {} evaluations, best RMS residual {:.4} N ({:.0} evaluations/s)",
                s.generation, s.evaluations, s.best_cost, t.evals_per_s
            );
        }
        Control::Continue
    }
    fn on_finish(&mut self, _: &mrtune::ga::GaResult) {
        self.run += 1;
    }
}

pub fn fit_cmd(a: FitArgs) -> CliResult {
    let method = a.method.unwrap_or(if a.model == Model::BoucWen {
        Method::Ga
    } else {
        Method::Ls
    });
    match (a.model, method) {
        (Model::HardPoint, Method::Ga) => {
            return Err(input(anyhow!(
                "--model hard-point is fitted by --method ls only"
            )))
        }
        (Model::BoucWen, Method::Ls) => {
            return Err(input(anyhow!(
                "--model bouc-wen is nonlinear in its parameters: use --method ga"
            )))
        }
        _ => {}
    }
    if !(a.cutoff_hz.is_finite() && a.cutoff_hz > 0.0) {
        return Err(input(anyhow!("--cutoff-hz {}: must be > 0", a.cutoff_hz)));
    }
    let (population, generations) = match a.model {
        Model::Polynomial => (a.population.unwrap_or(80), a.generations.unwrap_or(400)),
        _ => (a.population.unwrap_or(40), a.generations.unwrap_or(60)),
    };
    if population < 2 {
        return Err(input(anyhow!("--population {population}: must be >= 2")));
    }
    if generations == 0 {
        return Err(input(anyhow!("--generations 0: must be >= 1")));
    }
    let text = read_text(&a.data)?;
    let ds = parse_csv(&text, a.cutoff_hz)
        .with_context(|| format!("invalid data file {}", a.data.display()))
        .map_err(input)?;
    let target = a.out.join("damper.toml");
    if target.exists() && !a.force {
        return Err(input(anyhow!(
            "{} exists; refusing to overwrite it (pass --force)",
            target.display()
        )));
    }
    let s = &ds.samples;
    let levels = current_levels(s);
    eprintln!(
        "{}: {} samples, {} current levels ({} A){}",
        a.data.display(),
        s.len(),
        levels.len(),
        levels
            .iter()
            .map(|c| format!("{c}"))
            .collect::<Vec<_>>()
            .join(", "),
        if ds.derived {
            ", velocity and acceleration derived from displacement"
        } else {
            ""
        }
    );
    let (model, name, seed, evals) = match (a.model, method) {
        (Model::Polynomial, Method::Ls) => (
            DamperModelConfig::Polynomial(fit_polynomial_ls(s)),
            "polynomial",
            None,
            None,
        ),
        (Model::Polynomial, Method::Ga) => {
            let f = fit_polynomial_ga(
                s,
                a.seed,
                population,
                generations,
                &mut Progress::new(&[
                    "positive-acceleration branch",
                    "negative-acceleration branch",
                ]),
            );
            (f.model, "polynomial", Some(f.seed), Some(f.evaluations))
        }
        (Model::HardPoint, _) => (
            DamperModelConfig::HardPoint(
                fit_hard_point(s).map_err(|e| input(anyhow!("{}: {e}", a.data.display())))?,
            ),
            "hard-point",
            None,
            None,
        ),
        (Model::BoucWen, _) => {
            let f = fit_bouc_wen_ga(
                s,
                a.seed,
                population,
                generations,
                &mut Progress::new(&["Bouc–Wen"]),
            );
            (f.model, "bouc-wen", Some(f.seed), Some(f.evaluations))
        }
    };
    let i_max = levels.last().copied().filter(|&c| c > 0.0).unwrap_or(1.5);
    let damper = DamperConfig {
        i_max_a: i_max,
        coil_lag_per_s: 190.0,
        model,
    };
    damper.validate("").map_err(|e| {
        input(anyhow!(
            "the fitted model is not valid ({e}); check the data"
        ))
    })?;
    let (mut rep, pred) = report(
        &damper,
        s,
        name,
        if method == Method::Ls { "ls" } else { "ga" },
    )
    .ok_or_else(|| input(anyhow!("the fitted model diverges on the data")))?;
    if !(rep.rms_error_n.is_finite() && rep.max_error_n.is_finite() && rep.r2.is_finite()) {
        return Err(input(anyhow!(
            "{}: the fit has RMS error {} N and R² {}: the forces are out of the range a damper model can represent (largest |force| {:e} N); nothing written",
            a.data.display(),
            rep.rms_error_n,
            rep.r2,
            s.iter().map(|x| x.force.abs()).fold(0.0, f64::max)
        )));
    }
    rep.derived_kinematics = ds.derived;
    let v_max = s.iter().map(|x| x.v.abs()).fold(0.0, f64::max);
    let branched = mrtune::model::damper::DamperModel::from_config(&damper.model).uses_branch();
    for (i, w, v0, v1) in mrtune::fit::models::non_monotonic(&damper.model, &levels, v_max) {
        eprintln!(
            "warning: the fitted force falls with velocity at {i} A{} between v = {v0:.4} and {v1:.4} m/s; a damper's force should grow with velocity, so check the data there (or try --model hard-point)",
            if branched {
                if w > 0.5 { ", positive-acceleration branch" } else { ", negative-acceleration branch" }
            } else {
                ""
            }
        );
    }
    rep.seed = seed;
    rep.evaluations = evals;
    fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot create {}", a.out.display()))
        .map_err(io)?;
    let toml_text = format!(
        "# damper model fitted by mrtune {} from {} ({name}, {})\n# RMS error {:.4} N, max {:.4} N, R² {:.6}\n{}",
        env!("CARGO_PKG_VERSION"),
        a.data.display(),
        rep.method,
        rep.rms_error_n,
        rep.max_error_n,
        rep.r2,
        toml::to_string(&damper).map_err(io)?
    );
    write_atomic(&target, toml_text.as_bytes())?;
    write_atomic(
        &a.out.join("fit_report.json"),
        format!("{}\n", serde_json::to_string_pretty(&rep).map_err(io)?).as_bytes(),
    )?;
    plot_loops(&a.out, s, &pred).map_err(|e| io(e.context("rendering fit plots")))?;
    println!(
        "{name} fit ({}): RMS error {:.3} N, max {:.3} N, R² {:.5}",
        rep.method, rep.rms_error_n, rep.max_error_n, rep.r2
    );
    for l in &rep.per_current {
        println!(
            "  {:>5.2} A: RMS {:>7.3} N ({:>5.1} %), max {:>7.3} N ({:>5.1} %)",
            l.current_a, l.rms_error_n, l.rms_error_pct, l.max_error_n, l.max_error_pct
        );
    }
    println!(
        "wrote {}, fit_report.json and plots in {}",
        target.display(),
        a.out.display()
    );
    Ok(ExitCode::SUCCESS)
}

fn err_at<E: std::fmt::Display>(path: &Path, e: E) -> anyhow::Error {
    anyhow!("cannot write {}: {e}", path.display())
}

/// Force–velocity and force–displacement loops (fitted lines under measured dots, one colour
/// per current), the residuals against velocity, and peak force against current.
fn plot_loops(dir: &Path, s: &[Sample], pred: &[f64]) -> anyhow::Result<()> {
    ensure_font();
    let levels = current_levels(s);
    let fmax = s
        .iter()
        .map(|x| x.force.abs())
        .chain(pred.iter().map(|p| p.abs()))
        .fold(0.0, f64::max)
        * 1.1;
    for (file, title, xname, pick) in [
        (
            "force_velocity.png",
            "Force–velocity loops",
            "velocity [m/s]",
            0,
        ),
        (
            "force_displacement.png",
            "Force–displacement loops",
            "displacement [m]",
            1,
        ),
    ] {
        let xs = |x: &Sample| if pick == 0 { x.v } else { x.x };
        let xm = s.iter().map(|x| xs(x).abs()).fold(0.0, f64::max) * 1.05;
        let path = dir.join(file);
        let root = BitMapBackend::new(&path, (1000, 700)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err_at(&path, e))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!("{title}: measured (dots) and fitted (lines)"),
                ("sans-serif", 22),
            )
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(-xm..xm, -fmax..fmax)
            .map_err(|e| err_at(&path, e))?;
        chart
            .configure_mesh()
            .x_desc(xname)
            .y_desc("force [N]")
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(|e| err_at(&path, e))?;
        for (k, &l) in levels.iter().enumerate() {
            let col = Palette99::pick(k).to_rgba();
            let idx: Vec<usize> = (0..s.len())
                .filter(|&j| same_level(s[j].current, l))
                .collect();
            // the fitted loop as a line underneath, the measured samples as dots on top
            chart
                .draw_series(LineSeries::new(
                    idx.iter().map(|&j| (xs(&s[j]), pred[j])),
                    col.stroke_width(1),
                ))
                .map_err(|e| err_at(&path, e))?
                .label(format!("{l} A"))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2))
                });
            let stride = (idx.len() / 400).max(1);
            chart
                .draw_series(
                    idx.iter()
                        .step_by(stride)
                        .map(|&j| Circle::new((xs(&s[j]), s[j].force), 2, col.mix(0.55).filled())),
                )
                .map_err(|e| err_at(&path, e))?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .border_style(BLACK)
            .background_style(WHITE.mix(0.8))
            .label_font(("sans-serif", 13))
            .draw()
            .map_err(|e| err_at(&path, e))?;
        root.present().map_err(|e| err_at(&path, e))?;
    }
    // residuals: measured − fitted against velocity, one colour per current
    let path = dir.join("residuals.png");
    let root = BitMapBackend::new(&path, (1000, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err_at(&path, e))?;
    let vm = s.iter().map(|x| x.v.abs()).fold(0.0, f64::max).max(1e-9) * 1.05;
    let rm = s
        .iter()
        .zip(pred)
        .map(|(x, p)| (x.force - p).abs())
        .filter(|r| r.is_finite())
        .fold(0.0, f64::max)
        .max(1e-9)
        * 1.1;
    let mut chart = ChartBuilder::on(&root)
        .caption("Residuals: measured − fitted force", ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(-vm..vm, -rm..rm)
        .map_err(|e| err_at(&path, e))?;
    chart
        .configure_mesh()
        .x_desc("velocity [m/s]")
        .y_desc("residual [N]")
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| err_at(&path, e))?;
    for (k, &l) in levels.iter().enumerate() {
        let col = Palette99::pick(k).to_rgba();
        let idx: Vec<usize> = (0..s.len())
            .filter(|&j| same_level(s[j].current, l))
            .collect();
        let stride = (idx.len() / 600).max(1);
        chart
            .draw_series(
                idx.iter().step_by(stride).map(|&j| {
                    Circle::new((s[j].v, s[j].force - pred[j]), 2, col.mix(0.6).filled())
                }),
            )
            .map_err(|e| err_at(&path, e))?
            .label(format!("{l} A"))
            .legend(move |(x, y)| Circle::new((x + 10, y), 3, col.filled()));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .border_style(BLACK)
        .background_style(WHITE.mix(0.8))
        .label_font(("sans-serif", 13))
        .draw()
        .map_err(|e| err_at(&path, e))?;
    root.present().map_err(|e| err_at(&path, e))?;
    let path = dir.join("force_current.png");
    let root = BitMapBackend::new(&path, (800, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err_at(&path, e))?;
    let imax = levels.last().copied().unwrap_or(1.0).max(1e-3) * 1.05;
    let peaks: Vec<(f64, f64, f64)> = levels
        .iter()
        .map(|&l| {
            let idx = (0..s.len()).filter(|&j| same_level(s[j].current, l));
            let (m, p) = idx.fold((0.0_f64, 0.0_f64), |(m, p), j| {
                (m.max(s[j].force.abs()), p.max(pred[j].abs()))
            });
            (l, m, p)
        })
        .collect();
    let mut chart = ChartBuilder::on(&root)
        .caption("Peak damping force against current", ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..imax, 0.0..fmax)
        .map_err(|e| err_at(&path, e))?;
    chart
        .configure_mesh()
        .x_desc("current [A]")
        .y_desc("peak |force| [N]")
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| err_at(&path, e))?;
    chart
        .draw_series(LineSeries::new(peaks.iter().map(|p| (p.0, p.1)), BLACK).point_size(4))
        .map_err(|e| err_at(&path, e))?
        .label("measured")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
    chart
        .draw_series(
            LineSeries::new(peaks.iter().map(|p| (p.0, p.2)), BLUE.stroke_width(2)).point_size(3),
        )
        .map_err(|e| err_at(&path, e))?
        .label("fitted")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE));
    chart
        .configure_series_labels()
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .draw()
        .map_err(|e| err_at(&path, e))?;
    root.present().map_err(|e| err_at(&path, e))?;
    Ok(())
}
