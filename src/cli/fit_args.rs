//! `mrtune fit`'s command line and the fit plan it resolves to: a fit config file with the
//! flags' overrides, or the flags alone (the model, the method and the record's defaults).

use std::path::{Path, PathBuf};

use anyhow::{anyhow, Context};
use clap::ValueEnum;

use super::util::read_text;
use super::{input, Failure};
use mrtune::fit::plan::{DataSource, FitPlan, ModelFit, Validation};
use mrtune::fit::spencer::BoucWenFit;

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
    Cmaes,
}

#[derive(clap::Args, Debug)]
pub struct FitArgs {
    /// Test data (CSV; see docs/formats.md: test-data CSV). Overrides the config's data.file.
    pub(super) data: Option<PathBuf>,
    /// A fit config (TOML): the record, how to read it, validation and the models to fit.
    #[arg(long)]
    pub(super) config: Option<PathBuf>,
    /// Damper model to fit without a config: the thesis' sixth-order polynomial with
    /// positive/negative acceleration branches, a hard-point (look-up) table, or Spencer's
    /// modified Bouc–Wen with command filter and preload.
    #[arg(long, value_enum)]
    pub(super) model: Option<Model>,
    /// Fitting method (default: ls, except bouc-wen: cmaes).
    #[arg(long, value_enum)]
    pub(super) method: Option<Method>,
    /// Seed of a GA or CMA-ES fit.
    #[arg(long)]
    pub(super) seed: Option<u64>,
    /// Population of a GA fit (polynomial: per branch, default 80; Bouc–Wen: default 16).
    #[arg(long)]
    pub(super) population: Option<usize>,
    /// Generations of a GA fit (polynomial: per branch, default 400; Bouc–Wen: the budget is
    /// population × generations evaluations, default 3000 evaluations).
    #[arg(long)]
    pub(super) generations: Option<u64>,
    /// Cut-off of the zero-phase low-pass used when velocity/acceleration must be derived [Hz].
    #[arg(long)]
    pub(super) cutoff_hz: Option<f64>,
    /// Command voltage per coil current [V/A], for a `command_v` column.
    #[arg(long)]
    pub(super) volts_per_amp: Option<f64>,
    /// The driver's range [A]: the damper's I_max; larger currents are clamped.
    #[arg(long)]
    pub(super) i_max: Option<f64>,
    /// Score the fitted damper on this record too (data the fit never sees).
    #[arg(long, conflicts_with = "holdout")]
    pub(super) validate: Option<PathBuf>,
    /// Hold out the last fraction of the record's samples for validation, in (0, 0.9].
    #[arg(long)]
    pub(super) holdout: Option<f64>,
    /// Output folder for damper.toml, fit_report.json and the plots.
    #[arg(long)]
    pub(super) out: PathBuf,
    /// Overwrite existing outputs.
    #[arg(long)]
    pub(super) force: bool,
}

/// The command line's numbers, checked under their own flags.
fn check_flags(a: &FitArgs) -> Result<(), Failure> {
    let pos = |flag: &str, v: Option<f64>| match v {
        Some(x) if !(x.is_finite() && x > 0.0) => {
            Err(input(anyhow!("{flag} {x}: must be finite and > 0")))
        }
        _ => Ok(()),
    };
    pos("--cutoff-hz", a.cutoff_hz)?;
    pos("--volts-per-amp", a.volts_per_amp)?;
    pos("--i-max", a.i_max)?;
    if let Some(h) = a.holdout {
        if !(h > 0.0 && h <= 0.9) {
            return Err(input(anyhow!("--holdout {h}: must be in (0, 0.9]")));
        }
    }
    if let Some(p) = a.population {
        if !(2..=10_000).contains(&p) {
            return Err(input(anyhow!("--population {p}: must be in [2, 10000]")));
        }
    }
    if let Some(g) = a.generations {
        if !(1..=1_000_000).contains(&g) {
            return Err(input(anyhow!("--generations {g}: must be in [1, 1000000]")));
        }
    }
    Ok(())
}

/// The plan from a config file, with the command line's overrides; or from the command line.
pub(super) fn plan_of(a: &FitArgs) -> Result<(FitPlan, PathBuf, Option<PathBuf>), Failure> {
    check_flags(a)?;
    let (mut plan, base) = match &a.config {
        Some(p) => {
            let plan = FitPlan::from_toml(&read_text(p)?)
                .with_context(|| format!("invalid fit config {}", p.display()))
                .map_err(input)?;
            let base = p.parent().map(Path::to_path_buf).unwrap_or_default();
            (plan, base)
        }
        None => {
            let Some(d) = &a.data else {
                return Err(input(anyhow!(
                    "give a data file (mrtune fit DATA.csv --out DIR) or --config FILE"
                )));
            };
            (command_line_plan(a, d)?, PathBuf::new())
        }
    };
    let data = match &a.data {
        Some(d) => d.clone(),
        None => base.join(&plan.data.file),
    };
    if let Some(v) = a.cutoff_hz {
        plan.data.cutoff_hz = v;
    }
    if let Some(v) = a.volts_per_amp {
        plan.data.volts_per_amp = v;
    }
    if a.i_max.is_some() {
        plan.data.i_max_a = a.i_max;
    }
    if let Some(h) = a.holdout {
        plan.validation = Validation {
            file: None,
            holdout: Some(h),
        };
    }
    let validate = match (&a.validate, &plan.validation.file) {
        (Some(v), _) => {
            plan.validation.holdout = None;
            Some(v.clone())
        }
        (None, Some(f)) => Some(base.join(f)),
        (None, None) => None,
    };
    for m in plan.compare.iter_mut() {
        if let ModelFit::BoucWen(b) = m {
            b.volts_per_amp = plan.data.volts_per_amp;
        }
    }
    if let ModelFit::BoucWen(b) = &mut plan.model {
        if let Some(s) = a.seed {
            b.seed = s;
        }
        if let Some(p) = a.population {
            b.population = p;
        }
        if let Some(g) = a.generations {
            b.max_evaluations = b.population as u64 * g;
        }
        b.volts_per_amp = plan.data.volts_per_amp;
    }
    let what = a
        .config
        .as_deref()
        .map_or("command line".to_string(), |p| p.display().to_string());
    plan.validate()
        .with_context(|| format!("invalid fit settings ({what})"))
        .map_err(input)?;
    Ok((plan, data, validate))
}

/// The plan of `mrtune fit DATA.csv` without a config: the model and method from the flags
/// (polynomial by least squares unless told), the record's defaults.
fn command_line_plan(a: &FitArgs, d: &Path) -> Result<FitPlan, Failure> {
    let model = a.model.unwrap_or(Model::Polynomial);
    let method = a.method.unwrap_or(if model == Model::BoucWen {
        Method::Cmaes
    } else {
        Method::Ls
    });
    let model = match (model, method) {
        (Model::HardPoint, Method::Ls) => ModelFit::HardPoint {
            coil_lag_per_s: 0.0,
        },
        (Model::HardPoint, _) => {
            return Err(input(anyhow!(
                "--model hard-point is fitted by --method ls only"
            )))
        }
        (Model::Polynomial, Method::Cmaes) => {
            return Err(input(anyhow!(
                "--model polynomial is fitted by --method ls or ga"
            )))
        }
        (Model::Polynomial, _) => ModelFit::Polynomial {
            coil_lag_per_s: 0.0,
        },
        (Model::BoucWen, Method::Ls) => {
            return Err(input(anyhow!(
                "--model bouc-wen is nonlinear in its parameters: use --method cmaes or ga"
            )))
        }
        (Model::BoucWen, m) => {
            let mut b = BoucWenFit::default();
            if m == Method::Ga {
                b.algorithm = mrtune::ga::Algorithm::Ga;
                b.population = 40;
                b.max_evaluations = 40 * 60;
            }
            ModelFit::BoucWen(b)
        }
    };
    Ok(FitPlan {
        data: DataSource {
            file: d.display().to_string(),
            volts_per_amp: 1.0,
            i_max_a: None,
            cutoff_hz: 50.0,
        },
        validation: Default::default(),
        model,
        compare: Vec::new(),
    })
}
