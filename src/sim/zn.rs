//! Ziegler–Nichols second method (ultimate gain; thesis Table 4.4, spec §4.3) on the model the
//! spec describes: the passive rig with an ideal force actuator at every mount, driven by
//! P-only feedback of the mount acceleration with the one-step delay every controller here
//! has (F_d,i = −Kp·z̈_i(k−1), no semi-active clipping, no force loop).
//!
//! The caveat of spec §4.3 is the point of this module: in continuous time this loop is stable
//! for every Kp ≥ 0, so a finite critical gain appears only through the sampling delay, near
//! Kp ≈ M_eff, with a period of about two steps. ZN gains from it are artefacts of the sample
//! rate, not of the mount; GA tuning is the primary method. [`critical_gain`] says so by
//! returning the period it finds, and `None` when no gain up to the search limit destabilises
//! the loop.

use crate::model::Plant;

/// The ultimate gain and period, if the loop has them below the search limit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ultimate {
    /// Critical gain K_cr \[kg\].
    pub kcr: f64,
    /// Period of the sustained oscillation at K_cr \[s\].
    pub pcr: f64,
}

/// Ziegler–Nichols gains of one controller type (Ki = Kp/Ti, Kd = Kp·Td).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ZnGains {
    pub kp: f64,
    pub ki: f64,
    pub kd: f64,
}

/// The Ogata table (thesis Table 4.4): P, PI and PID gains from K_cr and P_cr.
pub fn zn_table(u: &Ultimate) -> [(&'static str, ZnGains); 3] {
    let p = ZnGains {
        kp: 0.5 * u.kcr,
        ki: 0.0,
        kd: 0.0,
    };
    let pi_kp = 0.45 * u.kcr;
    let pi = ZnGains {
        kp: pi_kp,
        ki: pi_kp / (u.pcr / 1.2),
        kd: 0.0,
    };
    let pid_kp = 0.6 * u.kcr;
    let pid = ZnGains {
        kp: pid_kp,
        ki: pid_kp / (0.5 * u.pcr),
        kd: pid_kp * 0.125 * u.pcr,
    };
    [("P", p), ("PI", pi), ("PID", pid)]
}

/// Growth of the P-loop response at gain `kp` over `steps` steps from a small initial
/// displacement of every DOF: the ratio of the largest |z̈_i| in the last tenth to that in
/// the first tenth, and the number of sign changes of the first mount's acceleration in the
/// second half.
fn response(plant: &Plant, dt: f64, kp: f64, steps: usize) -> (f64, usize) {
    let n = plant.mounts.len();
    let mut q = [1e-3, 1e-3, 1e-3];
    let mut qd = [0.0; 3];
    let mut acc = vec![0.0; n];
    let c = &plant.c_passive;
    let gen = |f: &[f64]| -> [f64; 3] {
        let mut g = [0.0; 3];
        for (m, fi) in plant.mounts.iter().zip(f) {
            g[0] += fi;
            g[1] += m.x * fi;
            g[2] += m.y * fi;
        }
        g
    };
    let (mut first, mut last) = (0.0_f64, 0.0_f64);
    let mut crossings = 0;
    let mut prev = 0.0;
    let tenth = (steps / 10).max(1);
    let mut f = vec![0.0; n];
    for k in 0..steps {
        for i in 0..n {
            f[i] = -kp * acc[i];
        }
        let g = gen(&f);
        // RK4 of the linear body with the actuator force held over the step
        let deriv = |q: &[f64; 3], qd: &[f64; 3]| plant.accelerations(c, q, qd, g);
        let a1 = deriv(&q, &qd);
        let add = |x: &[f64; 3], y: &[f64; 3], h: f64| {
            [x[0] + h * y[0], x[1] + h * y[1], x[2] + h * y[2]]
        };
        let (q2, v2) = (add(&q, &qd, 0.5 * dt), add(&qd, &a1, 0.5 * dt));
        let a2 = deriv(&q2, &v2);
        let (q3, v3) = (add(&q, &v2, 0.5 * dt), add(&qd, &a2, 0.5 * dt));
        let a3 = deriv(&q3, &v3);
        let (q4, v4) = (add(&q, &v3, dt), add(&qd, &a3, dt));
        let a4 = deriv(&q4, &v4);
        for r in 0..3 {
            q[r] += dt / 6.0 * (qd[r] + 2.0 * v2[r] + 2.0 * v3[r] + v4[r]);
            qd[r] += dt / 6.0 * (a1[r] + 2.0 * a2[r] + 2.0 * a3[r] + a4[r]);
        }
        let ab = plant.accelerations(c, &q, &qd, g);
        let mut peak = 0.0_f64;
        for (i, m) in plant.mounts.iter().enumerate() {
            acc[i] = ab[0] + m.x * ab[1] + m.y * ab[2];
            peak = peak.max(acc[i].abs());
        }
        if !peak.is_finite() || peak > 1e12 {
            return (f64::INFINITY, crossings);
        }
        if k < tenth {
            first = first.max(peak);
        }
        if k >= steps - tenth {
            last = last.max(peak);
        }
        if k >= steps / 2 {
            if acc[0] * prev < 0.0 {
                crossings += 1;
            }
            prev = acc[0];
        } else {
            prev = acc[0];
        }
    }
    (last / first.max(1e-300), crossings)
}

/// Searches Kp in (0, `k_max`] for the ultimate gain by bisection on "the response grows",
/// over a 1 s run at step `dt`. `None`: the loop is stable for every gain up to `k_max`.
pub fn critical_gain(plant: &Plant, dt: f64, k_max: f64) -> Option<Ultimate> {
    let steps = ((1.0 / dt).round() as usize).max(100);
    let grows = |kp: f64| response(plant, dt, kp, steps).0 > 1.0;
    if !grows(k_max) {
        return None;
    }
    let (mut lo, mut hi) = (0.0, k_max);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if grows(mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    let (_, crossings) = response(plant, dt, hi, steps);
    let half = (steps - steps / 2) as f64 * dt;
    let pcr = if crossings > 0 {
        2.0 * half / crossings as f64
    } else {
        f64::INFINITY
    };
    Some(Ultimate { kcr: hi, pcr })
}
