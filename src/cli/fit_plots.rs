//! The plots of a damper fit, drawn for broadband records as well as for characterisation
//! matrices: measured against predicted force over a time window, the force–velocity and
//! force–displacement clouds (points, never chords joining samples in file order), and the
//! residuals against time, estimation and validation data apart; and, for a characterisation
//! matrix, the peak force against current.

use std::path::Path;

use anyhow::{anyhow, Result};
use plotters::prelude::*;

use super::plots::ensure_font;
use mrtune::fit::data::{current_levels, is_levelled, same_level, Sample};

fn err_at<E: std::fmt::Display>(path: &Path, e: E) -> anyhow::Error {
    anyhow!("cannot write {}: {e}", path.display())
}

/// One data part to draw: its samples, the predicted forces, a name.
pub struct Part<'a> {
    pub name: &'a str,
    pub samples: &'a [Sample],
    pub pred: &'a [f64],
}

/// Every fit plot into `dir`. Clouds thin each part to at most 5 000 points (evenly in time).
pub fn fit_plots(dir: &Path, parts: &[Part]) -> Result<()> {
    ensure_font();
    window(&dir.join("force_time.png"), parts)?;
    for (file, title, xname, pick) in [
        (
            "force_velocity.png",
            "Force against velocity",
            "velocity [m/s]",
            0,
        ),
        (
            "force_displacement.png",
            "Force against displacement",
            "displacement [m]",
            1,
        ),
    ] {
        cloud(&dir.join(file), title, xname, pick, parts)?;
    }
    residuals(&dir.join("residuals.png"), parts)?;
    match parts.first() {
        Some(p) if is_levelled(p.samples) => peaks(&dir.join("force_current.png"), p),
        _ => Ok(()),
    }
}

/// Peak force against current, measured and predicted, for a characterisation matrix.
fn peaks(path: &Path, p: &Part) -> Result<()> {
    let (s, pred) = (p.samples, p.pred);
    let levels = current_levels(s);
    let fmax = force_range(std::slice::from_ref(p));
    super::plots::png(path, (800, 500), |root| {
        root.fill(&WHITE).map_err(|e| err_at(path, e))?;
        let imax = levels.last().copied().unwrap_or(1.0).max(1e-3) * 1.05;
        let peaks: Vec<(f64, f64, f64)> = levels
            .iter()
            .map(|&l| {
                let idx = (0..s.len()).filter(|&j| same_level(s[j].current, l));
                let (m, q) = idx.fold((0.0_f64, 0.0_f64), |(m, q), j| {
                    (m.max(s[j].force.abs()), q.max(pred[j].abs()))
                });
                (l, m, q)
            })
            .collect();
        let mut chart = ChartBuilder::on(&root)
            .caption("Peak damping force against current", ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..imax, 0.0..fmax)
            .map_err(|e| err_at(path, e))?;
        chart
            .configure_mesh()
            .x_desc("current [A]")
            .y_desc("peak |force| [N]")
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(|e| err_at(path, e))?;
        chart
            .draw_series(LineSeries::new(peaks.iter().map(|p| (p.0, p.1)), BLACK).point_size(4))
            .map_err(|e| err_at(path, e))?
            .label("measured")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
        chart
            .draw_series(
                LineSeries::new(peaks.iter().map(|p| (p.0, p.2)), BLUE.stroke_width(2))
                    .point_size(3),
            )
            .map_err(|e| err_at(path, e))?
            .label("predicted")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE));
        chart
            .configure_series_labels()
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .draw()
            .map_err(|e| err_at(path, e))?;
        root.present().map_err(|e| err_at(path, e))
    })
}

fn stride(n: usize, most: usize) -> usize {
    n.div_ceil(most).max(1)
}

fn force_range(parts: &[Part]) -> f64 {
    parts
        .iter()
        .flat_map(|p| {
            p.samples
                .iter()
                .map(|x| x.force.abs())
                .chain(p.pred.iter().map(|f| f.abs()))
        })
        .filter(|f| f.is_finite())
        .fold(0.0, f64::max)
        .max(1e-9)
        * 1.1
}

/// Measured and predicted force over 2 s: from the start of the validation part if there is
/// one (data the fit never saw), else of the record.
fn window(path: &Path, parts: &[Part]) -> Result<()> {
    let Some(p) = parts.last() else {
        return Ok(());
    };
    let t0 = p.samples.first().map_or(0.0, |x| x.t);
    let idx: Vec<usize> = (0..p.samples.len())
        .take_while(|&k| p.samples[k].t <= t0 + 2.0)
        .collect();
    let t1 = idx
        .last()
        .map_or(t0 + 1.0, |&k| p.samples[k].t)
        .max(t0 + 1e-6);
    let fm = force_range(parts);
    super::plots::png(path, (1100, 500), |root| {
        root.fill(&WHITE).map_err(|e| err_at(path, e))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!("Measured and predicted force, {} data", p.name),
                ("sans-serif", 20),
            )
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(t0..t1, -fm..fm)
            .map_err(|e| err_at(path, e))?;
        chart
            .configure_mesh()
            .x_desc("time [s]")
            .y_desc("force [N]")
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(|e| err_at(path, e))?;
        chart
            .draw_series(LineSeries::new(
                idx.iter().map(|&k| (p.samples[k].t, p.samples[k].force)),
                BLACK.stroke_width(2),
            ))
            .map_err(|e| err_at(path, e))?
            .label("measured")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(2)));
        chart
            .draw_series(LineSeries::new(
                idx.iter().map(|&k| (p.samples[k].t, p.pred[k])),
                RED.stroke_width(1),
            ))
            .map_err(|e| err_at(path, e))?
            .label("predicted")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED.stroke_width(2)));
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .border_style(BLACK)
            .background_style(WHITE.mix(0.85))
            .label_font(("sans-serif", 14))
            .draw()
            .map_err(|e| err_at(path, e))?;
        root.present().map_err(|e| err_at(path, e))
    })
}

fn cloud(path: &Path, title: &str, xname: &str, pick: usize, parts: &[Part]) -> Result<()> {
    let xs = |x: &Sample| if pick == 0 { x.v } else { x.x };
    let xm = parts
        .iter()
        .flat_map(|p| p.samples.iter().map(|x| xs(x).abs()))
        .fold(0.0, f64::max)
        .max(1e-9)
        * 1.05;
    let fm = force_range(parts);
    super::plots::png(path, (1000, 700), |root| {
        root.fill(&WHITE).map_err(|e| err_at(path, e))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!("{title}: measured (grey) and predicted (colour) samples"),
                ("sans-serif", 20),
            )
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(-xm..xm, -fm..fm)
            .map_err(|e| err_at(path, e))?;
        chart
            .configure_mesh()
            .x_desc(xname)
            .y_desc("force [N]")
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(|e| err_at(path, e))?;
        for (k, p) in parts.iter().enumerate() {
            let st = stride(p.samples.len(), 5000);
            chart
                .draw_series(
                    p.samples
                        .iter()
                        .step_by(st)
                        .map(|x| Circle::new((xs(x), x.force), 1, BLACK.mix(0.25).filled())),
                )
                .map_err(|e| err_at(path, e))?;
            let col = Palette99::pick(k).to_rgba();
            chart
                .draw_series(
                    p.samples
                        .iter()
                        .zip(p.pred)
                        .step_by(st)
                        .map(|(x, &f)| Circle::new((xs(x), f), 1, col.mix(0.6).filled())),
                )
                .map_err(|e| err_at(path, e))?
                .label(format!("predicted, {} data", p.name))
                .legend(move |(x, y)| Circle::new((x + 10, y), 3, col.filled()));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .border_style(BLACK)
            .background_style(WHITE.mix(0.85))
            .label_font(("sans-serif", 14))
            .draw()
            .map_err(|e| err_at(path, e))?;
        root.present().map_err(|e| err_at(path, e))
    })
}

fn residuals(path: &Path, parts: &[Part]) -> Result<()> {
    let all = || {
        parts.iter().flat_map(|p| {
            p.samples
                .iter()
                .zip(p.pred)
                .map(|(x, f)| (x.t, x.force - f))
        })
    };
    let (t0, t1) = all().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), (t, _)| {
        (a.min(t), b.max(t))
    });
    if !(t0.is_finite() && t1 > t0) {
        return Ok(());
    }
    let rm = all()
        .map(|(_, r)| r.abs())
        .filter(|r| r.is_finite())
        .fold(0.0, f64::max)
        .max(1e-9)
        * 1.1;
    super::plots::png(path, (1100, 450), |root| {
        root.fill(&WHITE).map_err(|e| err_at(path, e))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "Residual (measured − predicted force) against time",
                ("sans-serif", 20),
            )
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(t0..t1, -rm..rm)
            .map_err(|e| err_at(path, e))?;
        chart
            .configure_mesh()
            .x_desc("time [s]")
            .y_desc("residual [N]")
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(|e| err_at(path, e))?;
        for (k, p) in parts.iter().enumerate() {
            let col = Palette99::pick(k).to_rgba();
            let st = stride(p.samples.len(), 8000);
            chart
                .draw_series(
                    p.samples
                        .iter()
                        .zip(p.pred)
                        .step_by(st)
                        .map(|(x, f)| Circle::new((x.t, x.force - f), 1, col.mix(0.6).filled())),
                )
                .map_err(|e| err_at(path, e))?
                .label(format!("{} data", p.name))
                .legend(move |(x, y)| Circle::new((x + 10, y), 3, col.filled()));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .border_style(BLACK)
            .background_style(WHITE.mix(0.85))
            .label_font(("sans-serif", 14))
            .draw()
            .map_err(|e| err_at(path, e))?;
        root.present().map_err(|e| err_at(path, e))
    })
}
