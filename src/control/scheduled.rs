//! Envelope-scheduled controller (spec §4.6): a first-order envelope of one mount signal
//! picks the coil current (or a skyhook gain) from a piecewise-linear schedule. The envelope
//! tells the controller where the engine is in its speed band without knowing the speed:
//! large mount accelerations mean resonance (damp hard), small ones the isolation range
//! (stay soft).
//!
//! ```text
//! e += (dt/τ)·(|s| − e)          once per control period, from e = 0 (spec §4.6)
//! y  = schedule(e)               linear between breakpoints, held beyond the ends
//! current output:  I_cmd = y  [A]        skyhook output:  F_mr,d = y·ż  [N]
//! ```
//! Equal neighbouring breakpoints make a step: below the breakpoint the left value holds, at
//! and above it the right one.

use super::{Command, Signals};

/// Most breakpoints of a schedule.
pub const MAX_BREAKPOINTS: usize = 8;

/// Which mount signal the envelope follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EnvelopeInput {
    /// |z̈_i| [m/s²] (the previous step's, as every controller sees it).
    Accel,
    /// |ż_i| [m/s].
    Velocity,
    /// |z_i| \[m\].
    Displacement,
}

/// What the schedule's values are.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScheduleOutput {
    /// A coil current \[A\], sent straight to the coil (clamped to \[0, I_max\]).
    Current,
    /// A skyhook coefficient [N·s/m]: the force PI tracks F_mr,d = y·ż.
    Skyhook,
}

/// Runtime scheduled controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scheduled {
    pub input: EnvelopeInput,
    pub output: ScheduleOutput,
    /// Envelope time constant τ \[s\].
    pub tau: f64,
    /// Number of breakpoints in use.
    pub n: usize,
    /// Breakpoints (non-decreasing) in the input's unit.
    pub breakpoints: [f64; MAX_BREAKPOINTS],
    /// Schedule values at the breakpoints.
    pub values: [f64; MAX_BREAKPOINTS],
}

impl Scheduled {
    /// Schedule value at envelope `e`.
    #[inline(always)]
    pub fn schedule(&self, e: f64) -> f64 {
        let n = self.n.clamp(1, MAX_BREAKPOINTS);
        let (b, y) = (&self.breakpoints, &self.values);
        if e <= b[0] {
            return y[0];
        }
        for k in 0..n - 1 {
            if e < b[k + 1] {
                // b[k] < e < b[k+1], so the segment has positive width
                return y[k] + (y[k + 1] - y[k]) * ((e - b[k]) / (b[k + 1] - b[k]));
            }
        }
        y[n - 1]
    }

    /// One control period: advances the envelope `env`, then commands.
    #[inline(always)]
    pub fn step(&self, env: &mut f64, s: &Signals, dt: f64) -> Command {
        let u = match self.input {
            EnvelopeInput::Accel => s.acc.abs(),
            EnvelopeInput::Velocity => s.vel.abs(),
            EnvelopeInput::Displacement => s.disp.abs(),
        };
        // an explicit Euler step; τ < dt would overshoot, so the gain stops at 1
        *env += (dt / self.tau).min(1.0) * (u - *env);
        let y = self.schedule(*env);
        match self.output {
            ScheduleOutput::Current => Command::Current(y),
            ScheduleOutput::Skyhook => Command::Force(y * s.vel),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sched(bp: &[f64], y: &[f64]) -> Scheduled {
        let mut s = Scheduled {
            input: EnvelopeInput::Accel,
            output: ScheduleOutput::Current,
            tau: 0.05,
            n: bp.len(),
            breakpoints: [0.0; MAX_BREAKPOINTS],
            values: [0.0; MAX_BREAKPOINTS],
        };
        s.breakpoints[..bp.len()].copy_from_slice(bp);
        s.values[..y.len()].copy_from_slice(y);
        s
    }

    #[test]
    fn schedule_interpolates_and_holds_beyond_the_ends() {
        let s = sched(&[1.0, 3.0], &[1.5, 0.5]);
        assert_eq!(s.schedule(0.0), 1.5);
        assert_eq!(s.schedule(2.0), 1.0);
        assert_eq!(s.schedule(9.0), 0.5);
    }

    #[test]
    fn equal_breakpoints_make_the_spec_oracle_step() {
        // spec §4.6: I_max while the envelope is below 1 m/s², else 0
        let s = sched(&[1.0, 1.0], &[1.5, 0.0]);
        assert_eq!(s.schedule(0.999), 1.5);
        assert_eq!(s.schedule(1.001), 0.0);
    }

    #[test]
    fn envelope_follows_the_spec_update() {
        let s = sched(&[1.0], &[1.0]);
        let mut e = 0.0;
        let sig = Signals {
            acc: -2.0,
            vel: 0.0,
            disp: 0.0,
            stiffness: 0.0,
        };
        s.step(&mut e, &sig, 1e-4);
        assert_eq!(e, (1e-4 / 0.05) * 2.0);
        for _ in 0..100_000 {
            s.step(&mut e, &sig, 1e-4);
        }
        assert!((e - 2.0).abs() < 1e-12);
    }
}
