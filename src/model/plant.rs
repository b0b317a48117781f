//! The 3-DOF rigid body (bounce z, pitch θ, roll φ) on vertical spring–dashpot mounts (spec §2).
//!
//! Physics only: no controllers, no integrator, no I/O. The hot-path method
//! [`Plant::accelerations`] allocates nothing.
//!
//! ```text
//! M q̈ + C q̇ + K q = g F_u(t) − Tᵀ f_mr        q = [z, θ, φ]ᵀ
//! K = Σ k_i t_i t_iᵀ,  C = Σ c_i t_i t_iᵀ,  t_i = [1, x_i, y_i]ᵀ,  M = diag(M_t, I_θ, I_φ)
//! ```
//!
//! # References
//! - M. Z. Sariman, *Modelling and Control of a Semi-Active MR Damper for Engine Mounting
//!   Systems*, MSc thesis, UTeM (symbols, layout).
//! - `shared/spec/model.md` §2 (equations, sign conventions) and §5 (default parameters).

use super::indices::upto;
use nalgebra::{Matrix3, Vector3};

use serde::{Deserialize, Serialize};

/// One passive mount as the simulator sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct Mount {
    /// Name used in traces and reports (`front`, `back`, ...).
    pub name: String,
    /// Position along x (forward) from the COG \[m\].
    pub x: f64,
    /// Position along y (left) from the COG \[m\].
    pub y: f64,
    /// Stiffness [N/m].
    pub k: f64,
    /// Viscous damping [N·s/m].
    pub c: f64,
}

/// The rigid body with its mounts, ready for the integrator.
///
/// Matrices are assembled once with nalgebra and then kept as plain arrays, because the hot
/// loop multiplies 3×3 blocks about 10⁵ times per scenario and wants no indirection.
#[derive(Debug, Clone)]
pub struct Plant {
    /// Passive mounts.
    pub mounts: Vec<Mount>,
    /// Moving mass M_t = M_e + M_u \[kg\].
    pub total_mass: f64,
    /// Diagonal of M⁻¹: [1/M_t, 1/I_θ, 1/I_φ].
    pub inv_mass: [f64; 3],
    /// Diagonal of M: [M_t, I_θ, I_φ].
    pub mass: [f64; 3],
    /// Stiffness matrix K (row-major).
    pub k: [[f64; 3]; 3],
    /// Damping matrix C with the rubber damping of every mount (passive rig).
    pub c_passive: [[f64; 3]; 3],
    /// Damping matrix used when MR dampers are fitted (zero when `replace_passive_damping`).
    pub c_semi_active: [[f64; 3]; 3],
    /// Unbalance location \[a, b\] from the COG \[m\].
    pub unbalance_offset: [f64; 2],
    /// M_u·e [kg·m].
    pub unbalance_moment: f64,
    /// Shaft height above the COG for the horizontal component \[m\] (0 = off).
    pub shaft_height: f64,
    /// Axis of the shaft (decides which moment the horizontal component produces).
    pub shaft_axis: ShaftAxis,
    /// K and both C matrices are diagonal (symmetric layouts): the hot loop skips the zeros.
    pub diagonal: bool,
}

/// The unbalance rotor as the plant sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Unbalance {
    /// Location \[a, b\] from the COG \[m\].
    pub offset: [f64; 2],
    /// M_u·e [kg·m].
    pub moment: f64,
    /// Shaft height above the COG for the horizontal component \[m\] (0 = off).
    pub shaft_height: f64,
    /// Axis of the shaft.
    pub shaft_axis: ShaftAxis,
}

/// Shaft axis of the unbalance rotor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ShaftAxis {
    #[default]
    X,
    Y,
}

impl Plant {
    /// Assembles the plant from its mounts, the diagonal of its mass matrix
    /// [M_t, I_θ, I_φ] and its unbalance; the rubber damping is left out of the semi-active
    /// damping matrix when `replace_passive_damping` (the dampers replace it).
    pub fn new(
        mounts: Vec<Mount>,
        mass: [f64; 3],
        unbalance: Unbalance,
        replace_passive_damping: bool,
    ) -> Self {
        let mut k = Matrix3::<f64>::zeros();
        let mut c = Matrix3::<f64>::zeros();
        for m in &mounts {
            let t = Vector3::new(1.0, m.x, m.y);
            k += m.k * t * t.transpose();
            c += m.c * t * t.transpose();
        }
        let total_mass = mass[0];
        let to_arr = |m: &Matrix3<f64>| {
            let mut a = [[0.0; 3]; 3];
            for (r, row) in a.iter_mut().enumerate() {
                for (col, v) in row.iter_mut().enumerate() {
                    *v = m[(r, col)];
                }
            }
            a
        };
        let c_passive = to_arr(&c);
        let k = to_arr(&k);
        let off_diag_zero =
            |m: &[[f64; 3]; 3]| (0..3).all(|r| (0..3).all(|col| r == col || m[r][col] == 0.0));
        let diagonal = off_diag_zero(&k) && off_diag_zero(&c_passive);
        Plant {
            diagonal,
            mounts,
            total_mass,
            inv_mass: [1.0 / mass[0], 1.0 / mass[1], 1.0 / mass[2]],
            mass,
            k,
            c_semi_active: if replace_passive_damping {
                [[0.0; 3]; 3]
            } else {
                c_passive
            },
            c_passive,
            unbalance_offset: unbalance.offset,
            unbalance_moment: unbalance.moment,
            shaft_height: unbalance.shaft_height,
            shaft_axis: unbalance.shaft_axis,
        }
    }

    /// Generalised excitation [F_z, M_θ, M_φ] from the vertical and horizontal unbalance force
    /// components (spec §2.3).
    #[inline]
    pub fn generalised_excitation(&self, f_vert: f64, f_horiz: f64) -> [f64; 3] {
        let [a, b] = self.unbalance_offset;
        let mut g = [f_vert, a * f_vert, b * f_vert];
        if self.shaft_height != 0.0 {
            match self.shaft_axis {
                ShaftAxis::X => g[2] += self.shaft_height * f_horiz,
                ShaftAxis::Y => g[1] += self.shaft_height * f_horiz,
            }
        }
        g
    }

    /// Body accelerations q̈ = M⁻¹ (gen − K q − C q̇), where `gen` already holds the excitation
    /// and −Tᵀ f_mr.
    #[inline(always)]
    pub fn accelerations(
        &self,
        c: &[[f64; 3]; 3],
        q: &[f64],
        qd: &[f64],
        gen: [f64; 3],
    ) -> [f64; 3] {
        let mut out = [0.0; 3];
        if self.diagonal {
            for r in upto(3) {
                out[r] = (gen[r] - self.k[r][r] * q[r] - c[r][r] * qd[r]) * self.inv_mass[r];
            }
            return out;
        }
        for r in upto(3) {
            let kr = &self.k[r];
            let cr = &c[r];
            let f = gen[r]
                - (kr[0] * q[0] + kr[1] * q[1] + kr[2] * q[2])
                - (cr[0] * qd[0] + cr[1] * qd[1] + cr[2] * qd[2]);
            out[r] = f * self.inv_mass[r];
        }
        out
    }

    /// Kinetic plus elastic energy of the body: ½ q̇ᵀ M q̇ + ½ qᵀ K q \[J\].
    pub fn stored_energy(&self, q: &[f64], qd: &[f64]) -> f64 {
        let mut e = 0.0;
        for r in upto(3) {
            e += 0.5 * self.mass[r] * qd[r] * qd[r];
            for col in upto(3) {
                e += 0.5 * q[r] * self.k[r][col] * q[col];
            }
        }
        e
    }

    /// Power dissipated by the rubber damping, q̇ᵀ C q̇ \[W\].
    pub fn dissipated_power(&self, c: &[[f64; 3]; 3], qd: &[f64]) -> f64 {
        let mut p = 0.0;
        for r in upto(3) {
            for col in upto(3) {
                p += qd[r] * c[r][col] * qd[col];
            }
        }
        p
    }
}

/// Unbalance excitation at constant speed or during a linear run-up (spec §2.3).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Excitation {
    /// M_u·e [kg·m].
    pub unbalance_moment: f64,
    /// Angular speed at t = 0 [rad/s].
    pub omega0: f64,
    /// Final angular speed of the run-up [rad/s] (equal to `omega0` at constant speed).
    pub omega1: f64,
    /// Duration of the linear ramp from `omega0` to `omega1` \[s\] (0 = constant speed).
    pub ramp_s: f64,
}

impl Excitation {
    /// Constant-speed excitation at `freq_hz`.
    pub fn constant(unbalance_moment: f64, freq_hz: f64) -> Self {
        let w = 2.0 * std::f64::consts::PI * freq_hz;
        Excitation {
            unbalance_moment,
            omega0: w,
            omega1: w,
            ramp_s: 0.0,
        }
    }

    /// True when the speed never changes, so the fast phase-rotation path may be used.
    pub fn is_constant(&self) -> bool {
        self.ramp_s <= 0.0 || self.omega0 == self.omega1
    }

    /// Shaft angle θ_u(t), speed ω(t) and angular acceleration ω̇(t).
    pub fn kinematics(&self, t: f64) -> (f64, f64, f64) {
        if self.is_constant() {
            return (self.omega0 * t, self.omega0, 0.0);
        }
        let alpha = (self.omega1 - self.omega0) / self.ramp_s;
        if t <= self.ramp_s {
            (
                self.omega0 * t + 0.5 * alpha * t * t,
                self.omega0 + alpha * t,
                alpha,
            )
        } else {
            let th_r = self.omega0 * self.ramp_s + 0.5 * alpha * self.ramp_s * self.ramp_s;
            (th_r + self.omega1 * (t - self.ramp_s), self.omega1, 0.0)
        }
    }

    /// Vertical and horizontal unbalance force components at time `t` \[N\]:
    /// `F_v = M_u e (ω² sin θ_u − ω̇ cos θ_u)`, `F_h = M_u e (ω² cos θ_u + ω̇ sin θ_u)`.
    pub fn force(&self, t: f64) -> (f64, f64) {
        let (th, w, wd) = self.kinematics(t);
        let (s, c) = libm::sincos(th);
        (
            self.unbalance_moment * (w * w * s - wd * c),
            self.unbalance_moment * (w * w * c + wd * s),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_up_is_continuous_at_ramp_end() {
        let e = Excitation {
            unbalance_moment: 0.02,
            omega0: 10.0,
            omega1: 60.0,
            ramp_s: 2.0,
        };
        let (a, wa, _) = e.kinematics(2.0 - 1e-9);
        let (b, wb, _) = e.kinematics(2.0 + 1e-9);
        assert!((a - b).abs() < 1e-6 && (wa - wb).abs() < 1e-6);
    }
}
