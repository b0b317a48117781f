//! PNG plots with a bundled font (DejaVu Sans), so they render on machines without system fonts.

use std::path::Path;
use std::sync::Once;

use anyhow::{anyhow, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use rayon::prelude::*;

use mrtune::control::ForcePi;
use mrtune::ga::GenerationStats;
use mrtune::objective::run::GainSet;
use mrtune::objective::TuningProblem;
use mrtune::sim::MemoryTrace;

static FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

/// Registers the bundled font as `sans-serif` (once per process).
pub fn ensure_font() {
    REGISTER.call_once(|| {
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

fn err<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow!("{e}")
}

/// Draws into an RGB buffer of `size` with `draw`, then writes it to `path` as a PNG (with the
/// `png` crate: plotters' own encoder needs the whole `image` crate).
pub fn png(
    path: &Path,
    size: (u32, u32),
    draw: impl for<'b> FnOnce(DrawingArea<BitMapBackend<'b>, Shift>) -> Result<()>,
) -> Result<()> {
    ensure_font();
    let mut buf = vec![255u8; size.0 as usize * size.1 as usize * 3];
    draw(BitMapBackend::with_buffer(&mut buf, size).into_drawing_area())?;
    let file = std::fs::File::create(path)
        .map_err(|e| anyhow!("cannot create {}: {e}", path.display()))?;
    let mut enc = ::png::Encoder::new(std::io::BufWriter::new(file), size.0, size.1);
    enc.set_color(::png::ColorType::Rgb);
    enc.set_depth(::png::BitDepth::Eight);
    // plots are mostly flat colour: per-row adaptive filters keep them small
    enc.set_compression(::png::Compression::Default);
    enc.set_adaptive_filter(::png::AdaptiveFilterType::Adaptive);
    let mut w = enc
        .write_header()
        .map_err(|e| anyhow!("cannot write {}: {e}", path.display()))?;
    w.write_image_data(&buf)
        .and_then(|_| w.finish())
        .map_err(|e| anyhow!("cannot write {}: {e}", path.display()))
}

/// Draws with `$draw(root, args…)` into `$path`: SVG when it ends in `.svg`, else PNG.
macro_rules! to_file {
    ($path:expr, $size:expr, $draw:ident ( $($arg:expr),* )) => {{
        ensure_font();
        let path: &Path = $path;
        if path.extension().is_some_and(|e| e == "svg") {
            $draw(SVGBackend::new(path, $size).into_drawing_area(), $($arg),*)
        } else {
            png(path, $size, |root| $draw(root, $($arg),*))
        }
    }};
}

/// Best cost and generation mean against generation.
pub fn convergence(path: &Path, history: &[GenerationStats]) -> Result<()> {
    to_file!(path, (900, 500), convergence_on(history))
}

fn convergence_on<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    history: &[GenerationStats],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(err)?;
    let pts: Vec<(f64, f64, f64)> = history
        .iter()
        .map(|h| (h.evaluations as f64, h.best_cost, h.mean))
        .filter(|(_, b, _)| b.is_finite())
        .collect();
    if pts.is_empty() {
        return Ok(());
    }
    let xmax = pts.last().map_or(1.0, |p| p.0).max(1.0);
    let best_final = pts.last().map_or(0.0, |p| p.1);
    // a relative axis: the gap to the final best on a log scale, so that the last digits of
    // convergence stay visible next to the first generations' large costs
    let gaps: Vec<f64> = pts
        .iter()
        .flat_map(|p| [p.1 - best_final, p.2 - best_final])
        .filter(|g| g.is_finite() && *g > 0.0)
        .collect();
    let min_gap = gaps.iter().copied().fold(f64::INFINITY, f64::min);
    let floor = if min_gap.is_finite() {
        (min_gap / 10.0).max(1e-12 * best_final.abs().max(1.0))
    } else {
        1e-12 * best_final.abs().max(1.0)
    };
    // the mean of early generations (penalised candidates) would squeeze the rest: clip the
    // axis at the 90th percentile of the gaps
    let mut sorted = gaps.clone();
    sorted.sort_by(|a, b| a.total_cmp(b));
    let top = sorted
        .get(((sorted.len() as f64) * 0.9) as usize)
        .copied()
        .unwrap_or(floor * 10.0)
        .max(pts[0].1 - best_final)
        .max(floor * 10.0);
    let g = |x: f64| (x - best_final).clamp(floor, top);
    let pts: Vec<(f64, f64, f64)> = pts.iter().map(|p| (p.0, g(p.1), g(p.2))).collect();
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("Convergence (final best J = {best_final:.6})"),
            ("sans-serif", 22),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(80)
        .build_cartesian_2d(0.0..xmax, (floor * 0.7..top * 1.4).log_scale())
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("evaluations")
        .y_desc("J − final best J (log)")
        .x_label_formatter(&|x| format!("{x:.0}"))
        .y_label_formatter(&|y| format!("{y:.0e}"))
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(err)?;
    draw_convergence_series(&mut chart, &pts, top)?;
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .border_style(BLACK)
        .background_style(WHITE.mix(0.8))
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(err)?;
    root.present().map_err(err)
}

/// The best-so-far line and the generation means (clipped at `top`) of a convergence chart.
fn draw_convergence_series<DB: DrawingBackend, Y>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<plotters::coord::types::RangedCoordf64, Y>>,
    pts: &[(f64, f64, f64)],
    top: f64,
) -> Result<()>
where
    DB::ErrorType: 'static,
    Y: Ranged<ValueType = f64>,
{
    chart
        .draw_series(LineSeries::new(
            pts.iter().map(|p| (p.0, p.1)),
            BLUE.stroke_width(2),
        ))
        .map_err(err)?
        .label("best so far (at the floor: the final best)")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE.stroke_width(2)));
    chart
        .draw_series(LineSeries::new(
            pts.iter()
                .filter(|p| p.2.is_finite())
                .map(|p| (p.0, p.2.min(top))),
            RED.mix(0.6),
        ))
        .map_err(err)?
        .label("generation mean (feasible; clipped at the top)")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED));
    Ok(())
}

/// One panel of a time plot: a quantity of the passive mount (when it has one) and of the
/// tuned controller.
pub struct Panel {
    pub name: &'static str,
    pub passive: Option<Vec<f64>>,
    pub tuned: Vec<f64>,
}

/// Tick text without a "-0.0".
fn tick(y: f64) -> String {
    let s = format!("{y:.2}");
    let s = s.trim_end_matches('0').trim_end_matches('.').to_string();
    if s == "-0" || s.is_empty() {
        "0".into()
    } else {
        s
    }
}

/// Passive against tuned over the last 0.4 s of the window, one panel per quantity (the three
/// accelerations, the mean coil current and the total transmitted force), with the legend in
/// the title bar (the signals fill every panel, so a legend inside one would hide data).
pub fn time_history(path: &Path, title: &str, t: &[f64], panels: &[Panel]) -> Result<()> {
    let h = 60 + 210 * panels.len() as u32;
    to_file!(path, (1000, h), time_history_on(title, t, panels))
}

fn time_history_on<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    title: &str,
    t: &[f64],
    panels: &[Panel],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let passive_style = RGBColor(120, 120, 120).stroke_width(1);
    let tuned_style = BLUE.stroke_width(2);
    root.fill(&WHITE).map_err(err)?;
    let (top, rest) = root.split_vertically(40);
    top.draw(&Text::new(title.to_string(), (12, 10), ("sans-serif", 22)))
        .map_err(err)?;
    for (k, (name, style)) in [("passive", passive_style), ("tuned", tuned_style)]
        .into_iter()
        .enumerate()
    {
        let x = 700 + 140 * k as i32;
        top.draw(&PathElement::new(vec![(x, 22), (x + 30, 22)], style))
            .map_err(err)?;
        top.draw(&Text::new(name, (x + 38, 13), ("sans-serif", 16)))
            .map_err(err)?;
    }
    let areas = rest.split_evenly((panels.len().max(1), 1));
    let (t0, t1) = (
        t.first().copied().unwrap_or(0.0),
        t.last().copied().unwrap_or(1.0),
    );
    // about two points per pixel column: finer adds nothing but jagged joins
    let stride = (t.len() / 1800).max(1);
    for (k, (panel, area)) in panels.iter().zip(areas.iter()).enumerate() {
        let all = panel.tuned.iter().chain(panel.passive.iter().flatten());
        let (lo, hi) = all.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
            (a.min(x), b.max(x))
        });
        let (lo, hi) = if lo.is_finite() && hi > lo {
            let pad = 0.08 * (hi - lo);
            (lo - pad, hi + pad)
        } else {
            (lo.min(0.0) - 1.0, hi.max(0.0) + 1.0)
        };
        let last = k + 1 == panels.len();
        let mut chart = ChartBuilder::on(area)
            .margin(8)
            .x_label_area_size(if last { 42 } else { 22 })
            .y_label_area_size(64)
            .build_cartesian_2d(t0..t1, lo..hi)
            .map_err(err)?;
        let mut mesh = chart.configure_mesh();
        mesh.y_desc(panel.name)
            .y_label_formatter(&|y| tick(*y))
            .x_label_formatter(&|x| format!("{x:.2}"))
            .label_style(("sans-serif", 14));
        if last {
            mesh.x_desc("time [s]");
        }
        mesh.draw().map_err(err)?;
        for (series, style) in [
            (panel.passive.as_ref(), passive_style),
            (Some(&panel.tuned), tuned_style),
        ] {
            let Some(series) = series else { continue };
            chart
                .draw_series(LineSeries::new(
                    t.iter().zip(series).step_by(stride).map(|(x, a)| (*x, *a)),
                    style,
                ))
                .map_err(err)?;
        }
    }
    root.present().map_err(err)
}

/// Scenarios per row of the reductions plot (12 bar pairs stay legible with their values).
const SCENARIOS_PER_ROW: usize = 4;

/// Grouped bars of RMS and peak reductions per scenario and DOF, in rows of four scenarios
/// (the robust objective's 14 scenarios make four rows instead of one illegible one).
pub fn reductions(path: &Path, best: &GainSet) -> Result<()> {
    let rows = best.scenarios.len().div_ceil(SCENARIOS_PER_ROW).max(1) as u32;
    to_file!(path, (1000, 40 + 480 * rows), reductions_on(best))
}

fn reductions_on<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, best: &GainSet) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(err)?;
    let (top, rest) = root.split_vertically(40);
    top.draw(&Text::new(
        "Reduction against the passive mount (%)",
        (12, 8),
        ("sans-serif", 22),
    ))
    .map_err(err)?;
    let chunks: Vec<_> = best.scenarios.chunks(SCENARIOS_PER_ROW).collect();
    let areas = rest.split_evenly((chunks.len().max(1), 1));
    for (chunk, area) in chunks.iter().zip(areas.iter()) {
        reductions_row(area, chunk)?;
    }
    root.present().map_err(err)
}

fn reductions_row<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    scenarios: &[mrtune::sim::report::ScenarioReport],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let mut bars: Vec<(String, f64, f64)> = Vec::new();
    for s in scenarios {
        let r = s.rms_reduction_pct.to_array();
        let p = s.peak_reduction_pct.to_array();
        for (d, n) in ["z", "θ", "φ"].iter().enumerate() {
            bars.push((n.to_string(), r[d], p[d]));
        }
    }
    let lo = bars
        .iter()
        .flat_map(|b| [b.1, b.2])
        .filter(|v| v.is_finite())
        .fold(0.0_f64, f64::min);
    let n = bars.len().max(1);
    let mut chart = ChartBuilder::on(root)
        .margin(12)
        .x_label_area_size(50)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..n as f64, (lo.min(0.0) - 13.0)..115.0)
        .map_err(err)?;
    let y0 = lo.min(0.0) - 1.5;
    let y1 = lo.min(0.0) - 7.0;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(0)
        .y_desc("%")
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(err)?;
    // one label centred under each pair of bars (tick positions of a float axis would not
    // line up), and each bar's value at its end
    let centred = |size: u32, v: VPos| {
        ("sans-serif", size)
            .into_font()
            .into_text_style(root)
            .pos(Pos::new(HPos::Center, v))
    };
    chart
        .draw_series(
            bars.iter()
                .enumerate()
                .map(|(i, b)| Text::new(b.0.clone(), (i as f64 + 0.5, y0), centred(13, VPos::Top))),
        )
        .map_err(err)?;
    // the scenario's name under its three DOFs
    chart
        .draw_series(scenarios.iter().enumerate().map(|(k, sc)| {
            Text::new(
                sc.label.clone(),
                (3.0 * k as f64 + 1.5, y1),
                centred(14, VPos::Top),
            )
        }))
        .map_err(err)?;
    let value = |x: f64, v: f64| {
        let (y, anchor) = if v >= 0.0 {
            (v + 0.8, VPos::Bottom)
        } else {
            (v - 0.8, VPos::Top)
        };
        Text::new(format!("{v:.1}"), (x, y), centred(12, anchor))
    };
    chart
        .draw_series(bars.iter().enumerate().flat_map(|(i, b)| {
            let x = i as f64;
            [(x + 0.29, b.1), (x + 0.71, b.2)]
                .into_iter()
                .filter(|(_, v)| v.is_finite())
                .map(move |(x, v)| value(x, v))
        }))
        .map_err(err)?;
    chart
        .draw_series(
            bars.iter()
                .enumerate()
                .filter(|(_, b)| b.1.is_finite())
                .map(|(i, b)| {
                    let x = i as f64;
                    Rectangle::new([(x + 0.1, 0.0), (x + 0.48, b.1)], BLUE.filled())
                }),
        )
        .map_err(err)?
        .label("RMS")
        .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 15, y + 5)], BLUE.filled()));
    chart
        .draw_series(
            bars.iter()
                .enumerate()
                .filter(|(_, b)| b.2.is_finite())
                .map(|(i, b)| {
                    let x = i as f64;
                    Rectangle::new([(x + 0.52, 0.0), (x + 0.9, b.2)], RED.mix(0.7).filled())
                }),
        )
        .map_err(err)?
        .label("peak")
        .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 15, y + 5)], RED.filled()));
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .border_style(BLACK)
        .background_style(WHITE.mix(0.8))
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(err)?;
    Ok(())
}

/// All plots of a finished tuning run.
pub fn run_plots(
    dir: &Path,
    problem: &TuningProblem,
    best: &GainSet,
    genome: &[f64],
    history: &[GenerationStats],
    formats: &[&str],
) -> Result<()> {
    for ext in formats {
        convergence(&dir.join(format!("convergence.{ext}")), history)?;
        reductions(&dir.join(format!("reductions.{ext}")), best)?;
    }
    let (c, ft) = problem.codec.decode(genome);
    problem
        .evaluator
        .prepared
        .par_iter()
        .map(|p| -> Result<()> {
            let win = p.sim.sim.window_s;
            let from = (win[1] - 0.4).max(win[0]);
            let idx = |tr: &MemoryTrace| -> Vec<usize> {
                (0..tr.t.len())
                    .filter(|&k| tr.t[k] > from && tr.t[k] <= win[1])
                    .collect()
            };
            let pas = p.sim.passive();
            let mut tp = MemoryTrace::default();
            let _ = pas.run_traced(&p.scenario, &mut pas.workspace(), &mut tp);
            let mut sim = p.sim.clone();
            sim.outer = c.outer(sim.i_max);
            sim.force_pi = ForcePi {
                kp: ft.kp_a_per_n,
                ki: ft.ki_a_per_n_s,
                i_max: sim.i_max,
            };
            let mut tt = MemoryTrace::default();
            let _ = sim.run_traced(&p.scenario, &mut sim.workspace(), &mut tt);
            let (kp, kt) = (idx(&tp), idx(&tt));
            let n = kp.len().min(kt.len());
            let (kp, kt) = (&kp[..n], &kt[..n]);
            let t: Vec<f64> = kp.iter().map(|&k| tp.t[k]).collect();
            let acc = |tr: &MemoryTrace, ks: &[usize], d: usize| -> Vec<f64> {
                ks.iter().map(|&k| tr.acc[k][d]).collect()
            };
            let mean_i = |tr: &MemoryTrace, ks: &[usize]| -> Vec<f64> {
                ks.iter()
                    .map(|&k| {
                        let i = &tr.i[k];
                        i.iter().sum::<f64>() / i.len().max(1) as f64
                    })
                    .collect()
            };
            let ft = |tr: &MemoryTrace, ks: &[usize]| -> Vec<f64> {
                ks.iter().map(|&k| tr.ft_total[k]).collect()
            };
            let panels = [
                Panel {
                    name: "bounce acceleration [m/s²]",
                    passive: Some(acc(&tp, kp, 0)),
                    tuned: acc(&tt, kt, 0),
                },
                Panel {
                    name: "pitch acceleration [rad/s²]",
                    passive: Some(acc(&tp, kp, 1)),
                    tuned: acc(&tt, kt, 1),
                },
                Panel {
                    name: "roll acceleration [rad/s²]",
                    passive: Some(acc(&tp, kp, 2)),
                    tuned: acc(&tt, kt, 2),
                },
                Panel {
                    name: "mean coil current [A]",
                    passive: None,
                    tuned: mean_i(&tt, kt),
                },
                Panel {
                    name: "transmitted force F_T [N]",
                    passive: Some(ft(&tp, kp)),
                    tuned: ft(&tt, kt),
                },
            ];
            let name = p.label.replace(['@', ' ', '/'], "_");
            for ext in formats {
                time_history(
                    &dir.join(format!("time_{name}.{ext}")),
                    &format!("{}: passive vs tuned {}", p.label, c.name()),
                    &t,
                    &panels,
                )?;
            }
            Ok(())
        })
        .collect::<Result<Vec<()>>>()?;
    Ok(())
}

/// Bounce acceleration, mean coil current and total transmitted force against time: the
/// baselines (the passive mount, and the dampers at 0 A and at full current, the curves a
/// band claim is made against) under a controller (blue), over the whole run, decimated to
/// about two points per pixel. The picture of what a controller does through a run-up.
pub fn signals(
    path: &Path,
    title: &str,
    baselines: &[(&str, RGBColor, &MemoryTrace)],
    ctrl: &MemoryTrace,
) -> Result<()> {
    let width = 1100u32;
    png(path, (width, 990), |root| {
        root.fill(&WHITE).map_err(err)?;
        let (top, rest) = root.split_vertically(80);
        top.draw(&Text::new(title.to_string(), (12, 10), ("sans-serif", 22)))
            .map_err(err)?;
        let mut legend: Vec<(&str, RGBColor)> =
            baselines.iter().map(|(n, c, _)| (*n, *c)).collect();
        legend.push(("controller", BLUE));
        for (k, (name, col)) in legend.into_iter().enumerate() {
            let x = 14 + 220 * k as i32;
            top.draw(&PathElement::new(
                vec![(x, 56), (x + 30, 56)],
                col.stroke_width(2),
            ))
            .map_err(err)?;
            top.draw(&Text::new(name, (x + 36, 48), ("sans-serif", 16)))
                .map_err(err)?;
        }
        let panels = rest.split_evenly((3, 1));
        let step = (ctrl.t.len() / (2 * width as usize)).max(1);
        let t_end = ctrl.t.last().copied().unwrap_or(1.0).max(1e-9);
        let mean_i = |tr: &MemoryTrace, k: usize| -> f64 {
            let i = &tr.i[k];
            if i.is_empty() {
                0.0
            } else {
                i.iter().sum::<f64>() / i.len() as f64
            }
        };
        type Pick = fn(&MemoryTrace, usize) -> f64;
        let rows: [(&str, Pick, bool); 3] = [
            ("bounce acceleration [m/s²]", |tr, k| tr.acc[k][0], false),
            ("mean coil current [A]", |_, _| 0.0, true),
            ("transmitted force F_T [N]", |tr, k| tr.ft_total[k], false),
        ];
        for (p, (label, pick, current)) in panels.iter().zip(rows) {
            let series = |tr: &MemoryTrace| -> Vec<(f64, f64)> {
                (0..tr.t.len())
                    .step_by(step)
                    .map(|k| (tr.t[k], if current { mean_i(tr, k) } else { pick(tr, k) }))
                    .collect()
            };
            let c = series(ctrl);
            // the passive mount has no coil: the current panel shows the constant currents only
            let bs: Vec<(RGBColor, Vec<(f64, f64)>)> = baselines
                .iter()
                .filter(|(_, _, tr)| !current || tr.i.first().is_some_and(|i| !i.is_empty()))
                .map(|(_, col, tr)| (*col, series(tr)))
                .collect();
            let ymax = c
                .iter()
                .chain(bs.iter().flat_map(|(_, s)| s))
                .map(|(_, y)| y.abs())
                .filter(|y| y.is_finite())
                .fold(0.0_f64, f64::max)
                .max(1e-9)
                * 1.05;
            let ymin = if current { 0.0 } else { -ymax };
            let mut chart = ChartBuilder::on(p)
                .margin(10)
                .x_label_area_size(35)
                .y_label_area_size(70)
                .build_cartesian_2d(0.0..t_end, ymin..ymax)
                .map_err(err)?;
            chart
                .configure_mesh()
                .x_desc("time [s]")
                .y_desc(label)
                .y_label_formatter(&|y| {
                    let v = if y.abs() < 1e-12 { 0.0 } else { *y };
                    format!("{v:.2}")
                })
                .label_style(("sans-serif", 14))
                .draw()
                .map_err(err)?;
            for (col, b) in bs {
                chart
                    .draw_series(LineSeries::new(b, col.stroke_width(1)))
                    .map_err(err)?;
            }
            chart
                .draw_series(LineSeries::new(c, BLUE.stroke_width(1)))
                .map_err(err)?;
        }
        root.present().map_err(err)
    })
}

/// Labelled and light ticks of a log axis over \[lo, hi\]: 1, 2 and 5 in every decade (also 3
/// over a short range) labelled, every integer multiple as a light line.
pub fn log_ticks(lo: f64, hi: f64) -> (Vec<f64>, Vec<f64>) {
    let (mut major, mut minor) = (Vec::new(), Vec::new());
    if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && hi > lo) {
        return (major, minor);
    }
    let short = hi / lo < 100.0;
    let (d0, d1) = (
        libm::log10(lo).floor() as i32,
        libm::log10(hi).ceil() as i32,
    );
    for d in d0..=d1 {
        let p = 10f64.powi(d);
        for m in 1..=9 {
            let x = m as f64 * p;
            if x < lo * (1.0 - 1e-9) || x > hi * (1.0 + 1e-9) {
                continue;
            }
            if m == 1 || m == 2 || m == 5 || (short && m == 3) {
                major.push(x);
            } else {
                minor.push(x);
            }
        }
    }
    (major, minor)
}

/// A log axis' tick text: no trailing zeros, three significant digits at most.
pub fn log_tick_text(x: f64) -> String {
    if x >= 100.0 {
        format!("{x:.0}")
    } else {
        let digits = (2 - libm::log10(x).floor() as i32).clamp(0, 6) as usize;
        let s = format!("{x:.digits$}");
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_ticks_label_every_decade_below_ten() {
        let (major, minor) = log_ticks(2.0, 40.0);
        let text: Vec<String> = major.iter().map(|x| log_tick_text(*x)).collect();
        assert_eq!(text, ["2", "3", "5", "10", "20", "30"]);
        assert!(minor.contains(&4.0) && minor.contains(&7.0));
        let (major, _) = log_ticks(0.04, 1.3);
        let text: Vec<String> = major.iter().map(|x| log_tick_text(*x)).collect();
        assert_eq!(text, ["0.05", "0.1", "0.2", "0.3", "0.5", "1"]);
    }
}

#[cfg(test)]
mod glyph_tests {
    use super::*;

    /// The bottom pixel row of the dark pixels in columns `x0..x1` of a w-wide RGB buffer.
    fn bottom(buf: &[u8], w: usize, x0: usize, x1: usize) -> Option<usize> {
        (0..buf.len() / (3 * w))
            .filter(|&y| (x0..x1).any(|x| buf[(y * w + x) * 3] < 128))
            .max()
    }

    /// plotters' ab_glyph text places each glyph at `size / 2 + top` truncated toward zero, so
    /// at an odd size a small glyph (a decimal point) lands a pixel above the baseline, which
    /// at 13 px reads as a middle dot. At the even sizes the plots use, the point sits on the
    /// baseline.
    #[test]
    fn decimal_points_sit_on_the_baseline_at_the_sizes_the_plots_use() {
        ensure_font();
        let (w, h) = (120usize, 60usize);
        for size in [12, 14, 16, 18, 20, 22] {
            let mut buf = vec![255u8; w * h * 3];
            let adv = {
                let root =
                    BitMapBackend::with_buffer(&mut buf, (w as u32, h as u32)).into_drawing_area();
                root.draw(&Text::new("0", (10, 10), ("sans-serif", size)))
                    .unwrap();
                root.present().unwrap();
                root.estimate_text_size("0", &("sans-serif", size).into_text_style(&root))
                    .unwrap()
                    .0 as usize
            };
            let digit = bottom(&buf, w, 10, 10 + adv).unwrap();
            let mut buf = vec![255u8; w * h * 3];
            {
                let root =
                    BitMapBackend::with_buffer(&mut buf, (w as u32, h as u32)).into_drawing_area();
                root.draw(&Text::new(".", (10, 10), ("sans-serif", size)))
                    .unwrap();
                root.present().unwrap();
            }
            let dot = bottom(&buf, w, 0, w).unwrap();
            assert_eq!(dot, digit, "at {size} px the point's bottom row");
        }
    }

    /// Every text size in the plotting code is even (see above).
    #[test]
    fn every_plot_font_size_is_even() {
        for (file, text) in [
            ("plots.rs", include_str!("plots.rs")),
            ("sweep.rs", include_str!("sweep.rs")),
            ("pareto.rs", include_str!("pareto.rs")),
            ("fit_plots.rs", include_str!("fit_plots.rs")),
            ("html_report.rs", include_str!("html_report.rs")),
        ] {
            for part in text.split("(\"sans-serif\", ").skip(1) {
                let n: String = part.chars().take_while(char::is_ascii_digit).collect();
                if let Ok(n) = n.parse::<u32>() {
                    assert!(n % 2 == 0, "{file}: font size {n} is odd");
                }
            }
        }
    }
}
