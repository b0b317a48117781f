//! The test machine in software: a damper model driven along a recorded motion and command,
//! and the scores of its force against the recorded one. Every fit's cost, the fit report,
//! the plots and `mrtune score` go through [`drive`], so a damper is judged one way.
//!
//! Per test (a contiguous run of one `test_id`), from its first sample:
//! - the command is filtered by the damper's coil lag, u̇ = η (I_cmd − u) (Spencer's
//!   u̇ = −η(u − v)), starting at the first sample's command (steady state);
//! - the internal states of a model that has them start at rest on the motion: y = x₀, z = 0;
//! - between samples the motion and the command are interpolated linearly and integrated by
//!   RK4 with sub-steps that keep (stiffness bound × step) ≤ 1 ([`DamperModel::stiffness_bound`]);
//! - the force at each sample is the model's at the filtered current, the sample's motion and
//!   the sign of its acceleration (the thesis' exact branch), plus the damper's preload.
//!
//! Nothing here allocates per sample: costs accumulate through a sink.

use serde::{Deserialize, Serialize};

use super::data::{dwell_levels, is_levelled, same_level, Sample};
use crate::config::DamperConfig;
use crate::model::{DamperModel, Held};

/// Largest RK4 sub-step count per sample interval (a bound on a candidate's cost).
pub const MAX_SUBSTEPS: usize = 512;

/// How a damper is driven on the test machine: the parts of [`DamperConfig`] beside its model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Drive {
    /// Coil lag η [1/s] (0: the current follows the command).
    pub coil_lag_per_s: f64,
    /// Static force offset \[N\].
    pub preload_n: f64,
    /// Measured inertia: the machine measures F + m·ẍ \[kg\].
    pub inertia_kg: f64,
    /// Target of stiffness bound × sub-step (2 by default, within RK4's stability limit of
    /// 2.8 for the bound, which overestimates the rate; smaller is finer).
    pub step_factor: f64,
}

impl Drive {
    /// The drive of a damper file.
    pub fn of(d: &DamperConfig) -> Self {
        Drive {
            coil_lag_per_s: d.coil_lag_per_s,
            preload_n: d.test_machine.preload_n,
            inertia_kg: d.test_machine.inertia_kg,
            step_factor: 2.0,
        }
    }
}

/// The first sample where the model's states stopped being finite.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Diverged {
    pub index: usize,
    pub t: f64,
}

#[inline(always)]
fn branch(a: f64) -> f64 {
    if a > 0.0 {
        1.0
    } else if a < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// Drives `model` along the samples and hands `sink(k, force)` the predicted force of every
/// sample in order. Stops at the first non-finite state or force.
pub fn drive<F: FnMut(usize, f64)>(
    model: &DamperModel,
    d: &Drive,
    s: &[Sample],
    mut sink: F,
) -> Result<(), Diverged> {
    let stateful = model.internal_states() > 0;
    let eta = d.coil_lag_per_s;
    let mut h = Held::default();
    let mut start = 0;
    while start < s.len() {
        let id = s[start].test;
        let end = start + s[start..].iter().take_while(|x| x.test == id).count();
        let first = &s[start];
        // state: y, z (Bouc–Wen), u (filtered current)
        let mut y = [first.x, 0.0, first.current];
        for k in start..end {
            let x = &s[k];
            if k > start {
                let p = &s[k - 1];
                let dt = x.t - p.t;
                if stateful {
                    model.hold(y[2], &mut h);
                    let speed = p.v.abs().max(x.v.abs());
                    let rate = model.stiffness_bound(&h, speed) + eta;
                    let want = (rate * dt / d.step_factor).ceil();
                    let m = if want.is_finite() {
                        (want as usize).clamp(1, MAX_SUBSTEPS)
                    } else {
                        MAX_SUBSTEPS
                    };
                    rk4_interval(model, &mut h, eta, p, x, dt, m, &mut y);
                } else {
                    y[2] = lag_step(y[2], p.current, x.current, dt, eta);
                }
                if !(y[0].is_finite() && y[1].is_finite() && y[2].is_finite()) {
                    return Err(Diverged { index: k, t: x.t });
                }
            } else if eta == 0.0 {
                y[2] = x.current;
            }
            model.hold(y[2], &mut h);
            let f =
                model.force(&h, x.x, x.v, branch(x.a), &y[..2]) + d.preload_n + d.inertia_kg * x.a;
            if !f.is_finite() {
                return Err(Diverged { index: k, t: x.t });
            }
            sink(k, f);
        }
        start = end;
    }
    Ok(())
}

/// RK4 over one sample interval in `m` sub-steps, the motion and command linear in time.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn rk4_interval(
    model: &DamperModel,
    h: &mut Held,
    eta: f64,
    p: &Sample,
    x: &Sample,
    dt: f64,
    m: usize,
    y: &mut [f64; 3],
) {
    let step = dt / m as f64;
    let (dx, dv, di) = (x.x - p.x, x.v - p.v, x.current - p.current);
    let deriv = |f: f64, s: &[f64; 3], h: &mut Held| -> [f64; 3] {
        let (xx, vv, ic) = (p.x + f * dx, p.v + f * dv, p.current + f * di);
        let u = if eta > 0.0 { s[2] } else { ic };
        model.hold(u, h);
        let mut o = [0.0; 2];
        model.internal_derivatives(h, xx, vv, &s[..2], &mut o);
        [o[0], o[1], if eta > 0.0 { eta * (ic - s[2]) } else { 0.0 }]
    };
    let inv = 1.0 / m as f64;
    for j in 0..m {
        let f0 = j as f64 * inv;
        let fm = (j as f64 + 0.5) * inv;
        let f1 = (j as f64 + 1.0) * inv;
        let s0 = *y;
        let k1 = deriv(f0, &s0, h);
        let s1 = [
            s0[0] + 0.5 * step * k1[0],
            s0[1] + 0.5 * step * k1[1],
            s0[2] + 0.5 * step * k1[2],
        ];
        let k2 = deriv(fm, &s1, h);
        let s2 = [
            s0[0] + 0.5 * step * k2[0],
            s0[1] + 0.5 * step * k2[1],
            s0[2] + 0.5 * step * k2[2],
        ];
        let k3 = deriv(fm, &s2, h);
        let s3 = [
            s0[0] + step * k3[0],
            s0[1] + step * k3[1],
            s0[2] + step * k3[2],
        ];
        let k4 = deriv(f1, &s3, h);
        for i in 0..3 {
            y[i] = s0[i] + step / 6.0 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
        }
    }
    if eta == 0.0 {
        y[2] = x.current;
    }
}

/// Predicted force of every sample, or where the model diverged.
pub fn predict(model: &DamperModel, d: &Drive, s: &[Sample]) -> Result<Vec<f64>, Diverged> {
    let mut out = vec![0.0; s.len()];
    drive(model, d, s, |k, f| out[k] = f)?;
    Ok(out)
}

/// RMS error of the model on the samples \[N\] (the fits' cost), without storing forces.
pub fn rms_error(model: &DamperModel, d: &Drive, s: &[Sample]) -> Result<f64, Diverged> {
    let mut e2 = 0.0;
    drive(model, d, s, |k, f| {
        let r = s[k].force - f;
        e2 += r * r;
    })?;
    Ok((e2 / s.len().max(1) as f64).sqrt())
}

/// One interval of the coil lag u̇ = η (c − u) with the command c linear from `c0` to `c1`
/// over `dt`: exact, u(t) = c(t) − ċ/η + (u₀ − c₀ + ċ/η) e^(−ηt).
#[inline(always)]
fn lag_step(u: f64, c0: f64, c1: f64, dt: f64, eta: f64) -> f64 {
    if eta > 0.0 {
        let slope = (c1 - c0) / dt;
        c1 - slope / eta + (u - c0 + slope / eta) * libm::exp(-eta * dt)
    } else {
        c1
    }
}

/// The filtered current of every sample (the coil lag applied to the command), as the
/// static models see it in [`drive`].
pub fn filtered_currents(s: &[Sample], coil_lag_per_s: f64) -> Vec<f64> {
    let mut out = vec![0.0; s.len()];
    for k in 0..s.len() {
        out[k] = if k == 0 || s[k].test != s[k - 1].test {
            s[k].current
        } else {
            let (p, x) = (&s[k - 1], &s[k]);
            lag_step(out[k - 1], p.current, x.current, x.t - p.t, coil_lag_per_s)
        };
    }
    out
}

/// Error of one current level.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LevelError {
    pub current_a: f64,
    /// Samples at this level.
    #[serde(default)]
    pub samples: usize,
    pub rms_error_n: f64,
    pub max_error_n: f64,
    /// RMS error relative to the RMS measured force, %.
    pub rms_error_pct: f64,
    pub max_error_pct: f64,
}

/// How well predicted forces match a record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Score {
    pub samples: usize,
    pub rms_error_n: f64,
    pub max_error_n: f64,
    /// Coefficient of determination 1 − SS_res/SS_tot.
    pub r2: f64,
    /// Spencer et al.'s normalised errors: the error's RMS over the force's standard deviation,
    /// in time (E_t = √(1 − R²)), weighted by |ẋ| (E_x, over displacement) and by |ẍ| (E_v,
    /// over velocity).
    pub e_t: f64,
    pub e_x: f64,
    pub e_v: f64,
    /// Per current level: each level of a characterisation matrix, or the levels a varying
    /// command dwells at (samples within 2 % of the range of one).
    pub per_current: Vec<LevelError>,
    /// Samples of a varying command between its levels (the switching transients).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub between_levels: Option<LevelError>,
}

/// Scores predicted forces against the record.
pub fn score(s: &[Sample], pred: &[f64]) -> Score {
    let n = s.len().max(1) as f64;
    let err: Vec<f64> = pred.iter().zip(s).map(|(p, x)| x.force - p).collect();
    let mean_f = s.iter().map(|x| x.force).sum::<f64>() / n;
    let weighted = |w: &dyn Fn(&Sample) -> f64| {
        let (mut num, mut den) = (0.0, 0.0);
        for (x, e) in s.iter().zip(&err) {
            let wk = w(x);
            num += wk * e * e;
            den += wk * (x.force - mean_f).powi(2);
        }
        (num / den.max(1e-300)).sqrt()
    };
    let ss_res: f64 = err.iter().map(|e| e * e).sum();
    let ss_tot: f64 = s.iter().map(|x| (x.force - mean_f).powi(2)).sum();
    let levels = dwell_levels(s);
    let levelled = is_levelled(s);
    let hi = s.iter().map(|x| x.current).fold(0.0, f64::max);
    let member = |c: f64, l: f64| {
        if levelled {
            same_level(c, l)
        } else {
            (c - l).abs() <= 0.02 * hi.max(1e-9)
        }
    };
    let level_error = |current_a: f64, idx: &[usize]| {
        let m = idx.len().max(1) as f64;
        let rms = (idx.iter().map(|&k| err[k] * err[k]).sum::<f64>() / m).sqrt();
        let mx = idx.iter().map(|&k| err[k].abs()).fold(0.0, f64::max);
        let frms = (idx.iter().map(|&k| s[k].force * s[k].force).sum::<f64>() / m).sqrt();
        let fmax = idx.iter().map(|&k| s[k].force.abs()).fold(0.0, f64::max);
        LevelError {
            current_a,
            samples: idx.len(),
            rms_error_n: rms,
            max_error_n: mx,
            rms_error_pct: 100.0 * rms / frms.max(1e-12),
            max_error_pct: 100.0 * mx / fmax.max(1e-12),
        }
    };
    let mut per = Vec::new();
    let mut placed = vec![false; s.len()];
    for &l in &levels {
        let idx: Vec<usize> = (0..s.len())
            .filter(|&k| !placed[k] && member(s[k].current, l))
            .collect();
        for &k in &idx {
            placed[k] = true;
        }
        per.push(level_error(l, &idx));
    }
    let rest: Vec<usize> = (0..s.len()).filter(|&k| !placed[k]).collect();
    Score {
        samples: s.len(),
        rms_error_n: (ss_res / n).sqrt(),
        max_error_n: err.iter().map(|e| e.abs()).fold(0.0, f64::max),
        r2: 1.0 - ss_res / ss_tot.max(1e-300),
        e_t: (ss_res / ss_tot.max(1e-300)).sqrt(),
        e_x: weighted(&|x| x.v.abs()),
        e_v: weighted(&|x| x.a.abs()),
        per_current: per,
        between_levels: (!rest.is_empty()).then(|| {
            let mean = rest.iter().map(|&k| s[k].current).sum::<f64>() / rest.len() as f64;
            level_error(mean, &rest)
        }),
    }
}

/// Drives a damper file along a record and scores it.
pub fn score_damper(damper: &DamperConfig, s: &[Sample]) -> Result<(Score, Vec<f64>), Diverged> {
    let model = DamperModel::from(&damper.model);
    let pred = predict(&model, &Drive::of(damper), s)?;
    Ok((score(s, &pred), pred))
}
