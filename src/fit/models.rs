//! Fits of damper models to test data: the thesis' polynomial by least squares (per branch and
//! current level, then coefficients linear in current), the same polynomial by the GA, Spencer's
//! Bouc–Wen by the GA, and a hard-point table; plus the fit report.
//!
//! Branches follow the thesis split: samples with positive acceleration feed the positive
//! branch, negative acceleration the negative branch. Static models are judged with that exact
//! branch; Bouc–Wen by simulating each test's measured motion.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use super::data::{current_levels, same_level, Sample};
use super::rig::Driven;
use crate::config::{
    BoucWenConfig, BranchKind, DamperConfig, DamperModelConfig, HardPointConfig, PolynomialConfig,
};
use crate::ga::{
    Engine, Evaluation, GaConfig, GaResult, Gene, GeneSet, Observer, Polish, Problem, Scale,
    Termination,
};
use crate::model::DamperModel;

/// Polynomial order of the thesis model.
pub const ORDER: usize = 6;
const NC: usize = ORDER + 1;

fn branch_samples(s: &[Sample], pos: bool, v_lim: f64) -> Vec<&Sample> {
    s.iter()
        .filter(|x| x.a != 0.0 && (x.a > 0.0) == pos && x.v.abs() <= v_lim)
        .collect()
}

/// Least-squares solution of A x = b by SVD (robust to rank deficiency).
fn lstsq(a: DMatrix<f64>, b: DVector<f64>) -> DVector<f64> {
    let svd = a.svd(true, true);
    svd.solve(&b, 1e-13).unwrap_or_else(|_| DVector::zeros(0))
}

/// Largest |v| in the data: the validity limit of a fitted polynomial.
pub fn velocity_range(s: &[Sample]) -> f64 {
    s.iter().map(|x| x.v.abs()).fold(0.0, f64::max)
}

/// The thesis method: a sixth-order polynomial per branch and current level by linear least
/// squares (Vandermonde in v/v_lim for conditioning, solved by SVD), then each coefficient
/// regressed linearly in current.
pub fn fit_polynomial_ls(s: &[Sample]) -> PolynomialConfig {
    let v_lim = velocity_range(s);
    let levels = current_levels(s);
    let mut per_branch = Vec::new();
    for pos in [true, false] {
        // coefficients (in physical units) per level
        let mut coef: Vec<[f64; NC]> = Vec::new();
        for &lvl in &levels {
            let pts: Vec<&Sample> = branch_samples(s, pos, v_lim)
                .into_iter()
                .filter(|x| same_level(x.current, lvl))
                .collect();
            let a = DMatrix::from_fn(pts.len(), NC, |r, c| (pts[r].v / v_lim).powi(c as i32));
            let b = DVector::from_iterator(pts.len(), pts.iter().map(|x| x.force));
            let alpha = lstsq(a, b);
            let mut out = [0.0; NC];
            for i in 0..NC {
                out[i] = alpha.get(i).copied().unwrap_or(0.0) / v_lim.powi(i as i32);
            }
            coef.push(out);
        }
        // a_i(I) = b_i + c_i I by least squares over the levels
        let mut b = [0.0; NC];
        let mut c = [0.0; NC];
        for i in 0..NC {
            if levels.len() == 1 {
                b[i] = coef[0][i];
                continue;
            }
            let a = DMatrix::from_fn(levels.len(), 2, |r, k| if k == 0 { 1.0 } else { levels[r] });
            let y = DVector::from_iterator(levels.len(), coef.iter().map(|q| q[i]));
            let x = lstsq(a, y);
            b[i] = x[0];
            c[i] = x[1];
        }
        per_branch.push((b, c));
    }
    let c_post = tail_slope(s, v_lim);
    PolynomialConfig {
        branch: BranchKind::Tanh,
        accel_scale_m_s2: 2.0,
        dead_band_m_s2: 1e-3,
        v_lim_m_s: v_lim,
        c_post,
        pos_b: per_branch[0].0.to_vec(),
        pos_c: per_branch[0].1.to_vec(),
        neg_b: Some(per_branch[1].0.to_vec()),
        neg_c: Some(per_branch[1].1.to_vec()),
    }
}

/// Post-yield slope for the linear tail: the secant of the measured force between 80 % and
/// 100 % of the velocity range per level, regressed in current and kept non-negative.
fn tail_slope(s: &[Sample], v_lim: f64) -> [f64; 2] {
    let levels = current_levels(s);
    let mut pts = Vec::new();
    for &l in &levels {
        let sel: Vec<&Sample> = s
            .iter()
            .filter(|x| same_level(x.current, l) && x.v.abs() >= 0.8 * v_lim)
            .collect();
        if sel.len() < 4 {
            continue;
        }
        let a = DMatrix::from_fn(sel.len(), 2, |r, k| if k == 0 { 1.0 } else { sel[r].v });
        let y = DVector::from_iterator(sel.len(), sel.iter().map(|x| x.force));
        let q = lstsq(a, y);
        pts.push((l, q[1].max(0.0)));
    }
    if pts.len() < 2 {
        return [pts.first().map_or(0.0, |p| p.1), 0.0];
    }
    let a = DMatrix::from_fn(pts.len(), 2, |r, k| if k == 0 { 1.0 } else { pts[r].0 });
    let y = DVector::from_iterator(pts.len(), pts.iter().map(|p| p.1));
    let q = lstsq(a, y);
    [q[0].max(0.0), q[1]]
}

/// Legendre polynomials P_0..P_6 at u.
fn legendre(u: f64) -> [f64; NC] {
    let mut p = [0.0; NC];
    p[0] = 1.0;
    p[1] = u;
    for n in 1..ORDER {
        let nf = n as f64;
        p[n + 1] = ((2.0 * nf + 1.0) * u * p[n] - nf * p[n - 1]) / (nf + 1.0);
    }
    p
}

/// Monomial coefficients (in u) of Σ β_n P_n(u).
fn legendre_to_monomial(beta: &[f64]) -> [f64; NC] {
    // rows: P_n in monomials of u
    const M: [[f64; NC]; NC] = [
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        [-0.5, 0.0, 1.5, 0.0, 0.0, 0.0, 0.0],
        [0.0, -1.5, 0.0, 2.5, 0.0, 0.0, 0.0],
        [0.375, 0.0, -3.75, 0.0, 4.375, 0.0, 0.0],
        [0.0, 1.875, 0.0, -8.75, 0.0, 7.875, 0.0],
        [-0.3125, 0.0, 6.5625, 0.0, -19.6875, 0.0, 14.4375],
    ];
    let mut a = [0.0; NC];
    for n in 0..NC {
        for i in 0..NC {
            a[i] += beta[n] * M[n][i];
        }
    }
    a
}

/// The joint (one-step) least-squares fit of one branch: F = Σ (b_i + c_i I) vⁱ. Its RMS
/// residual is the optimum the GA fit is checked against.
pub fn joint_ls_rms(s: &[Sample], pos: bool, v_lim: f64) -> f64 {
    let pts = branch_samples(s, pos, v_lim);
    let a = DMatrix::from_fn(pts.len(), 2 * NC, |r, c| {
        let base = legendre(pts[r].v / v_lim)[c % NC];
        if c < NC {
            base
        } else {
            base * pts[r].current
        }
    });
    let b = DVector::from_iterator(pts.len(), pts.iter().map(|x| x.force));
    let x = lstsq(a.clone(), b.clone());
    let r = a * x - b;
    (r.norm_squared() / pts.len() as f64).sqrt()
}

/// GA fit of one polynomial branch: genes are the Legendre-basis coefficients of b(v) and c(v)
/// (a well-conditioned parametrisation of the same model).
struct PolyBranchProblem {
    genes: GeneSet,
    /// Per sample: Legendre values, current, force.
    rows: Vec<([f64; NC], f64, f64)>,
}

impl Problem for PolyBranchProblem {
    fn genes(&self) -> &GeneSet {
        &self.genes
    }
    fn evaluate(&self, g: &[f64]) -> Evaluation {
        let mut e2 = 0.0;
        for (p, i, f) in &self.rows {
            let mut y = 0.0;
            for n in 0..NC {
                y += (g[n] + g[NC + n] * i) * p[n];
            }
            e2 += (f - y) * (f - y);
        }
        Evaluation::feasible((e2 / self.rows.len().max(1) as f64).sqrt())
    }
}

/// Result of a GA fit: the model and the engine's run facts.
#[derive(Debug, Clone)]
pub struct GaFit {
    pub model: DamperModelConfig,
    pub seed: u64,
    pub evaluations: u64,
    pub generations: u64,
    /// RMS residual of the best candidate per branch (polynomial) or overall (Bouc–Wen) \[N\].
    pub best_rms: Vec<f64>,
}

fn fit_ga_config(population: usize, generations: u64, polish: u64) -> GaConfig {
    GaConfig {
        population,
        polish: (polish > 0).then_some(Polish::NelderMead {
            max_evaluations: polish,
            step: 0.05,
        }),
        termination: Termination {
            max_generations: Some(generations),
            ..Termination::default()
        },
        ..GaConfig::default()
    }
}

/// The polynomial of [`fit_polynomial_ls`] fitted by the GA instead (per branch, 14 genes):
/// `population` × `generations` per branch, with a Nelder–Mead polish of up to 6000
/// evaluations (the README's figure used 80 × 400).
pub fn fit_polynomial_ga(
    s: &[Sample],
    seed: u64,
    population: usize,
    generations: u64,
    observer: &mut dyn Observer,
) -> GaFit {
    let v_lim = velocity_range(s);
    let fmax = s
        .iter()
        .map(|x| x.force.abs())
        .fold(0.0, f64::max)
        .max(1e-9);
    let imax = s.iter().map(|x| x.current).fold(0.0, f64::max).max(1e-3);
    let mut branches = Vec::new();
    let (mut evals, mut gens) = (0, 0);
    let mut rms = Vec::new();
    for (k, pos) in [true, false].into_iter().enumerate() {
        let rows: Vec<([f64; NC], f64, f64)> = branch_samples(s, pos, v_lim)
            .into_iter()
            .map(|x| (legendre(x.v / v_lim), x.current, x.force))
            .collect();
        let mut genes = Vec::new();
        for n in 0..NC {
            genes.push(Gene::real(
                &format!("b{n}"),
                "N",
                -2.0 * fmax,
                2.0 * fmax,
                Scale::Linear,
            ));
        }
        for n in 0..NC {
            genes.push(Gene::real(
                &format!("c{n}"),
                "N/A",
                -2.0 * fmax / imax,
                2.0 * fmax / imax,
                Scale::Linear,
            ));
        }
        let p = PolyBranchProblem {
            genes: GeneSet {
                genes,
                ordered: vec![],
            },
            rows,
        };
        let mut e = Engine::new(
            fit_ga_config(population, generations, 6000),
            p.genes.clone(),
            seed.wrapping_add(k as u64),
            &[],
        )
        .expect("static GA settings are valid");
        let r: GaResult = e.run(&p, observer, None);
        evals += r.evaluations;
        gens += r.generations;
        rms.push(r.best.eval.cost);
        let g = &r.best.genes;
        let mb = legendre_to_monomial(&g[..NC]);
        let mc = legendre_to_monomial(&g[NC..]);
        let b: Vec<f64> = (0..NC).map(|i| mb[i] / v_lim.powi(i as i32)).collect();
        let c: Vec<f64> = (0..NC).map(|i| mc[i] / v_lim.powi(i as i32)).collect();
        branches.push((b, c));
    }
    let (pos, neg) = (branches[0].clone(), branches[1].clone());
    GaFit {
        model: DamperModelConfig::Polynomial(PolynomialConfig {
            branch: BranchKind::Tanh,
            accel_scale_m_s2: 2.0,
            dead_band_m_s2: 1e-3,
            v_lim_m_s: v_lim,
            c_post: tail_slope(s, v_lim),
            pos_b: pos.0,
            pos_c: pos.1,
            neg_b: Some(neg.0),
            neg_c: Some(neg.1),
        }),
        seed,
        evaluations: evals,
        generations: gens,
        best_rms: rms,
    }
}

/// Splits samples into tests (contiguous runs of one test id).
fn tests(s: &[Sample]) -> Vec<&[Sample]> {
    let mut out = Vec::new();
    let mut start = 0;
    for k in 1..=s.len() {
        if k == s.len() || s[k].test != s[start].test {
            out.push(&s[start..k]);
            start = k;
        }
    }
    out
}

/// Predicted force of `model` for every sample, simulating internal states along each test's
/// motion (sub-steps of at most `max_dt`). `None` if the model diverges.
pub fn predict(model: &DamperModel, s: &[Sample], max_dt: f64) -> Option<Vec<f64>> {
    let mut out = Vec::with_capacity(s.len());
    for t in tests(s) {
        let mut d = Driven::new(model, t[0].current);
        for (k, x) in t.iter().enumerate() {
            if k > 0 {
                let p = &t[k - 1];
                let dt = x.t - p.t;
                let sub = ((dt / max_dt).ceil() as usize).clamp(1, 10_000);
                d.advance(p.x, p.v, x.x, x.v, dt, sub);
                if d.diverged() {
                    return None;
                }
            }
            out.push(d.force(x.x, x.v, x.a));
        }
    }
    Some(out)
}

/// The Bouc–Wen genes: physically bounded, log-scaled, SI units with force_scale = 1 and
/// u = I (1 V per A).
pub fn bouc_wen_genes() -> GeneSet {
    let g = |n: &str, u: &str, lo: f64, hi: f64| Gene::real(n, u, lo, hi, Scale::Log);
    GeneSet {
        genes: vec![
            g("c0a", "N·s/m", 10.0, 1e4),
            g("c0b", "N·s/(m·A)", 1.0, 1e4),
            g("k0", "N/m", 1.0, 1e4),
            g("c1a", "N·s/m", 100.0, 1e5),
            g("c1b", "N·s/(m·A)", 1.0, 1e4),
            g("k1", "N/m", 0.1, 1e3),
            g("alpha_a", "N/m", 10.0, 1e5),
            g("alpha_b", "N/(m·A)", 10.0, 1e5),
            g("gamma", "1/m²", 1e4, 1e8),
            g("beta", "1/m²", 1e4, 1e8),
            g("a", "-", 10.0, 1e3),
        ],
        ordered: vec![],
    }
}

fn bouc_wen_of(g: &[f64]) -> BoucWenConfig {
    BoucWenConfig {
        force_scale: 1.0,
        volts_per_amp: 1.0,
        c0a: g[0],
        c0b: g[1],
        k0: g[2],
        c1a: g[3],
        c1b: g[4],
        k1: g[5],
        alpha_a: g[6],
        alpha_b: g[7],
        gamma: g[8],
        beta: g[9],
        a: g[10],
        n: 2.0,
    }
}

struct BoucWenProblem<'a> {
    genes: GeneSet,
    samples: &'a [Sample],
    max_dt: f64,
}

impl Problem for BoucWenProblem<'_> {
    fn genes(&self) -> &GeneSet {
        &self.genes
    }
    fn evaluate(&self, g: &[f64]) -> Evaluation {
        let m = DamperModel::from_config(&DamperModelConfig::BoucWen(bouc_wen_of(g)));
        match predict(&m, self.samples, self.max_dt) {
            Some(p) => {
                let e2: f64 = p
                    .iter()
                    .zip(self.samples)
                    .map(|(y, x)| (x.force - y).powi(2))
                    .sum();
                let rms = (e2 / p.len() as f64).sqrt();
                if rms.is_finite() {
                    Evaluation::feasible(rms)
                } else {
                    Evaluation::failed(1.0, "non-finite force")
                }
            }
            None => Evaluation::failed(1.0, "internal states diverged"),
        }
    }
}

/// Spencer's Bouc–Wen fitted by the GA: every candidate simulates the measured motion.
pub fn fit_bouc_wen_ga(
    s: &[Sample],
    seed: u64,
    population: usize,
    generations: u64,
    observer: &mut dyn Observer,
) -> GaFit {
    let p = BoucWenProblem {
        genes: bouc_wen_genes(),
        samples: s,
        max_dt: 1e-4,
    };
    let mut e = Engine::new(
        fit_ga_config(population, generations, 300),
        p.genes.clone(),
        seed,
        &[],
    )
    .expect("static GA settings are valid");
    let r = e.run(&p, observer, None);
    GaFit {
        model: DamperModelConfig::BoucWen(bouc_wen_of(&r.best.genes)),
        seed,
        evaluations: r.evaluations,
        generations: r.generations,
        best_rms: vec![r.best.eval.cost],
    }
}

/// Hard-point table from the data: at each grid velocity (the spec §3.1.5 grid scaled to the
/// data's velocity range), a local linear least-squares fit of the branch's samples within a
/// window around the grid point gives the force there.
pub fn fit_hard_point(s: &[Sample]) -> Result<HardPointConfig, String> {
    let vmax = velocity_range(s);
    let base = [
        -1.0,
        -2.0 / 3.0,
        -1.0 / 3.0,
        -0.2,
        -2.0 / 15.0,
        -1.0 / 15.0,
        0.0,
    ];
    let mut grid: Vec<f64> = base.iter().map(|u| u * vmax).collect();
    grid.extend(base.iter().rev().skip(1).map(|u| -u * vmax));
    let levels = current_levels(s);
    let mut rows = [Vec::new(), Vec::new()];
    for (b, pos) in [true, false].into_iter().enumerate() {
        for &l in &levels {
            let pts: Vec<&Sample> = s
                .iter()
                .filter(|x| same_level(x.current, l) && x.a != 0.0 && (x.a > 0.0) == pos)
                .collect();
            let mut row = Vec::new();
            for (k, &vg) in grid.iter().enumerate() {
                let gap = if k + 1 < grid.len() {
                    grid[k + 1] - vg
                } else {
                    vg - grid[k - 1]
                };
                let mut h = 0.5 * gap;
                let mut val = None;
                for _ in 0..6 {
                    let near: Vec<&&Sample> =
                        pts.iter().filter(|x| (x.v - vg).abs() <= h).collect();
                    if near.len() >= 3 {
                        let a = DMatrix::from_fn(near.len(), 2, |r, c| {
                            if c == 0 {
                                1.0
                            } else {
                                near[r].v - vg
                            }
                        });
                        let y = DVector::from_iterator(near.len(), near.iter().map(|x| x.force));
                        val = Some(lstsq(a, y)[0]);
                        break;
                    }
                    h *= 2.0;
                }
                row.push(val.ok_or_else(|| {
                    format!(
                        "no samples near v = {vg:.4} m/s at {l} A on the {} branch",
                        if pos { "positive" } else { "negative" }
                    )
                })?);
            }
            rows[b].push(row);
        }
    }
    let [pos, neg] = rows;
    Ok(HardPointConfig {
        branch: BranchKind::Tanh,
        accel_scale_m_s2: 2.0,
        dead_band_m_s2: 1e-3,
        velocities_m_s: grid,
        currents_a: levels,
        pos_forces_n: pos,
        neg_forces_n: Some(neg),
        c_post: tail_slope(s, vmax),
    })
}

/// Error of one current level.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LevelError {
    pub current_a: f64,
    pub rms_error_n: f64,
    pub max_error_n: f64,
    /// RMS error relative to the RMS measured force, %.
    pub rms_error_pct: f64,
    pub max_error_pct: f64,
}

/// `fit_report.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitReport {
    pub model: String,
    pub method: String,
    pub rms_error_n: f64,
    pub max_error_n: f64,
    pub r2: f64,
    pub per_current: Vec<LevelError>,
    pub samples: usize,
    pub derived_kinematics: bool,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub evaluations: Option<u64>,
    pub mrtune_version: String,
}

/// Errors of a fitted damper on the data.
pub fn report(
    damper: &DamperConfig,
    s: &[Sample],
    model: &str,
    method: &str,
) -> Option<(FitReport, Vec<f64>)> {
    let m = DamperModel::from_config(&damper.model);
    let pred = predict(&m, s, 1e-4)?;
    let err: Vec<f64> = pred.iter().zip(s).map(|(p, x)| x.force - p).collect();
    let n = s.len().max(1) as f64;
    let mean_f = s.iter().map(|x| x.force).sum::<f64>() / n;
    let ss_tot: f64 = s.iter().map(|x| (x.force - mean_f).powi(2)).sum();
    let ss_res: f64 = err.iter().map(|e| e * e).sum();
    let mut per = Vec::new();
    for l in current_levels(s) {
        let idx: Vec<usize> = (0..s.len())
            .filter(|&k| same_level(s[k].current, l))
            .collect();
        let m = idx.len().max(1) as f64;
        let rms = (idx.iter().map(|&k| err[k] * err[k]).sum::<f64>() / m).sqrt();
        let mx = idx.iter().map(|&k| err[k].abs()).fold(0.0, f64::max);
        let frms = (idx.iter().map(|&k| s[k].force * s[k].force).sum::<f64>() / m).sqrt();
        let fmax = idx.iter().map(|&k| s[k].force.abs()).fold(0.0, f64::max);
        per.push(LevelError {
            current_a: l,
            rms_error_n: rms,
            max_error_n: mx,
            rms_error_pct: 100.0 * rms / frms.max(1e-12),
            max_error_pct: 100.0 * mx / fmax.max(1e-12),
        });
    }
    Some((
        FitReport {
            model: model.into(),
            method: method.into(),
            rms_error_n: (ss_res / n).sqrt(),
            max_error_n: err.iter().map(|e| e.abs()).fold(0.0, f64::max),
            r2: 1.0 - ss_res / ss_tot.max(1e-300),
            per_current: per,
            samples: s.len(),
            derived_kinematics: false,
            seed: None,
            evaluations: None,
            mrtune_version: env!("CARGO_PKG_VERSION").into(),
        },
        pred,
    ))
}

/// Where a fitted damper's force decreases with velocity (it should grow): for each current,
/// acceleration branch and velocity step on [−v_max, v_max] (200 steps), the first interval
/// with F(v + dv) < F(v) by more than 0.5 % of the force range. `(current, branch weight,
/// v_from, v_to)`; empty when the curve is monotonic.
pub fn non_monotonic(
    model: &DamperModelConfig,
    currents: &[f64],
    v_max: f64,
) -> Vec<(f64, f64, f64, f64)> {
    let m = crate::model::damper::DamperModel::from_config(model);
    if m.internal_states() > 0 {
        return Vec::new();
    }
    let n = 200;
    let mut out = Vec::new();
    for &i in currents {
        for w in [1.0, 0.0] {
            let f: Vec<f64> = (0..=n)
                .map(|k| {
                    let v = -v_max + 2.0 * v_max * k as f64 / n as f64;
                    m.force_at(i, 0.0, v, w, &[])
                })
                .collect();
            let range = f.iter().copied().fold(f64::NEG_INFINITY, f64::max)
                - f.iter().copied().fold(f64::INFINITY, f64::min);
            if let Some(k) = (0..n).find(|&k| f[k + 1] < f[k] - 0.005 * range) {
                let v0 = -v_max + 2.0 * v_max * k as f64 / n as f64;
                out.push((i, w, v0, v0 + 2.0 * v_max / n as f64));
            }
            if !m.uses_branch() {
                break;
            }
        }
    }
    out
}
