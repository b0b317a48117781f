//! Envelope-scheduled controller (spec §4.6): a first-order envelope of one mount signal
//! picks the coil current (or a skyhook gain) from a piecewise-linear schedule. The envelope
//! tells the controller where the engine is in its speed band without knowing the speed:
//! large mount accelerations mean resonance (damp hard), small ones the isolation range
//! (stay soft).
//!
//! ```text
//! e += (dt/τ)·(|s| − e)          once per control period, from e = 0 (spec §4.6)
//! p  = clamp(p, e − h/2, e + h/2) with a hysteresis band h > 0 (a play operator), else p = e
//! y  = schedule(p)               linear between breakpoints, held beyond the ends
//! current output:  I_cmd = y  [A]        skyhook output:  F_mr,d = y·ż  [N]
//! ```
//! Equal neighbouring breakpoints make a step: below the breakpoint the left value holds, at
//! and above it the right one.
//!
//! With `input = Speed` the envelope follows the engine speed (an ECU signal), and the schedule
//! is a speed schedule. An envelope of the response itself can latch: the response depends on
//! the current the schedule picks, so the schedule can have two self-consistent states at one
//! speed (soft and shaking, or stiff and calm), and which one it holds depends on where the
//! engine came from. No filter or band on that envelope removes the second state; only an
//! input the controller does not shape (the speed) does. See docs/limitations.md.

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
    /// The engine speed \[Hz\].
    Speed,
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
    /// Hysteresis band h of the play operator, in the input's unit (0 = none).
    pub hysteresis: f64,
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

    /// One control period: advances the envelope `env` and the play operator's output
    /// `play`, then commands.
    #[inline(always)]
    pub fn step(&self, env: &mut f64, play: &mut f64, s: &Signals, dt: f64) -> Command {
        let u = match self.input {
            EnvelopeInput::Accel => s.acc.abs(),
            EnvelopeInput::Velocity => s.vel.abs(),
            EnvelopeInput::Displacement => s.disp.abs(),
            EnvelopeInput::Speed => s.speed_hz.abs(),
        };
        // an explicit Euler step; τ < dt would overshoot, so the gain stops at 1
        *env += (dt / self.tau).min(1.0) * (u - *env);
        let read = if self.hysteresis > 0.0 {
            let h = 0.5 * self.hysteresis;
            // max/min, not clamp: a NaN envelope must not panic
            *play = play.max(*env - h).min(*env + h);
            *play
        } else {
            *env
        };
        let y = self.schedule(read);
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
            hysteresis: 0.0,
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
            speed_hz: 0.0,
        };
        let mut p = 0.0;
        s.step(&mut e, &mut p, &sig, 1e-4);
        assert_eq!(e, (1e-4 / 0.05) * 2.0);
        for _ in 0..100_000 {
            s.step(&mut e, &mut p, &sig, 1e-4);
        }
        assert!((e - 2.0).abs() < 1e-12);
    }

    #[test]
    fn speed_schedule_with_hysteresis_switches_up_late_and_down_late() {
        // a step from 1.5 A to 0 A at 10 Hz with a 2 Hz band: up at 11 Hz, down at 9 Hz
        let mut s = sched(&[10.0, 10.0], &[1.5, 0.0]);
        s.input = EnvelopeInput::Speed;
        s.tau = 1e-6; // the envelope follows the speed at once
        s.hysteresis = 2.0;
        let (mut e, mut p) = (0.0, 0.0);
        let at = |f: f64, e: &mut f64, p: &mut f64| {
            let sig = Signals {
                acc: 0.0,
                vel: 0.0,
                disp: 0.0,
                stiffness: 0.0,
                speed_hz: f,
            };
            match s.step(e, p, &sig, 1e-4) {
                Command::Current(i) => i,
                Command::Force(_) => unreachable!("current output"),
            }
        };
        assert_eq!(at(10.5, &mut e, &mut p), 1.5, "rising, inside the band");
        assert_eq!(at(11.1, &mut e, &mut p), 0.0, "rising, past b + h/2");
        assert_eq!(at(9.5, &mut e, &mut p), 0.0, "falling, inside the band");
        assert_eq!(at(8.9, &mut e, &mut p), 1.5, "falling, past b − h/2");
    }
}
