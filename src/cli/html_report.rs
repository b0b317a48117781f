//! `report.html`: one self-contained page per results folder (no external file, no script):
//! the run, the tuned genes with their ranges and on-bound flags, the tuned controller against
//! every baseline on the same objective, a sensitivity table with a tornado plot, and every
//! plot of the folder inline as SVG. Written by `tune` and by `mrtune report DIR`.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{anyhow, Result};
use plotters::prelude::*;

use mrtune::ga::{GeneKind, GeneSet};
use mrtune::objective::run::GainSet;
use mrtune::objective::sensitivity::{MetricMeans, Sensitivity};
use mrtune::objective::Score;

/// The name of the page in a results folder.
pub use super::folder::REPORT;

pub(super) fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn f(x: f64, digits: usize) -> String {
    if x.is_finite() {
        super::util::num(x, digits)
    } else if x.is_nan() {
        "–".into()
    } else {
        "∞".into()
    }
}

/// The tornado plot of the sensitivity: per gene, ΔJ at −10 % and +10 % of its range (bars)
/// and at ±1 % (dots), sorted by the largest swing. SVG text.
pub fn tornado_svg(sens: &Sensitivity) -> Result<String> {
    let mut genes: Vec<String> = Vec::new();
    for r in &sens.rows {
        if !genes.contains(&r.gene) {
            genes.push(r.gene.clone());
        }
    }
    genes.sort_by(|a, b| sens.swing(b).total_cmp(&sens.swing(a)).then(a.cmp(b)));
    let j0 = sens.nominal.cost;
    let d = |g: &str, step: f64| {
        sens.rows
            .iter()
            .find(|r| r.gene == g && r.step == step)
            .map_or(0.0, |r| {
                let x = r.metrics.cost - j0;
                if x.is_finite() {
                    x
                } else {
                    f64::NAN
                }
            })
    };
    let lim = genes
        .iter()
        .flat_map(|g| [d(g, -0.1), d(g, 0.1), d(g, -0.01), d(g, 0.01)])
        .filter(|x| x.is_finite())
        .fold(0.0_f64, |m, x| m.max(x.abs()))
        .max(1e-12)
        * 1.1;
    let n = genes.len().max(1);
    let height = (110 + 46 * n) as u32;
    let mut out = String::new();
    {
        let root = SVGBackend::with_string(&mut out, (820, height)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
        let mut chart = ChartBuilder::on(&root)
            .margin(14)
            .x_label_area_size(56)
            .y_label_area_size(190)
            .build_cartesian_2d(-lim..lim, 0.0..n as f64)
            .map_err(|e| anyhow!("{e}"))?;
        let names = genes.clone();
        chart
            .configure_mesh()
            .disable_y_mesh()
            .y_labels(n * 2 + 1)
            .y_label_formatter(&|y| {
                let k = y.floor() as usize;
                if (y - y.floor() - 0.5).abs() < 1e-6 && k < names.len() {
                    names[names.len() - 1 - k].clone()
                } else {
                    String::new()
                }
            })
            .x_desc("ΔJ against the tuned genome (bars ±10 % of the range, dots ±1 %)")
            .label_style(("sans-serif", 18))
            .axis_desc_style(("sans-serif", 18))
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
        for (k, g) in genes.iter().enumerate() {
            let y = (n - 1 - k) as f64;
            for (step, col) in [
                (-0.1, RGBColor(70, 110, 200)),
                (0.1, RGBColor(220, 110, 50)),
            ] {
                let x = d(g, step);
                if x.is_finite() {
                    chart
                        .draw_series(std::iter::once(Rectangle::new(
                            [(0.0, y + 0.2), (x, y + 0.8)],
                            col.filled(),
                        )))
                        .map_err(|e| anyhow!("{e}"))?;
                }
            }
            for step in [-0.01, 0.01] {
                let x = d(g, step);
                if x.is_finite() {
                    chart
                        .draw_series(std::iter::once(Circle::new(
                            (x, y + 0.5),
                            3,
                            BLACK.filled(),
                        )))
                        .map_err(|e| anyhow!("{e}"))?;
                }
            }
        }
        root.present().map_err(|e| anyhow!("{e}"))?;
    }
    Ok(out)
}

/// Everything the page shows.
pub struct ReportInput<'a> {
    pub dir: &'a Path,
    pub best: &'a GainSet,
    pub base_cost: f64,
    pub genes: &'a GeneSet,
    pub tuned: &'a Score,
    pub baselines: &'a [(String, Score)],
    pub sensitivity: Option<&'a Sensitivity>,
    /// The dt check, the robustness table and the bound probes.
    pub car: Option<&'a super::car::CarChecks>,
}

/// The baseline rows that beat the tuned controller on J (lower is better).
pub fn beaten_by(tuned: f64, baselines: &[(String, Score)]) -> Vec<&(String, Score)> {
    baselines.iter().filter(|(_, s)| s.cost < tuned).collect()
}

/// Renders the page.
pub fn render(r: &ReportInput) -> Result<String> {
    let b = r.best;
    // the run's own folder, not a moving link such as results/latest
    let dir = std::fs::canonicalize(r.dir).unwrap_or_else(|_| r.dir.to_path_buf());
    let mut h = String::new();
    let title = format!("mrtune: {} on {}", b.controller.label(), b.objective.name);
    writeln!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n<title>{}</title>\n<style>\nbody{{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222;overflow-wrap:anywhere}}\ntable{{border-collapse:collapse;margin:1em 0;display:block;max-width:100%;overflow-x:auto}}\ncode{{overflow-wrap:anywhere}}.key{{display:inline-block;width:1em;height:1em;vertical-align:middle;margin:0 .3em 0 1em}}td,th{{border:1px solid #ccc;padding:3px 8px;text-align:right}}\nth{{background:#f0f0f0}}td:first-child,th:first-child{{text-align:left}}\ntr.tuned td{{font-weight:bold;background:#eef6ee}}.warn{{color:#a40}}\nsvg{{max-width:100%;height:auto}}figure{{margin:1em 0}}\n</style>\n</head>\n<body>",
        esc(&title)
    )?;
    writeln!(
        h,
        "<h1>{}</h1>\n<section id=\"run\">\n<h2>Run</h2>\n<ul>",
        esc(&title)
    )?;
    writeln!(
        h,
        "<li>algorithm <code>{}</code>, seed {}, {} generations, {} evaluations, stopped: {}</li>\n<li>objective J = {} ({}), untuned base J = {}</li>\n<li>mrtune {}, config hash <code>{}</code>; re-check with <code>mrtune verify {}</code></li>\n</ul>\n</section>",
        esc(b.optimizer.name()),
        b.seed,
        b.generations,
        b.evaluations,
        esc(&b.termination),
        f(b.objective.cost, 6),
        if b.objective.feasible { "feasible" } else { "INFEASIBLE" },
        f(r.base_cost, 6),
        esc(&b.mrtune_version),
        esc(&b.config_hash),
        esc(&dir.join("best.json").display().to_string())
    )?;
    gains_section(&mut h, r)?;
    baselines_section(&mut h, r)?;
    if let Some(c) = r.car {
        h.push_str(&super::car::html(c));
    }
    if let Some(sens) = r.sensitivity {
        sensitivity_section(&mut h, sens)?;
    }
    plots_section(&mut h, r.dir)?;
    h.push_str("</section>\n</body>\n</html>\n");
    Ok(h)
}

/// The tuned gains, with a flag on every gene that ended on a bound.
fn gains_section(h: &mut String, r: &ReportInput) -> Result<()> {
    h.push_str("<section id=\"gains\">\n<h2>Tuned gains</h2>\n<table>\n<tr><th>parameter</th><th>value</th><th>unit</th><th>tuned</th><th>range</th><th>on a bound</th></tr>\n");
    let mut flagged = Vec::new();
    for p in &r.best.parameters {
        let (range, flag) = gene_range(r.genes, p);
        if !flag.is_empty() {
            flagged.push(p.name.clone());
        }
        writeln!(
            h,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td class=\"warn\">{}</td></tr>",
            esc(&p.name),
            f(p.value, 6),
            esc(&p.unit),
            if p.tuned { "yes" } else { "frozen" },
            esc(&range),
            flag
        )?;
    }
    h.push_str("</table>\n");
    if !flagged.is_empty() {
        writeln!(
            h,
            "<p class=\"warn\">{} tuned gene(s) sit on a bound of the search range ({}): the best controller may lie outside it. Widen the range under <code>[genome]</code> where the bound is only an assumption.</p>",
            flagged.len(),
            esc(&flagged.join(", "))
        )?;
    }
    h.push_str("</section>\n");
    Ok(())
}

/// Every baseline against the tuned controller, best J first, and which of them beat it.
fn baselines_section(h: &mut String, r: &ReportInput) -> Result<()> {
    h.push_str("<section id=\"baselines\">\n<h2>Against every baseline on the same objective</h2>\n<p>Lower J is better. Reductions are against the passive mount, averaged over the scenarios.</p>\n<table>\n<tr><th>controller</th><th>J</th><th>RMS z̈ ↓%</th><th>RMS θ̈ ↓%</th><th>RMS φ̈ ↓%</th><th>RMS F_T ↓%</th><th>mean I [A]</th></tr>\n");
    let mut rows: Vec<(String, &Score, bool)> = r
        .baselines
        .iter()
        .map(|(n, s)| (n.clone(), s, false))
        .collect();
    rows.push((
        format!("tuned {}", r.best.controller.label()),
        r.tuned,
        true,
    ));
    rows.sort_by(|a, b| a.1.cost.total_cmp(&b.1.cost));
    for (name, s, tuned) in &rows {
        let m = MetricMeans::of(s);
        let (ft, i) = (m.transmitted_force_rms_reduction_pct, m.mean_current_a);
        let m = m.rms_reduction_pct;
        writeln!(
            h,
            "<tr{}><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            if *tuned { " class=\"tuned\"" } else { "" },
            esc(name),
            f(s.cost, 4),
            f(m[0], 1),
            f(m[1], 1),
            f(m[2], 1),
            f(ft, 1),
            f(i, 3)
        )?;
    }
    h.push_str("</table>\n");
    let beaten = beaten_by(r.tuned.cost, r.baselines);
    if beaten.is_empty() {
        h.push_str("<p>The tuned controller beats every baseline on this objective.</p>\n");
    } else {
        writeln!(
            h,
            "<p class=\"warn\">{} baseline(s) beat the tuned controller on this objective: {}.</p>",
            beaten.len(),
            esc(&beaten
                .iter()
                .map(|(n, s)| format!("{n} (J {})", f(s.cost, 4)))
                .collect::<Vec<_>>()
                .join(", "))
        )?;
    }
    h.push_str("</section>\n");
    Ok(())
}

/// The tornado plot and the table of one-gene moves.
fn sensitivity_section(h: &mut String, s: &Sensitivity) -> Result<()> {
    h.push_str("<section id=\"sensitivity\">\n<h2>Sensitivity</h2>\n<p>Each tuned gene moved by ±1 % and ±10 % of its range (clamped to the bounds), the others held: the change in J and in the scenario-mean metrics (percentage points).</p>\n<figure>\n");
    h.push_str(&tornado_svg(s)?);
    h.push_str("\n<figcaption>The change in J when one tuned gene moves, the others held:<span class=\"key\" style=\"background:#466ec8\"></span>−10 % of its range<span class=\"key\" style=\"background:#dc6e32\"></span>+10 %<span class=\"key\" style=\"background:#000;border-radius:50%;width:.6em;height:.6em\"></span>±1 %. Right of 0 is worse.</figcaption>\n</figure>\n<table>\n<tr><th>gene</th><th>step</th><th>value</th><th>ΔJ</th><th>Δ RMS z̈ ↓%</th><th>Δ RMS θ̈ ↓%</th><th>Δ RMS φ̈ ↓%</th><th>Δ RMS F_T ↓%</th><th>Δ mean I [A]</th></tr>\n");
    let n = &s.nominal;
    for row in &s.rows {
        let m = &row.metrics;
        writeln!(
                h,
                "<tr><td>{}</td><td>{:+.0} %</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                esc(&row.gene),
                100.0 * row.step,
                if row.moved { f(row.value, 6) } else { "on the bound".into() },
                f(m.cost - n.cost, 6),
                f(m.rms_reduction_pct[0] - n.rms_reduction_pct[0], 2),
                f(m.rms_reduction_pct[1] - n.rms_reduction_pct[1], 2),
                f(m.rms_reduction_pct[2] - n.rms_reduction_pct[2], 2),
                f(m.transmitted_force_rms_reduction_pct - n.transmitted_force_rms_reduction_pct, 2),
                f(m.mean_current_a - n.mean_current_a, 4)
            )?;
    }
    h.push_str("</table>\n</section>\n");
    Ok(())
}

/// Every SVG plot of the folder, inlined, in order, with its caption.
fn plots_section(h: &mut String, dir: &Path) -> Result<()> {
    let mut svgs: Vec<(String, String)> = Vec::new();
    if let Ok(rd) = std::fs::read_dir(dir) {
        let mut names: Vec<String> = rd
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.ends_with(".svg"))
            .collect();
        names.sort_by(|a, b| {
            (plot_rank(a), first_number(a))
                .partial_cmp(&(plot_rank(b), first_number(b)))
                .unwrap_or(std::cmp::Ordering::Equal)
                .then_with(|| a.cmp(b))
        });
        for n in names {
            if let Ok(t) = std::fs::read_to_string(dir.join(&n)) {
                svgs.push((n, strip_xml_header(&t)));
            }
        }
    }
    h.push_str("<section id=\"plots\">\n<h2>Plots</h2>\n");
    if svgs.is_empty() {
        h.push_str("<p>No SVG plots in this folder (<code>[output] plots = false</code>, or <code>formats</code> without \"svg\").</p>\n");
    }
    for (n, t) in &svgs {
        writeln!(
            h,
            "<figure id=\"{}\">\n{}\n<figcaption>{} (<code>{}</code>)</figcaption>\n</figure>",
            esc(n),
            t,
            esc(&caption(n)),
            esc(n)
        )?;
    }
    Ok(())
}

/// What a figure of the results folder shows, from its file name.
pub fn caption(name: &str) -> String {
    let stem = name.rsplit_once('.').map_or(name, |(s, _)| s);
    if stem.starts_with("convergence") {
        "Convergence: the best J so far and the generation's mean, against generation".into()
    } else if stem.starts_with("reductions") {
        "RMS and peak acceleration reductions against the passive mount, per scenario and degree of freedom".into()
    } else if stem.starts_with("sweep") {
        "Frequency sweep: RMS acceleration and transmitted force relative to the passive mount, for the tuned controller and the constant currents".into()
    } else if let Some(label) = stem.strip_prefix("time_") {
        // "5Hz" → "5 Hz", "nominal_10Hz" → "nominal 10 Hz"
        let mut label = label.replace('_', " ");
        if let Some(i) = label.rfind("Hz") {
            if label[..i].ends_with(|c: char| c.is_ascii_digit()) {
                label.insert(i, ' ');
            }
        }
        format!(
            "Time history at {}: bounce, pitch and roll acceleration, mean coil current and transmitted force over the last 0.4 s of the metric window, passive mount against the tuned controller",
            label.trim()
        )
    } else {
        stem.replace('_', " ")
    }
}

/// The first number in a file name (the scenario's frequency of `time_10_Hz.svg`), so that
/// 5 Hz comes before 10 Hz.
fn first_number(name: &str) -> f64 {
    let start = name.find(|c: char| c.is_ascii_digit());
    start
        .map(|i| {
            let t: String = name[i..]
                .chars()
                .take_while(|c| c.is_ascii_digit() || *c == '.')
                .collect();
            t.trim_end_matches('.').parse().unwrap_or(f64::INFINITY)
        })
        .unwrap_or(f64::INFINITY)
}

fn plot_rank(name: &str) -> u8 {
    if name.starts_with("convergence") {
        0
    } else if name.starts_with("reductions") {
        1
    } else if name.starts_with("sweep") {
        2
    } else {
        3
    }
}

fn strip_xml_header(svg: &str) -> String {
    match svg.find("<svg") {
        Some(i) => svg[i..].to_string(),
        None => svg.to_string(),
    }
}

/// A tuned parameter's search range as text and its on-bound flag ("–" and "" for a frozen
/// one); shared by `summary.md` and the page.
pub fn gene_range(genes: &GeneSet, p: &mrtune::objective::run::Param) -> (String, &'static str) {
    let g = genes.genes.iter().find(|g| g.name == p.name);
    match g.map(|g| (g, g.kind)) {
        Some((g, GeneKind::Real { lo, hi, .. })) if p.tuned => {
            (format!("[{lo}, {hi}]"), bound_flag(g.to_unit(p.value)))
        }
        Some((g, GeneKind::Integer { lo, hi })) if p.tuned => {
            (format!("[{lo}, {hi}]"), bound_flag(g.to_unit(p.value)))
        }
        _ => ("–".into(), ""),
    }
}

/// "lower"/"upper" when a gene's unit coordinate is within 0.1 % of its range of a bound.
pub fn bound_flag(u: f64) -> &'static str {
    if u <= 1e-3 {
        "lower"
    } else if u >= 1.0 - 1e-3 {
        "upper"
    } else {
        ""
    }
}
