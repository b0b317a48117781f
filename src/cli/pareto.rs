//! The results of a multi-objective run: `pareto.json`, `pareto.csv`, the Pareto plot and the
//! front's section of `summary.md`, with the baselines placed in the same objective space.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{anyhow, Context, Result};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;

use mrtune::config::{ControllerConfig, RigConfig};
use mrtune::ga::nsga2::pareto_dominates;
use mrtune::objective::run::{GainSet, ParetoSet, PARETO_FORMAT};
use mrtune::objective::{Evaluator, Score};

use super::folder::{PARETO_CSV, PARETO_JSON};
use super::util::{read_text, write_atomic};
use super::{input, Failure};

/// Constant coil currents placed on the Pareto plot: I_max · k/8, k = 0..8.
pub fn constant_currents(ev: &Evaluator, rig: &RigConfig) -> Vec<(String, Score)> {
    use rayon::prelude::*;
    let i_max = rig.damper.i_max_a;
    (0..=8)
        .collect::<Vec<_>>()
        .par_iter()
        .map(|&k| {
            let i = i_max * k as f64 / 8.0;
            let s = ev.score(
                &ControllerConfig::Constant { current_a: i },
                &rig.force_tracking,
            );
            (format!("constant {i:.3} A"), s)
        })
        .collect()
}

/// Reads a `pareto.json` of either kind, checking its format and that it has members.
fn read_front<M>(
    path: &Path,
    parse: fn(&str) -> Result<ParetoSet<M>, serde_json::Error>,
) -> Result<ParetoSet<M>, Failure> {
    let text = read_text(path)?;
    let p: ParetoSet<M> = parse(&text)
        .with_context(|| format!("{} is not a valid pareto.json", path.display()))
        .map_err(input)?;
    if p.format != PARETO_FORMAT {
        return Err(input(anyhow!(
            "{}: pareto.json format {} (this mrtune reads {PARETO_FORMAT})",
            path.display(),
            p.format
        )));
    }
    p.check_shape().map_err(|e| {
        input(anyhow!(
            "{} is not a valid pareto.json: {e}",
            path.display()
        ))
    })?;
    Ok(p)
}

/// Reads a `pareto.json`, checking its format and every member's two copies of the gains.
pub fn load(path: &Path) -> Result<ParetoSet, Failure> {
    let p: ParetoSet = read_front(path, ParetoSet::<GainSet>::from_json)?;
    p.check().map_err(|e| {
        input(anyhow!(
            "{} is not a valid pareto.json: {e}",
            path.display()
        ))
    })?;
    Ok(p)
}

/// One member's row of `pareto.csv`: its terms, its cost, its parameters (name, value).
struct CsvRow {
    objectives: Vec<f64>,
    cost: f64,
    parameters: Vec<(String, f64)>,
}

/// `pareto.csv`: `index`, `knee`, the terms, `cost`, then every parameter, one row per member
/// (the header's parameter names are the first member's).
fn csv_table(terms: &[String], knee: usize, rows: &[CsvRow]) -> String {
    let mut s = String::from("index,knee");
    for t in terms {
        let _ = write!(s, ",{t}");
    }
    s.push_str(",cost");
    for (name, _) in rows.first().map_or(&[][..], |r| &r.parameters[..]) {
        let _ = write!(s, ",{name}");
    }
    s.push('\n');
    for (k, r) in rows.iter().enumerate() {
        let _ = write!(s, "{k},{}", k == knee);
        for x in &r.objectives {
            let _ = write!(s, ",{x:e}");
        }
        let _ = write!(s, ",{:e}", r.cost);
        for (_, v) in &r.parameters {
            let _ = write!(s, ",{v:e}");
        }
        s.push('\n');
    }
    s
}

/// `pareto.csv` of a simulator front.
pub fn csv(set: &ParetoSet) -> String {
    let rows: Vec<CsvRow> = set
        .members
        .iter()
        .map(|m| CsvRow {
            objectives: m.objective.objectives.clone(),
            cost: m.objective.cost,
            parameters: m
                .parameters
                .iter()
                .map(|p| (p.name.clone(), p.value))
                .collect(),
        })
        .collect();
    csv_table(&set.terms, set.knee, &rows)
}

/// The front's section of `summary.md`: the members as a table with the knee marked, the
/// extremes, and which baselines some member dominates.
pub fn summary(set: &ParetoSet, baselines: &[(String, Score)]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "\n## Pareto front ({} of {} members, hypervolume {:.6} against reference {:?})\n",
        set.members.len(),
        set.front_size,
        set.hypervolume,
        set.reference
    );
    let _ = write!(s, "| # |");
    for t in &set.terms {
        let _ = write!(s, " {t} |");
    }
    let _ = write!(s, " J |");
    let names: Vec<String> = set.members[0]
        .parameters
        .iter()
        .filter(|p| p.tuned)
        .map(|p| format!("{} [{}]", p.name, p.unit))
        .collect();
    for n in &names {
        let _ = write!(s, " {n} |");
    }
    s.push('\n');
    s.push_str(&"|---".repeat(2 + set.terms.len() + names.len()));
    s.push_str("|\n");
    for (k, m) in set.members.iter().enumerate() {
        let mark = if k == set.knee { " (knee)" } else { "" };
        let _ = write!(s, "| {k}{mark} |");
        for x in &m.objective.objectives {
            let _ = write!(s, " {x:.4} |");
        }
        let _ = write!(s, " {:.4} |", m.objective.cost);
        for p in m.parameters.iter().filter(|p| p.tuned) {
            let _ = write!(s, " {:.5} |", p.value);
        }
        s.push('\n');
    }
    let _ = writeln!(
        s,
        "\nKnee (`mrtune export pareto.json --pick knee`): member {} — the member closest to the \
         ideal point once each term is scaled to [0, 1] over the front.\n",
        set.knee
    );
    let _ = writeln!(s, "| baseline | {} | dominated by |", set.terms.join(" | "));
    let _ = writeln!(s, "{}|", "|---".repeat(2 + set.terms.len()));
    let mut dominated = 0;
    for (name, score) in baselines {
        if score.objectives.len() != set.terms.len() {
            continue;
        }
        let by: Vec<String> = set
            .members
            .iter()
            .enumerate()
            .filter(|(_, m)| {
                score.failure.is_some()
                    || pareto_dominates(&m.objective.objectives, &score.objectives)
            })
            .map(|(k, _)| k.to_string())
            .collect();
        if !by.is_empty() {
            dominated += 1;
        }
        let vals: Vec<String> = score.objectives.iter().map(|x| format!("{x:.4}")).collect();
        let by = if by.is_empty() {
            "none".to_string()
        } else if by.len() > 6 {
            format!("{} members ({} … {})", by.len(), by[0], by[by.len() - 1])
        } else {
            by.join(", ")
        };
        let _ = writeln!(s, "| {name} | {} | {by} |", vals.join(" | "));
    }
    let _ = writeln!(
        s,
        "\n{dominated} of {} baseline(s) are dominated by some member of the front.",
        baselines.len()
    );
    s
}

/// Writes `pareto.json` and `pareto.csv`.
pub fn write(dir: &Path, set: &ParetoSet) -> Result<(), Failure> {
    let json = set.to_json_pretty();
    write_atomic(&dir.join(PARETO_JSON), format!("{json}\n").as_bytes())?;
    write_atomic(&dir.join(PARETO_CSV), csv(set).as_bytes())
}

/// The Pareto plot: the front (knee ringed) and the baselines in the first two terms' plane,
/// or a scatter matrix of every pair for more than two terms.
pub fn plot(path: &Path, set: &ParetoSet, baselines: &[(String, Score)]) -> Result<()> {
    let m = set.terms.len();
    let size = if m > 2 { (1100, 1000) } else { (900, 650) };
    super::plots::ensure_font();
    if path.extension().is_some_and(|e| e == "svg") {
        plot_on(
            SVGBackend::new(path, size).into_drawing_area(),
            set,
            baselines,
        )
    } else {
        super::plots::png(path, size, |root| plot_on(root, set, baselines))
    }
}

fn err<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow!("{e}")
}

fn plot_on<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    set: &ParetoSet,
    baselines: &[(String, Score)],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(err)?;
    let m = set.terms.len();
    let pairs: Vec<(usize, usize)> = (0..m)
        .flat_map(|a| ((a + 1)..m).map(move |b| (a, b)))
        .collect();
    let cols = if pairs.len() == 1 { 1 } else { 2 };
    let rows = pairs.len().div_ceil(cols);
    let areas = root.split_evenly((rows, cols));
    let front: Vec<&Vec<f64>> = set
        .members
        .iter()
        .map(|g| &g.objective.objectives)
        .collect();
    let base: Vec<(&str, &Vec<f64>)> = baselines
        .iter()
        .filter(|(_, s)| s.failure.is_none() && s.objectives.len() == m)
        .map(|(n, s)| (n.as_str(), &s.objectives))
        .collect();
    for (area, &pair) in areas.iter().zip(&pairs) {
        draw_pair(area, set, &front, &base, pair, pairs.len() == 1)?;
    }
    root.present().map_err(err)
}

/// One panel of the Pareto plot: objective `b` against objective `a`, the tuned front with its
/// knee ringed, the constant currents as a line, and every other baseline as a named cross.
fn draw_pair<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    set: &ParetoSet,
    front: &[&Vec<f64>],
    base: &[(&str, &Vec<f64>)],
    (a, b): (usize, usize),
    single: bool,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let all = front
        .iter()
        .map(|o| (o[a], o[b]))
        .chain(base.iter().map(|(_, o)| (o[a], o[b])))
        .filter(|p| p.0.is_finite() && p.1.is_finite());
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for (x, y) in all {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    if !x0.is_finite() {
        return Ok(());
    }
    let pad = |lo: f64, hi: f64| {
        let d = (hi - lo).max(1e-6 * hi.abs().max(1.0));
        (lo - 0.05 * d, hi + 0.05 * d)
    };
    let ((x0, x1), (y0, y1)) = (pad(x0, x1), pad(y0, y1));
    let mut chart = ChartBuilder::on(area)
        .caption(
            if single {
                format!(
                    "Pareto front ({} members), knee ringed; hypervolume {:.4}",
                    front.len(),
                    set.hypervolume
                )
            } else {
                format!("{} vs {}", set.terms[b], set.terms[a])
            },
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc(set.terms[a].as_str())
        .y_desc(set.terms[b].as_str())
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(err)?;
    let blue = RGBColor(31, 119, 180);
    chart
        .draw_series(
            front
                .iter()
                .map(|o| Circle::new((o[a], o[b]), 4, blue.filled())),
        )
        .map_err(err)?
        .label("tuned front")
        .legend(move |(x, y)| Circle::new((x, y), 4, blue.filled()));
    let k = &front[set.knee];
    chart
        .draw_series(std::iter::once(Circle::new(
            (k[a], k[b]),
            9,
            ShapeStyle::from(&BLACK).stroke_width(2),
        )))
        .map_err(err)?;
    draw_baselines(&mut chart, base, (a, b))?;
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

/// The baselines on one Pareto panel: the constant currents as a line of triangles, every
/// other baseline as a cross named beside it (baselines at one point share the name).
fn draw_baselines<DB: DrawingBackend>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    base: &[(&str, &Vec<f64>)],
    (a, b): (usize, usize),
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let constant: Vec<(f64, f64)> = base
        .iter()
        .filter(|(n, _)| n.starts_with("constant "))
        .map(|(_, o)| (o[a], o[b]))
        .collect();
    let orange = RGBColor(255, 127, 14);
    chart
        .draw_series(LineSeries::new(constant.iter().copied(), orange))
        .map_err(err)?
        .label("constant current 0 … I_max")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], orange));
    chart
        .draw_series(
            constant
                .iter()
                .map(|&p| TriangleMarker::new(p, 5, orange.filled())),
        )
        .map_err(err)?;
    let red = RGBColor(214, 39, 40);
    // baselines at the same point share one label
    let mut marks: Vec<((f64, f64), Vec<&str>)> = Vec::new();
    for (name, o) in base.iter().filter(|(n, _)| !n.starts_with("constant ")) {
        let p = (o[a], o[b]);
        match marks.iter_mut().find(|(q, _)| *q == p) {
            Some((_, names)) => names.push(name),
            None => marks.push((p, vec![name])),
        }
    }
    for (p, names) in &marks {
        chart
            .draw_series(std::iter::once(Cross::new(*p, 6, red)))
            .map_err(err)?;
        chart
            .draw_series(std::iter::once(Text::new(
                names.join(" = "),
                *p,
                ("sans-serif", 12).into_font(),
            )))
            .map_err(err)?;
    }
    Ok(())
}

/// The front of a multi-objective run over an external objective (`pareto.json` with `kind:
/// "pareto-external"`): each member is that run's `best.json` for one point, with its
/// `objectives`.
pub type ExternalParetoSet = ParetoSet<serde_json::Value>;

/// Thins the front to `objective.pareto.members` and renders each member with `gain_set`.
pub fn external_set(
    p: &mrtune::objective::run::ExternalPareto,
    front: &[mrtune::ga::Individual],
    gain_set: impl Fn(&mrtune::ga::Individual) -> serde_json::Value,
) -> ExternalParetoSet {
    ParetoSet::from_front(
        "pareto-external",
        p.terms.clone(),
        p.reference.clone(),
        p.members,
        front,
        gain_set,
    )
}

/// Writes the external front as `pareto.json` and `pareto.csv`.
pub fn write_external(dir: &Path, set: &ExternalParetoSet) -> Result<(), Failure> {
    let json = set.to_json_pretty();
    write_atomic(&dir.join(PARETO_JSON), format!("{json}\n").as_bytes())?;
    let num = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN);
    let rows: Vec<CsvRow> = set
        .members
        .iter()
        .map(|m| CsvRow {
            objectives: m["objectives"]
                .as_array()
                .into_iter()
                .flatten()
                .map(num)
                .collect(),
            cost: num(&m["cost"]),
            parameters: m["parameters"]
                .as_array()
                .into_iter()
                .flatten()
                .map(|p| {
                    (
                        p["name"].as_str().unwrap_or("").to_string(),
                        num(&p["value"]),
                    )
                })
                .collect(),
        })
        .collect();
    write_atomic(
        &dir.join(PARETO_CSV),
        csv_table(&set.terms, set.knee, &rows).as_bytes(),
    )
}

/// Reads the `pareto.json` of an external objective.
pub fn load_external(path: &Path) -> Result<ExternalParetoSet, Failure> {
    read_front(path, ExternalParetoSet::from_json)
}
