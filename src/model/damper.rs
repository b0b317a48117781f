//! MR damper models behind one interface (spec §3): sixth-order polynomial with current-dependent
//! coefficients and ± acceleration branches, hard-point table, and Spencer's modified Bouc–Wen.
//!
//! Sign convention: the value returned is the damper's *resisting* force `F_mr`, which has the
//! sign of the relative velocity in post-yield; the force on the body is `−F_mr`.
//!
//! The simulator calls [`DamperModel::hold`] once per step (the current is held over the step)
//! and then [`DamperModel::force`] at every RK4 stage. Neither allocates.
//!
//! # References
//! - S.-B. Choi, S.-K. Lee, Y.-P. Park, "A hysteresis model for the field-dependent damping force
//!   of a magnetorheological damper", J. Sound Vib. 245(2) (2001) 375–383,
//!   doi:10.1006/jsvi.2000.3539.
//! - K. Hudha et al., hard-point (piecewise-linear) damper models, 2005.
//! - B. F. Spencer Jr., S. J. Dyke, M. K. Sain, J. D. Carlson, "Phenomenological model of a
//!   magnetorheological damper", ASCE J. Eng. Mech. 123(3) (1997) 230–238,
//!   doi:10.1061/(ASCE)0733-9399(1997)123:3(230).

use super::indices::upto;

/// Highest supported polynomial order + 1 (coefficients are kept in fixed arrays).
pub const MAX_COEFFS: usize = 11;

/// How the ± acceleration branch is chosen (spec §3.1.6). The simulator turns the mode into a
/// branch weight `w ∈ [−1, 1]` each step; the models only see `w`:
/// `F = ½(F_pos + F_neg) + ½ w (F_pos − F_neg)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BranchMode {
    /// `w = ±1` from the sign of the previous-step acceleration, kept inside a dead band [m/s²].
    Hard { dead_band: f64 },
    /// `w = tanh(a_prev / a_s)` with `a_s` [m/s²].
    Tanh { accel_scale: f64 },
    /// `w = 0`: hysteresis-free mean curve.
    Mean,
}

impl BranchMode {
    /// Next branch weight from the mount acceleration at the end of the step.
    #[inline(always)]
    pub fn weight(&self, acc: f64, previous: f64) -> f64 {
        match *self {
            BranchMode::Hard { dead_band } => {
                if acc > dead_band {
                    1.0
                } else if acc < -dead_band {
                    -1.0
                } else {
                    previous
                }
            }
            BranchMode::Tanh { accel_scale } => super::tanh::tanh(acc / accel_scale),
            BranchMode::Mean => 0.0,
        }
    }

    /// Branch weight at t = 0 (body at rest, zero acceleration).
    pub fn initial_weight(&self) -> f64 {
        match *self {
            // At rest the thesis form has no acceleration sign; start on the positive branch.
            BranchMode::Hard { .. } => 1.0,
            _ => 0.0,
        }
    }
}

/// Per-step precomputed data of one damper at its held coil current.
#[derive(Debug, Clone, Copy)]
pub struct Held {
    /// Held current \[A\].
    pub current: f64,
    /// Polynomial: mean-curve coefficients ½(a_i^pos + a_i^neg) at this current.
    pub mean: [f64; MAX_COEFFS],
    /// Polynomial: half-difference coefficients ½(a_i^pos − a_i^neg).
    pub diff: [f64; MAX_COEFFS],
    /// Post-yield slope of the linear tail at this current [N·s/m].
    pub c_post: f64,
    /// Hard point: lower current-row index and interpolation fraction.
    pub row: usize,
    pub frac: f64,
    /// Bouc–Wen: α, c0, c1 at this current (already scaled).
    pub bw: [f64; 3],
}

impl Default for Held {
    fn default() -> Self {
        Held {
            current: 0.0,
            mean: [0.0; MAX_COEFFS],
            diff: [0.0; MAX_COEFFS],
            c_post: 0.0,
            row: 0,
            frac: 0.0,
            bw: [0.0; 3],
        }
    }
}

/// Polynomial model `F = Σ a_i(I) vⁱ`, `a_i = b_i + c_i I` per branch, linear tail beyond ±v_lim.
#[derive(Debug, Clone, PartialEq)]
pub struct Polynomial {
    /// Number of coefficients (order + 1).
    pub n: usize,
    pub pos_b: [f64; MAX_COEFFS],
    pub pos_c: [f64; MAX_COEFFS],
    pub neg_b: [f64; MAX_COEFFS],
    pub neg_c: [f64; MAX_COEFFS],
    /// Validity limit of the polynomial [m/s].
    pub v_lim: f64,
    /// c_post(I) = c_post\[0\] + c_post\[1\]·I \[N·s/m\].
    pub c_post: [f64; 2],
    /// Branches are point-antisymmetric (F_neg(v) = −F_pos(−v)), so the mean curve is odd and
    /// the half difference even: both are evaluated in v² with half the work.
    pub antisymmetric: bool,
}

/// Hard-point table: force at grid velocities and currents, bilinear in (v, I).
#[derive(Debug, Clone, PartialEq)]
pub struct HardPoint {
    /// Ascending velocities [m/s].
    pub velocities: Vec<f64>,
    /// Ascending currents \[A\].
    pub currents: Vec<f64>,
    /// Positive-branch forces \[N\], one row per current, rows stored one after another
    /// (row r, velocity j at `r * velocities.len() + j`).
    pub pos: Vec<f64>,
    /// Negative-branch forces \[N\], laid out as `pos`.
    pub neg: Vec<f64>,
    /// c_post(I) for the linear tail beyond the grid [N·s/m].
    pub c_post: [f64; 2],
}

/// Spencer's modified Bouc–Wen model in SI units, with the force scale already applied.
///
/// ```text
/// F  = c1 ẏ + k1 x                      (accumulator preload k1·x0 dropped)
/// ż  = −γ|ẋ−ẏ| z |z|^(n−1) − β(ẋ−ẏ)|z|^n + A(ẋ−ẏ)
/// ẏ  = [α z + c0 ẋ + k0 (x − y)] / (c0 + c1)
/// α = αa + αb u,  c1 = c1a + c1b u,  c0 = c0a + c0b u,  u = volts_per_amp · I
/// ```
/// The internal states (y, z) live in the simulator's ODE state vector. The voltage filter of
/// Spencer's model is the simulator's coil lag.
#[derive(Debug, Clone, PartialEq)]
pub struct BoucWen {
    pub c0a: f64,
    pub c0b: f64,
    pub k0: f64,
    pub c1a: f64,
    pub c1b: f64,
    pub k1: f64,
    pub alpha_a: f64,
    pub alpha_b: f64,
    pub gamma: f64,
    pub beta: f64,
    pub a: f64,
    pub n: f64,
    pub volts_per_amp: f64,
    /// n(γ+|β|) z_max^(n−1), the z equation's rate per unit relative speed (see
    /// [`DamperModel::stiffness_bound`]).
    pub kz: f64,
}

/// The damper models, selected in config by `kind`.
#[derive(Debug, Clone, PartialEq)]
pub enum DamperModel {
    Polynomial(Polynomial),
    HardPoint(HardPoint),
    BoucWen(BoucWen),
}

/// Force parts of an antisymmetric polynomial of order ≤ 6 at velocity `v` clamped to `vc`:
/// the mean curve is odd (`m` = a1, a3, a5) and the half difference even (`d` = a0, a2, a4, a6).
/// One function, so the simulator's structure-of-arrays bank and [`DamperModel::force_parts`] agree to
/// the last bit.
#[inline(always)]
pub fn antisymmetric_parts(m: [f64; 3], d: [f64; 4], c_post: f64, v: f64, vc: f64) -> (f64, f64) {
    let v2 = vc * vc;
    let v4 = v2 * v2;
    let odd = vc * ((m[0] + v2 * m[1]) + v4 * m[2]) + c_post * (v - vc);
    let even = (d[0] + v2 * d[1]) + v4 * (d[2] + v2 * d[3]);
    (odd, even)
}

/// Polynomial value: Estrin's scheme for order ≤ 6 (shorter dependency chain than Horner, which
/// matters because four dampers are evaluated six times per step), Horner beyond.
#[inline(always)]
fn poly_eval(a: &[f64; MAX_COEFFS], n: usize, v: f64) -> f64 {
    if n <= 7 {
        // unused trailing coefficients are zero
        let v2 = v * v;
        let v4 = v2 * v2;
        let p01 = a[0] + a[1] * v;
        let p23 = a[2] + a[3] * v;
        let p45 = a[4] + a[5] * v;
        (p01 + v2 * p23) + v4 * (p45 + v2 * a[6])
    } else {
        horner(a, n, v)
    }
}

#[inline(always)]
fn horner(a: &[f64; MAX_COEFFS], n: usize, v: f64) -> f64 {
    let mut acc = 0.0;
    let mut i = n;
    while i > 0 {
        i -= 1;
        acc = acc * v + a[i];
    }
    acc
}

/// Linear interpolation in a sorted grid, with the index of the left node and the fraction.
#[inline]
fn locate(grid: &[f64], x: f64) -> (usize, f64) {
    let n = grid.len();
    if n < 2 || x <= grid[0] {
        return (0, 0.0);
    }
    if x >= grid[n - 1] {
        return (n - 2, 1.0);
    }
    // partition_point gives the first node > x; grids are short, binary search is plenty.
    let j = grid.partition_point(|&g| g <= x) - 1;
    (j, (x - grid[j]) / (grid[j + 1] - grid[j]))
}

impl HardPoint {
    /// Forces of both branches at velocity `v` with the held current row and fraction: one
    /// grid search serves both tables. Bilinear inside the grid (velocity first, then
    /// current); beyond it, the edge value plus the linear tail c_post (v − v_edge).
    #[inline(always)]
    fn branch_forces(&self, h: &Held, v: f64) -> (f64, f64) {
        let vs = &self.velocities;
        let n = vs.len();
        let (edge, outside) = if v > vs[n - 1] {
            (vs[n - 1], true)
        } else if v < vs[0] {
            (vs[0], true)
        } else {
            (v, false)
        };
        let (j, fv) = locate(vs, edge);
        let two_rows = self.currents.len() >= 2;
        let interp = |table: &[f64]| {
            let at = |r: usize| {
                let (a, b) = (table[r * n + j], table[r * n + j + 1]);
                a + fv * (b - a)
            };
            let lo = at(h.row);
            if two_rows {
                lo + h.frac * (at(h.row + 1) - lo)
            } else {
                lo
            }
        };
        let (fp, fneg) = (interp(&self.pos), interp(&self.neg));
        if outside {
            let tail = h.c_post * (v - edge);
            (fp + tail, fneg + tail)
        } else {
            (fp, fneg)
        }
    }
}

impl DamperModel {
    /// Number of internal ODE states per damper.
    pub fn internal_states(&self) -> usize {
        match self {
            DamperModel::BoucWen(_) => 2,
            _ => 0,
        }
    }

    /// Whether the model uses the acceleration branch weight at all.
    pub fn uses_branch(&self) -> bool {
        !matches!(self, DamperModel::BoucWen(_))
    }

    /// Precomputes everything that depends only on the held current.
    #[inline(always)]
    pub fn hold(&self, current: f64, out: &mut Held) {
        out.current = current;
        match self {
            DamperModel::Polynomial(p) => {
                for i in upto(p.n) {
                    let ap = p.pos_b[i] + p.pos_c[i] * current;
                    let an = p.neg_b[i] + p.neg_c[i] * current;
                    out.mean[i] = 0.5 * (ap + an);
                    out.diff[i] = 0.5 * (ap - an);
                }
                out.c_post = p.c_post[0] + p.c_post[1] * current;
            }
            DamperModel::HardPoint(h) => {
                let (row, frac) = locate(&h.currents, current);
                out.row = row;
                out.frac = frac;
                out.c_post = h.c_post[0] + h.c_post[1] * current;
            }
            DamperModel::BoucWen(b) => {
                let u = b.volts_per_amp * current;
                out.bw = [
                    b.alpha_a + b.alpha_b * u,
                    b.c0a + b.c0b * u,
                    b.c1a + b.c1b * u,
                ];
            }
        }
    }

    /// Damper force `F_mr` \[N\] at displacement `x` \[m\], velocity `v` \[m/s\] and branch weight `w`;
    /// `internal` holds the model's internal states (empty for the static models).
    #[inline(always)]
    pub fn force(&self, h: &Held, x: f64, v: f64, w: f64, internal: &[f64]) -> f64 {
        let (f0, f1) = self.force_parts(h, x, v, internal);
        f0 + w * f1
    }

    /// The force split as `F = f0 + w·f1`: mean curve and half branch difference (f1 = 0 for
    /// Bouc–Wen). The simulator reuses the parts when only `w` changes.
    #[inline(always)]
    pub fn force_parts(&self, h: &Held, x: f64, v: f64, internal: &[f64]) -> (f64, f64) {
        match self {
            DamperModel::Polynomial(p) => {
                // Beyond ±v_lim: F(sgn v·v_lim) + c_post (v − sgn v·v_lim), written branch-free.
                let vc = v.clamp(-p.v_lim, p.v_lim);
                if p.antisymmetric && p.n <= 7 {
                    let (m, d) = (&h.mean, &h.diff);
                    antisymmetric_parts(
                        [m[1], m[3], m[5]],
                        [d[0], d[2], d[4], d[6]],
                        h.c_post,
                        v,
                        vc,
                    )
                } else {
                    (
                        poly_eval(&h.mean, p.n, vc) + h.c_post * (v - vc),
                        poly_eval(&h.diff, p.n, vc),
                    )
                }
            }
            DamperModel::HardPoint(t) => {
                let (fp, fneg) = t.branch_forces(h, v);
                (0.5 * (fp + fneg), 0.5 * (fp - fneg))
            }
            DamperModel::BoucWen(b) => {
                let [alpha, c0, c1] = h.bw;
                let (y, z) = (internal[0], internal[1]);
                let yd = (alpha * z + c0 * v + b.k0 * (x - y)) / (c0 + c1);
                (c1 * yd + b.k1 * x, 0.0)
            }
        }
    }

    /// Time derivatives of the internal states (Bouc–Wen: ẏ, ż); no-op for static models.
    #[inline(always)]
    pub fn internal_derivatives(&self, h: &Held, x: f64, v: f64, internal: &[f64], d: &mut [f64]) {
        if let DamperModel::BoucWen(b) = self {
            let [alpha, c0, c1] = h.bw;
            let (y, z) = (internal[0], internal[1]);
            let yd = (alpha * z + c0 * v + b.k0 * (x - y)) / (c0 + c1);
            let r = v - yd;
            let az = z.abs();
            let zd = if b.n == 2.0 {
                -b.gamma * r.abs() * z * az - b.beta * r * z * z + b.a * r
            } else {
                -b.gamma * r.abs() * z * libm::pow(az, b.n - 1.0) - b.beta * r * libm::pow(az, b.n)
                    + b.a * r
            };
            d[0] = yd;
            d[1] = zd;
        }
    }

    /// An upper estimate of the stiffest local rate of the internal states \[1/s\] at the held
    /// current and relative speed `speed` \[m/s\] (0 for static models): the z equation's
    /// n(γ+|β|)|ẋ−ẏ| z_max^(n−1), with z_max = (A/(γ+|β|))^(1/n) and |ẋ−ẏ| ≤ 2|ẋ|, plus the
    /// ẏ equation's (αA + k0)/(c0 + c1). A fixed-step integrator keeps rate × step near 1.
    #[inline]
    pub fn stiffness_bound(&self, h: &Held, speed: f64) -> f64 {
        match self {
            DamperModel::BoucWen(b) => {
                let [alpha, c0, c1] = h.bw;
                b.kz * 2.0 * speed + (alpha.abs() * b.a + b.k0) / (c0 + c1)
            }
            _ => 0.0,
        }
    }

    /// Convenience: force at current `i` without a held workspace (used by tests and fitting).
    pub fn force_at(&self, i: f64, x: f64, v: f64, w: f64, internal: &[f64]) -> f64 {
        let mut h = Held::default();
        self.hold(i, &mut h);
        self.force(&h, x, v, w, internal)
    }

    /// Largest |F| the model can give at v = 0 on a branch, over [0, i_max]: the hysteresis
    /// offset that may do (tiny) active work (spec §6.3 #4).
    pub fn hysteresis_offset(&self, i_max: f64) -> f64 {
        if !self.uses_branch() {
            return 0.0;
        }
        let mut worst: f64 = 0.0;
        for k in 0..=20 {
            let i = i_max * k as f64 / 20.0;
            for w in [-1.0, 1.0] {
                worst = worst.max(self.force_at(i, 0.0, 0.0, w, &[]).abs());
            }
        }
        worst
    }
}
