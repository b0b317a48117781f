//! Balance logic (Rakheja and Sankar 1985; spec §4.6): a semi-active law on the transmitted
//! force. The damper helps isolate only while its force opposes the spring force, that is
//! while the mount displacement and velocity have opposite signs (z·ż < 0); otherwise it is
//! switched off.
//!
//! - On-off: I_max while z·ż < 0, else 0.
//! - Continuous: F_mr,d = −g·k·z while z·ż < 0 (then the force PI of §4.2), else no force.
//!   Since z·ż < 0, −g·k·z has the sign of ż, so the demand is always feasible: the damper
//!   cancels the fraction g of the spring force instead of adding to it.

use super::{Command, Signals};

/// Runtime balance-logic law.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Balance {
    /// Fraction g of the spring force the damper cancels (continuous form) [-].
    pub gain: f64,
    /// On-off form (coil at `i_max` or 0) instead of the continuous force demand.
    pub on_off: bool,
    /// Coil current of the on state \[A\].
    pub i_max: f64,
}

impl Balance {
    /// One control period.
    #[inline(always)]
    pub fn step(&self, s: &Signals) -> Command {
        let on = s.disp * s.vel < 0.0;
        if self.on_off {
            Command::Current(if on { self.i_max } else { 0.0 })
        } else {
            Command::Force(if on {
                -self.gain * s.stiffness * s.disp
            } else {
                0.0
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sig(disp: f64, vel: f64) -> Signals {
        Signals {
            acc: 0.0,
            vel,
            disp,
            stiffness: 20_000.0,
            speed_hz: 0.0,
        }
    }

    #[test]
    fn on_only_while_displacement_and_velocity_disagree() {
        let b = Balance {
            gain: 0.5,
            on_off: true,
            i_max: 1.5,
        };
        assert_eq!(b.step(&sig(1e-3, -0.01)), Command::Current(1.5));
        assert_eq!(b.step(&sig(-1e-3, 0.01)), Command::Current(1.5));
        assert_eq!(b.step(&sig(1e-3, 0.01)), Command::Current(0.0));
        assert_eq!(b.step(&sig(0.0, 0.01)), Command::Current(0.0));
    }

    #[test]
    fn continuous_demand_is_feasible_and_cancels_a_fraction_of_the_spring_force() {
        let b = Balance {
            gain: 0.5,
            on_off: false,
            i_max: 1.5,
        };
        // z = 1 mm moving back (ż < 0): spring force on the body −k z = −20 N; the damper
        // resists with F_mr,d = −10 N (sign of ż), i.e. +10 N on the body
        match b.step(&sig(1e-3, -0.01)) {
            Command::Force(f) => {
                assert!((f + 10.0).abs() < 1e-12, "{f}");
                assert!(f * -0.01 > 0.0, "feasible: F_mr,d·v > 0");
            }
            c => panic!("{c:?}"),
        }
        assert_eq!(b.step(&sig(1e-3, 0.01)), Command::Force(0.0));
    }
}
