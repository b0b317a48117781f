//! Inner force-tracking PI: desired damper force → coil current (spec §4.2).
//!
//! ```text
//! if F_mr,d · v > 0:                      (feasible: a damper can only resist motion)
//!     e = sgn(v)(F_mr,d − F_mr,meas);  ∫e += e·dt;  I = Kp_f e + Ki_f ∫e
//!     clip I to [0, I_max]; when clipped above undo this step's integration; keep ∫e ≥ 0
//! else:
//!     I = 0;  ∫e = 0
//! ```

/// Gains and limits of the force loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForcePi {
    /// Kp_f [A/N].
    pub kp: f64,
    /// Ki_f [A/(N·s)].
    pub ki: f64,
    /// I_max \[A\].
    pub i_max: f64,
}

impl ForcePi {
    /// One control period: returns the commanded current; `integral` is the loop's state.
    #[inline(always)]
    pub fn step(&self, integral: &mut f64, f_des: f64, f_meas: f64, v: f64, dt: f64) -> f64 {
        if f_des * v > 0.0 {
            let e = v.signum() * (f_des - f_meas);
            *integral += e * dt;
            let mut i = self.kp * e + self.ki * *integral;
            if i > self.i_max {
                *integral -= e * dt;
                i = self.i_max;
            } else if i < 0.0 {
                i = 0.0;
            }
            if *integral < 0.0 {
                *integral = 0.0;
            }
            i
        } else {
            *integral = 0.0;
            0.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn infeasible_demand_gives_zero_current_and_resets() {
        let pi = ForcePi {
            kp: 0.005,
            ki: 5.0,
            i_max: 1.5,
        };
        let mut s = 0.3;
        assert_eq!(pi.step(&mut s, -10.0, 0.0, 0.1, 1e-4), 0.0);
        assert_eq!(s, 0.0);
    }

    #[test]
    fn current_stays_in_range_and_integral_non_negative() {
        let pi = ForcePi {
            kp: 0.005,
            ki: 5.0,
            i_max: 1.5,
        };
        let mut s = 0.0;
        for k in 0..10_000 {
            let f_des = 1e4 * libm::sin((k as f64) * 0.01);
            let i = pi.step(&mut s, f_des, 0.0, 0.1, 1e-4);
            assert!((0.0..=1.5).contains(&i));
            assert!(s >= 0.0);
        }
    }
}
