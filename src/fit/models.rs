//! Fits of damper models to test data: the thesis' polynomial by least squares (per branch and
//! current level, then coefficients linear in current), the same polynomial by the GA, Spencer's
//! Bouc–Wen by the GA, and a hard-point table; plus the fit report.
//!
//! Branches follow the thesis split: samples with positive acceleration feed the positive
//! branch, negative acceleration the negative branch. Static models are judged with that exact
//! branch; Bouc–Wen by simulating each test's measured motion.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use super::data::{current_levels, dwell_levels, same_level, Sample};
use super::predict::{score_damper, Score};
use crate::config::{
    BoucWenConfig, BranchKind, DamperConfig, DamperModelConfig, HardPointConfig, PolynomialConfig,
};
use crate::ga::{
    Engine, Evaluation, GaConfig, GaResult, Gene, GeneSet, Observer, Polish, Problem, Scale,
    Termination,
};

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

/// The polynomial by joint (one-step) least squares per branch, F = Σ (b_i + c_i I) vⁱ over
/// every sample at its own current: the fit for a varying command, where there are no
/// constant-current tests to fit level by level. Solved in the Legendre basis of v/v_lim.
pub fn fit_polynomial_joint(s: &[Sample]) -> PolynomialConfig {
    let v_lim = velocity_range(s).max(1e-9);
    let mut per_branch = Vec::new();
    for pos in [true, false] {
        let (a, b) = joint_system(s, pos, v_lim);
        let x = lstsq(a, b);
        let g: Vec<f64> = (0..2 * NC)
            .map(|i| x.get(i).copied().unwrap_or(0.0))
            .collect();
        let mb = legendre_to_monomial(&g[..NC]);
        let mc = legendre_to_monomial(&g[NC..]);
        let b: Vec<f64> = (0..NC).map(|i| mb[i] / v_lim.powi(i as i32)).collect();
        let c: Vec<f64> = (0..NC).map(|i| mc[i] / v_lim.powi(i as i32)).collect();
        per_branch.push((b, c));
    }
    let (pos, neg) = (per_branch[0].clone(), per_branch[1].clone());
    PolynomialConfig {
        branch: BranchKind::Tanh,
        accel_scale_m_s2: 2.0,
        dead_band_m_s2: 1e-3,
        v_lim_m_s: v_lim,
        c_post: tail_slope(s, v_lim),
        pos_b: pos.0,
        pos_c: pos.1,
        neg_b: Some(neg.0),
        neg_c: Some(neg.1),
    }
}

/// Post-yield slope for the linear tail: the secant of the measured force between 80 % and
/// 100 % of the velocity range per level, regressed in current and kept non-negative.
fn tail_slope(s: &[Sample], v_lim: f64) -> [f64; 2] {
    let levels = dwell_levels(s);
    let mut pts = Vec::new();
    for &l in &levels {
        let sel: Vec<&Sample> = s
            .iter()
            .filter(|x| nearest_level(x.current, &levels) == Some(l) && x.v.abs() >= 0.8 * v_lim)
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

/// The level a current belongs to: itself on levelled data (within 1 mA), else the nearest of
/// the dwell levels.
fn nearest_level(c: f64, levels: &[f64]) -> Option<f64> {
    if let Some(&l) = levels.iter().find(|&&l| same_level(c, l)) {
        return Some(l);
    }
    levels
        .iter()
        .copied()
        .min_by(|a, b| (a - c).abs().total_cmp(&(b - c).abs()))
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
    let (a, b) = joint_system(s, pos, v_lim);
    let n = b.len();
    let x = lstsq(a.clone(), b.clone());
    let r = a * x - b;
    (r.norm_squared() / n as f64).sqrt()
}

/// The joint least-squares system of one branch in the Legendre basis of v/v_lim: one row per
/// sample, the columns P_n(v/v_lim) and P_n(v/v_lim)·I; the right side the measured force.
fn joint_system(s: &[Sample], pos: bool, v_lim: f64) -> (DMatrix<f64>, DVector<f64>) {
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
    (a, b)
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
/// evaluations (docs/fitting.md's figure used 80 × 400).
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

/// Spencer's Bouc–Wen fitted by the GA (the `--method ga` of `fit --model bouc-wen`): the
/// [`super::spencer`] problem with n = 2, no command filter and no preload, searched by the
/// generational GA from the scaled published parameters.
pub fn fit_bouc_wen_ga(
    s: &[Sample],
    seed: u64,
    population: usize,
    generations: u64,
    observer: &mut dyn Observer,
) -> GaFit {
    let f = super::spencer::BoucWenFit {
        n: Some(2.0),
        coil_lag_per_s: Some(0.0),
        preload: false,
        inertia: false,
        population,
        max_evaluations: population as u64 * generations,
        algorithm: crate::ga::Algorithm::Ga,
        seed,
        ..Default::default()
    };
    let i_max = s.iter().map(|x| x.current).fold(0.0, f64::max);
    match super::spencer::fit(s, &f, i_max.max(1e-3), observer) {
        Ok(r) => GaFit {
            model: r.damper.model,
            seed,
            evaluations: r.result.evaluations,
            generations: r.result.generations,
            best_rms: vec![r.result.best.eval.cost],
        },
        Err(_) => GaFit {
            model: DamperModelConfig::BoucWen(BoucWenConfig::default()),
            seed,
            evaluations: 0,
            generations: 0,
            best_rms: vec![f64::INFINITY],
        },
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
    let levels = dwell_levels(s);
    let mut rows = [Vec::new(), Vec::new()];
    for (b, pos) in [true, false].into_iter().enumerate() {
        for &l in &levels {
            let pts: Vec<&Sample> = s
                .iter()
                .filter(|x| {
                    nearest_level(x.current, &levels) == Some(l) && x.a != 0.0 && (x.a > 0.0) == pos
                })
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

/// `fit_report.json`: the fit's figures on the estimation data (flattened [`Score`]) and, with
/// held-out data, on that.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitReport {
    pub model: String,
    pub method: String,
    #[serde(flatten)]
    pub fit: Score,
    /// The same figures on data the fit never saw.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub validation: Option<Score>,
    pub derived_kinematics: bool,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub evaluations: Option<u64>,
    pub mrtune_version: String,
}

/// Errors of a fitted damper on the data, through the one scoring path
/// ([`super::predict::score_damper`]); `None` if the model diverges on it.
pub fn report(
    damper: &DamperConfig,
    s: &[Sample],
    model: &str,
    method: &str,
) -> Option<(FitReport, Vec<f64>)> {
    let (fit, pred) = score_damper(damper, s).ok()?;
    Some((
        FitReport {
            model: model.into(),
            method: method.into(),
            fit,
            validation: None,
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
    let m = crate::model::damper::DamperModel::from(model);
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
