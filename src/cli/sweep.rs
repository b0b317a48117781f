//! `mrtune sweep`: the picture an NVH engineer looks at first. Over a frequency grid, for the
//! damper at 0 A, at I_max and any gain sets: the RMS acceleration ratio per DOF and the
//! transmitted-force ratio against the passive mount (spec §4.6), as a table, JSON, CSV and
//! one PNG with two panels and a marked √2·f_n.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{anyhow, Context, Result};
use clap::ValueEnum;
use plotters::coord::Shift;
use plotters::prelude::*;
use rayon::prelude::*;
use serde::Serialize;

use super::plots::ensure_font;
use super::util::{ensure_new, load_rig, write_atomic};
use super::{input, io, CliResult};
use mrtune::config::{ControllerConfig, ForceTrackingConfig, RigConfig};
use mrtune::control::ForcePi;
use mrtune::sim::{Metrics, Simulator};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Format {
    Table,
    Json,
    Csv,
}

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Gain sets (best.json) to add as curves.
    gainsets: Vec<PathBuf>,
    /// Rig config (default: the embedded configs/rig.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Lowest frequency [Hz].
    #[arg(long, default_value_t = 2.0)]
    from: f64,
    /// Highest frequency [Hz].
    #[arg(long, default_value_t = 40.0)]
    to: f64,
    /// Number of frequencies, log-spaced.
    #[arg(long, default_value_t = 30)]
    points: usize,
    /// Simulated time per frequency [s]; metrics over its second half.
    #[arg(long, default_value_t = 4.0)]
    duration: f64,
    /// Output format on standard output.
    #[arg(long, value_enum, default_value = "table")]
    format: Format,
    /// Write the PNG here.
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Overwrite an existing plot.
    #[arg(long)]
    force: bool,
}

/// One curve: a controller's ratios to passive over the grid.
#[derive(Debug, Clone, Serialize)]
pub struct Curve {
    pub name: String,
    /// RMS acceleration ratio to passive per frequency, [bounce, pitch, roll].
    pub accel_ratio: Vec<[f64; 3]>,
    /// RMS transmitted-force ratio to passive per frequency.
    pub force_ratio: Vec<f64>,
    /// Mean coil current per frequency [A].
    pub mean_current_a: Vec<f64>,
}

/// A whole sweep.
#[derive(Debug, Clone, Serialize)]
pub struct Sweep {
    pub frequencies_hz: Vec<f64>,
    /// Passive bounce natural frequency f_n [Hz] and the isolation crossover √2·f_n.
    pub bounce_natural_hz: f64,
    pub crossover_hz: f64,
    /// The passive mount's RMS values per frequency: [z̈, θ̈, φ̈] and F_T [N].
    pub passive_rms: Vec<[f64; 3]>,
    pub passive_force_rms_n: Vec<f64>,
    pub curves: Vec<Curve>,
}

/// Most frequencies of a sweep (`--points`).
pub const MAX_POINTS: usize = 10_000;

/// The grid: `points` log-spaced frequencies from `from` to `to`.
pub fn grid(from: f64, to: f64, points: usize) -> Vec<f64> {
    (0..points)
        .map(|k| {
            if points == 1 {
                from
            } else {
                from * libm::pow(to / from, k as f64 / (points - 1) as f64)
            }
        })
        .collect()
}

/// Runs the sweep: every (frequency, controller) pair in parallel, results in grid order.
pub fn compute(
    rig: &RigConfig,
    freqs: &[f64],
    controllers: &[(String, ControllerConfig, ForceTrackingConfig)],
) -> Sweep {
    let sim0 = Simulator::from(rig);
    let run = |c: Option<&(String, ControllerConfig, ForceTrackingConfig)>, f: f64| -> Metrics {
        let sim = match c {
            None => sim0.passive(),
            Some((_, c, ft)) => {
                let mut s = sim0.clone();
                s.outer = c.outer(s.i_max);
                s.force_pi = ForcePi {
                    kp: ft.kp_a_per_n,
                    ki: ft.ki_a_per_n_s,
                    i_max: s.i_max,
                };
                s
            }
        };
        let sc = sim.scenario(f);
        let mut ws = sim.workspace();
        // a diverged run has no ratio: NaN, drawn as a gap
        sim.run(&sc, &mut ws).unwrap_or_else(|_| Metrics {
            rms: [f64::NAN; 3],
            transmitted_rms_n: f64::NAN,
            mean_current_a: f64::NAN,
            ..Metrics::default()
        })
    };
    let jobs: Vec<(usize, Option<usize>)> = (0..freqs.len())
        .flat_map(|i| {
            std::iter::once((i, None)).chain((0..controllers.len()).map(move |c| (i, Some(c))))
        })
        .collect();
    let out: Vec<Metrics> = jobs
        .par_iter()
        .map(|&(i, c)| run(c.map(|c| &controllers[c]), freqs[i]))
        .collect();
    let per = controllers.len() + 1;
    let passive: Vec<&Metrics> = (0..freqs.len()).map(|i| &out[i * per]).collect();
    let ratio = |x: f64, p: f64| if p > 0.0 { x / p } else { f64::NAN };
    let curves = controllers
        .iter()
        .enumerate()
        .map(|(c, (name, _, _))| {
            let ms: Vec<&Metrics> = (0..freqs.len()).map(|i| &out[i * per + 1 + c]).collect();
            Curve {
                name: name.clone(),
                accel_ratio: ms
                    .iter()
                    .zip(&passive)
                    .map(|(m, p)| {
                        [
                            ratio(m.rms[0], p.rms[0]),
                            ratio(m.rms[1], p.rms[1]),
                            ratio(m.rms[2], p.rms[2]),
                        ]
                    })
                    .collect(),
                force_ratio: ms
                    .iter()
                    .zip(&passive)
                    .map(|(m, p)| ratio(m.transmitted_rms_n, p.transmitted_rms_n))
                    .collect(),
                mean_current_a: ms.iter().map(|m| m.mean_current_a).collect(),
            }
        })
        .collect();
    let fn_bounce = bounce_natural_hz(&sim0);
    Sweep {
        frequencies_hz: freqs.to_vec(),
        bounce_natural_hz: fn_bounce,
        crossover_hz: std::f64::consts::SQRT_2 * fn_bounce,
        passive_rms: passive.iter().map(|p| p.rms).collect(),
        passive_force_rms_n: passive.iter().map(|p| p.transmitted_rms_n).collect(),
        curves,
    }
}

/// Undamped bounce natural frequency √(K_zz/M)/2π of the rig [Hz].
pub fn bounce_natural_hz(sim: &Simulator) -> f64 {
    (sim.plant.k[0][0] / sim.plant.mass[0]).sqrt() / (2.0 * std::f64::consts::PI)
}

/// The two-panel PNG: mean RMS acceleration ratio over the three DOFs, and the
/// transmitted-force ratio, both on log axes against log frequency, with √2·f_n marked.
pub fn plot(path: &Path, s: &Sweep) -> Result<()> {
    ensure_font();
    let err = |e: &dyn std::fmt::Display| anyhow!("cannot write {}: {e}", path.display());
    super::plots::png(path, (1000, 900), |root| {
        root.fill(&WHITE).map_err(|e| err(&e))?;
        let (top, bottom) = root.split_vertically(450);
        for (area, panel) in [
            (&top, SweepPanel::Acceleration),
            (&bottom, SweepPanel::Force),
        ] {
            draw_panel(area, s, panel).map_err(|e| err(&e))?;
        }
        root.present().map_err(|e| err(&e))?;
        Ok(())
    })
}

/// One panel of the sweep plot.
#[derive(Clone, Copy, PartialEq, Eq)]
enum SweepPanel {
    /// The mean of the three DOFs' RMS acceleration ratios.
    Acceleration,
    /// The RMS transmitted-force ratio.
    Force,
}

impl SweepPanel {
    fn title(self) -> &'static str {
        match self {
            Self::Acceleration => "RMS acceleration / passive (mean of bounce, pitch and roll)",
            Self::Force => "RMS transmitted force F_T / passive",
        }
    }

    /// The panel's curve of one controller.
    fn curve(self, c: &Curve) -> Vec<f64> {
        match self {
            Self::Acceleration => c
                .accel_ratio
                .iter()
                .map(|a| (a[0] + a[1] + a[2]) / 3.0)
                .collect(),
            Self::Force => c.force_ratio.clone(),
        }
    }
}

/// The curves' colours, in order (then repeated).
const COLOURS: [RGBColor; 7] = [
    BLUE,
    RED,
    RGBColor(0, 140, 0),
    MAGENTA,
    RGBColor(200, 120, 0),
    CYAN,
    BLACK,
];

/// One panel: log-log axes with labelled decades, the passive line at 1, √2·f_n dashed, and
/// every controller's curve with its dip (least ratio) ringed and named in the legend.
fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    s: &Sweep,
    panel: SweepPanel,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let f0 = s.frequencies_hz.first().copied().unwrap_or(1.0);
    let f1 = s
        .frequencies_hz
        .last()
        .copied()
        .unwrap_or(f0 * 2.0)
        .max(f0 * 1.01);
    let fx = super::plots::log_ticks(f0, f1);
    let values: Vec<f64> = s
        .curves
        .iter()
        .flat_map(|c| panel.curve(c))
        .filter(|v| v.is_finite() && *v > 0.0)
        .collect();
    let lo = values.iter().copied().fold(1.0_f64, f64::min) * 0.8;
    let hi = values.iter().copied().fold(1.0_f64, f64::max) * 1.25;
    let ly = super::plots::log_ticks(lo, hi);
    let mut chart = ChartBuilder::on(area)
        .caption(panel.title(), ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(
            (f0..f1)
                .log_scale()
                .with_key_points(fx.0)
                .with_light_points(fx.1),
            (lo..hi)
                .log_scale()
                .with_key_points(ly.0)
                .with_light_points(ly.1),
        )?;
    chart
        .configure_mesh()
        .x_desc("excitation frequency [Hz]")
        .y_desc("ratio to passive")
        .x_label_formatter(&|x| super::plots::log_tick_text(*x))
        .y_label_formatter(&|y| super::plots::log_tick_text(*y))
        .bold_line_style(RGBColor(200, 200, 200))
        .light_line_style(RGBColor(235, 235, 235))
        .label_style(("sans-serif", 14))
        .draw()?;
    chart
        .draw_series(LineSeries::new(vec![(f0, 1.0), (f1, 1.0)], BLACK.mix(0.4)))?
        .label("passive mount")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.mix(0.4)));
    let xc = s.crossover_hz;
    if xc > f0 && xc < f1 {
        chart
            .draw_series(DashedLineSeries::new(
                vec![(xc, lo), (xc, hi)],
                6,
                4,
                BLACK.stroke_width(1),
            ))?
            .label(format!("√2·f_n = {xc:.1} Hz"))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
    }
    for (k, c) in s.curves.iter().enumerate() {
        let col = COLOURS[k % COLOURS.len()];
        let points: Vec<(f64, f64)> = s
            .frequencies_hz
            .iter()
            .copied()
            .zip(panel.curve(c))
            .filter(|(_, y)| y.is_finite() && *y > 0.0)
            .collect();
        // the dip, in numbers: the curve's least ratio and where it is
        let dip = points.iter().copied().min_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((f, y)) = dip {
            chart.draw_series(std::iter::once(Circle::new((f, y), 4, col.filled())))?;
        }
        chart
            .draw_series(LineSeries::new(points, col.stroke_width(2)))?
            .label(match dip {
                Some((f, y)) => format!(
                    "{}: least {} at {} Hz",
                    c.name,
                    super::plots::log_tick_text(y),
                    super::plots::log_tick_text(f)
                ),
                None => c.name.clone(),
            })
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .position(match panel {
            SweepPanel::Acceleration => SeriesLabelPosition::LowerRight,
            SweepPanel::Force => SeriesLabelPosition::UpperLeft,
        })
        .border_style(BLACK)
        .background_style(WHITE.mix(0.85))
        .label_font(("sans-serif", 14))
        .draw()
}

fn csv_text(s: &Sweep) -> String {
    let mut out = String::from(
        "controller,frequency_hz,accel_ratio_bounce,accel_ratio_pitch,accel_ratio_roll,force_ratio,mean_current_a\n",
    );
    for c in &s.curves {
        for (i, f) in s.frequencies_hz.iter().enumerate() {
            let a = c.accel_ratio[i];
            out.push_str(&format!(
                "{},{f:?},{:?},{:?},{:?},{:?},{:?}\n",
                c.name, a[0], a[1], a[2], c.force_ratio[i], c.mean_current_a[i]
            ));
        }
    }
    out
}

fn table(s: &Sweep) {
    println!(
        "passive bounce f_n = {:.2} Hz; isolation crossover √2·f_n = {:.2} Hz. Ratios to the passive mount (< 1 is better).\n",
        s.bounce_natural_hz, s.crossover_hz
    );
    for c in &s.curves {
        println!("{}:", c.name);
        println!(
            "{:>9}  {:>8} {:>8} {:>8}  {:>9}  {:>8}",
            "f [Hz]", "z̈", "θ̈", "φ̈", "F_T", "mean I"
        );
        for (i, f) in s.frequencies_hz.iter().enumerate() {
            let a = c.accel_ratio[i];
            println!(
                "{f:>9.2}  {:>8.3} {:>8.3} {:>8.3}  {:>9.3}  {:>6.3} A",
                a[0], a[1], a[2], c.force_ratio[i], c.mean_current_a[i]
            );
        }
        println!();
    }
}

/// The controllers a sweep compares: the damper at 0 A and at I_max, then the gain sets.
pub fn controllers_for(
    rig: &RigConfig,
    sets: &[(String, ControllerConfig, ForceTrackingConfig)],
) -> Vec<(String, ControllerConfig, ForceTrackingConfig)> {
    let ft = rig.force_tracking;
    let mut v = vec![
        (
            "passive-off (0 A)".to_string(),
            ControllerConfig::PassiveOff,
            ft,
        ),
        (
            format!("passive-on ({} A)", rig.damper.i_max_a),
            ControllerConfig::PassiveOn,
            ft,
        ),
    ];
    v.extend(sets.iter().cloned());
    v
}

/// The sweep's rig: `rig` with the metrics over the second half of `duration`.
pub fn sweep_rig(rig: &RigConfig, duration: f64) -> RigConfig {
    let mut r = rig.clone();
    r.simulation.duration_s = duration;
    r.simulation.window_s = [duration / 2.0, duration];
    r
}

pub fn run(a: Args) -> CliResult {
    if a.points > MAX_POINTS {
        return Err(input(anyhow!(
            "--points {}: at most {MAX_POINTS} frequencies (each is a simulation per controller)",
            a.points
        )));
    }
    if a.points == 0 {
        return Err(input(anyhow!(
            "--points 0: a sweep needs at least one frequency"
        )));
    }
    if !(a.from.is_finite() && a.from > 0.0 && a.to.is_finite() && a.to >= a.from) {
        return Err(input(anyhow!(
            "--from {} --to {}: need 0 < from <= to",
            a.from,
            a.to
        )));
    }
    if !(a.duration.is_finite() && a.duration > 0.0) {
        return Err(input(anyhow!("--duration {}: must be > 0", a.duration)));
    }
    let base = match &a.config {
        Some(p) => load_rig(p)?,
        None => RigConfig::default(),
    };
    let rig = sweep_rig(&base, a.duration);
    let freqs = grid(a.from, a.to, a.points);
    let mut check = rig.clone();
    check.excitation.frequencies_hz = freqs.clone();
    check.excitation.sweep = None;
    check
        .validate()
        .context("invalid sweep settings (--from/--to set the frequencies, --duration the run)")
        .map_err(input)?;
    let mut sets = Vec::new();
    for p in &a.gainsets {
        let g = super::verify::load(p)?;
        sets.push((
            format!("{} ({})", g.controller.label(), p.display()),
            g.controller_config.clone(),
            g.force_tracking,
        ));
    }
    if let Some(p) = &a.plot {
        ensure_new(p, a.force)?;
    }
    let s = compute(&rig, &freqs, &controllers_for(&rig, &sets));
    match a.format {
        Format::Table => table(&s),
        Format::Json => println!("{}", serde_json::to_string_pretty(&s).map_err(io)?),
        Format::Csv => print!("{}", csv_text(&s)),
    }
    if let Some(p) = &a.plot {
        plot(p, &s).map_err(io)?;
        eprintln!("wrote {}", p.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// Writes `sweep.png` and `sweep.csv` for a finished band run (called from `tune`).
pub fn for_run(
    dir: &Path,
    rig: &RigConfig,
    tuned: (String, ControllerConfig, ForceTrackingConfig),
) -> Result<()> {
    let r = sweep_rig(rig, 4.0);
    let s = compute(&r, &grid(2.0, 40.0, 30), &controllers_for(&r, &[tuned]));
    plot(&dir.join("sweep.png"), &s)?;
    write_atomic(&dir.join("sweep.csv"), csv_text(&s).as_bytes()).map_err(|f| match f {
        super::Failure::Input(e) | super::Failure::Io(e) => e,
    })?;
    Ok(())
}
