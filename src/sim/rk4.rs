//! Classical fixed-step fourth-order Runge–Kutta with caller-owned scratch (no allocation per
//! step).

use crate::model::indices::upto;

/// Scratch memory of one RK4 integrator for a state of fixed length.
#[derive(Debug, Clone)]
pub struct Rk4 {
    k: [Vec<f64>; 4],
    tmp: Vec<f64>,
}

/// Right-hand side of an ODE evaluated at RK4 stage `stage` (0..4).
///
/// Implemented for closures `FnMut(stage, x, dx)`; the simulator implements it on a struct
/// whose method is `#[inline(always)]`, because a closure call per stage was not inlined and
/// its split 8-byte stores then stalled the 16-byte loads of the stage update.
pub trait Derivatives {
    fn eval(&mut self, stage: usize, x: &[f64], dx: &mut [f64]);
}

impl<F: FnMut(usize, &[f64], &mut [f64])> Derivatives for F {
    #[inline(always)]
    fn eval(&mut self, stage: usize, x: &[f64], dx: &mut [f64]) {
        self(stage, x, dx)
    }
}

/// Stage-time offsets as fractions of the step: t, t+h/2, t+h/2, t+h.
pub const STAGE_FRACTIONS: [f64; 4] = [0.0, 0.5, 0.5, 1.0];

impl Rk4 {
    /// Scratch for states of length `n`.
    pub fn new(n: usize) -> Self {
        Rk4 {
            k: [vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]],
            tmp: vec![0.0; n],
        }
    }

    /// State length this scratch serves.
    pub fn len(&self) -> usize {
        self.tmp.len()
    }

    /// The stage buffers and the temporary, for [`step_with`].
    pub fn buffers(&mut self) -> (&mut [Vec<f64>; 4], &mut [f64]) {
        (&mut self.k, &mut self.tmp)
    }

    /// True for a zero-length state.
    pub fn is_empty(&self) -> bool {
        self.tmp.is_empty()
    }

    /// Advances `x` by one step `h`. `f(stage, x, dx)` writes ẋ at stage `stage` (0..4), whose
    /// time is `t + STAGE_FRACTIONS[stage]·h`.
    #[inline(always)]
    pub fn step(&mut self, x: &mut [f64], h: f64, f: impl Derivatives) {
        let [k1, k2, k3, k4] = &mut self.k;
        step_with(x, [k1, k2, k3, k4], &mut self.tmp, h, f);
    }
}

/// One RK4 step on caller-provided stage buffers (all of `x`'s length). Used directly by the
/// simulator with stack arrays when the state length is known at compile time, so the loops
/// unroll.
#[inline(always)]
pub fn step_with(
    x: &mut [f64],
    k: [&mut [f64]; 4],
    tmp: &mut [f64],
    h: f64,
    mut f: impl Derivatives,
) {
    let n = x.len();
    let [k1, k2, k3, k4] = k;
    let (k1, k2, k3, k4, tmp) = (
        &mut k1[..n],
        &mut k2[..n],
        &mut k3[..n],
        &mut k4[..n],
        &mut tmp[..n],
    );
    f.eval(0, x, k1);
    for i in upto(n) {
        tmp[i] = x[i] + 0.5 * h * k1[i];
    }
    f.eval(1, tmp, k2);
    for i in upto(n) {
        tmp[i] = x[i] + 0.5 * h * k2[i];
    }
    f.eval(2, tmp, k3);
    for i in upto(n) {
        tmp[i] = x[i] + h * k3[i];
    }
    f.eval(3, tmp, k4);
    let h6 = h / 6.0;
    for i in upto(n) {
        x[i] += h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
    }
}

#[cfg(test)]
// the exact solution uses std as an independent reference
#[allow(clippy::disallowed_methods)]
mod tests {
    use super::*;

    /// Damped forced oscillator x'' + 2ζω x' + ω² x = cos(Ωt) from a state on the exact
    /// solution; the global error at T must fall by 2⁴ per halving of h (order 4). Observed
    /// orders within [3.8, 4.2] pass; round-off is far below the errors at these steps.
    #[test]
    fn reaches_order_four_on_a_forced_oscillator() {
        let (w, z, om) = (6.0_f64, 0.1_f64, 2.5_f64);
        // particular solution A cos Ωt + B sin Ωt, plus a free decaying part from x(0) = 1, v(0) = 0
        let den = (w * w - om * om).powi(2) + (2.0 * z * w * om).powi(2);
        let a = (w * w - om * om) / den;
        let b = 2.0 * z * w * om / den;
        let wd = w * (1.0 - z * z).sqrt();
        let c1 = 1.0 - a;
        let c2 = (0.0 - b * om + z * w * c1) / wd;
        let exact = |t: f64| {
            (-z * w * t).exp() * (c1 * (wd * t).cos() + c2 * (wd * t).sin())
                + a * (om * t).cos()
                + b * (om * t).sin()
        };
        let run = |h: f64| {
            let mut x = [1.0, 0.0];
            let mut rk = Rk4::new(2);
            let n = (2.0 / h).round() as usize;
            for k in 0..n {
                let t = k as f64 * h;
                rk.step(&mut x, h, |s: usize, y: &[f64], dy: &mut [f64]| {
                    let ts = t + STAGE_FRACTIONS[s] * h;
                    dy[0] = y[1];
                    dy[1] = (om * ts).cos() - 2.0 * z * w * y[1] - w * w * y[0];
                });
            }
            (x[0] - exact(2.0)).abs()
        };
        let e1 = run(0.01);
        let e2 = run(0.005);
        let e3 = run(0.0025);
        for (ea, eb) in [(e1, e2), (e2, e3)] {
            let order = (ea / eb).log2();
            assert!((3.8..=4.2).contains(&order), "observed order {order}");
        }
    }
}
