//! Outer loop: mount acceleration and velocity → desired damper force or a direct current.
//!
//! PID on `e = 0 − z̈_i` (spec §4.3): `F_d = Kp e + Ki ∫e dt + Kd ḋ`, where `∫e = −ż_i` from rest
//! makes Ki a skyhook coefficient, and the derivative is filtered with τ_d. The force asked
//! of the damper is `F_mr,d = −F_d` (the damper resists; the body feels −F_mr).

use crate::control::{Balance, FuzzyScheduler, Scheduled, Signals};

/// What the outer loop asks of one damper for the next control period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// Drive the coil at this current \[A\] (baselines, on-off skyhook).
    Current(f64),
    /// Track this damper force F_mr,d \[N\] with the force PI.
    Force(f64),
}

/// Runtime form of an outer controller. `Copy`, so a simulator can hold it by value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Outer {
    /// No MR damper at all (the passive mount).
    Passive,
    /// Fixed coil current \[A\].
    Current(f64),
    Pid {
        kp: f64,
        ki: f64,
        kd: f64,
        tau_d: f64,
        /// 1/τ_leak of the integrator [1/s] (0 = pure integrator).
        leak: f64,
        /// Anti-windup clamp of the integrator [m/s] (∞ = none).
        limit: f64,
        /// Washout time constant of the acceleration input \[s\] (0 = none).
        washout: f64,
    },
    FuzzyPid {
        sched: FuzzyScheduler,
        kd: f64,
        tau_d: f64,
        /// 1/τ_leak of the integrator [1/s] (0 = pure integrator).
        leak: f64,
        /// Anti-windup clamp of the integrator [m/s] (∞ = none).
        limit: f64,
        /// Washout time constant of the acceleration input \[s\] (0 = none).
        washout: f64,
        /// Schedule on envelopes of |z̈| and |ż| with this time constant \[s\] (0 = signed
        /// inputs).
        envelope_tau: f64,
        /// Run on the engine-order estimates of ż and z̈ ([`Outer::engine_order`]) with this
        /// fit's time constant \[s\] (0 = the sensors' signals).
        order_tau: f64,
    },
    Skyhook {
        c_sky: f64,
        on_off: bool,
        i_max: f64,
    },
    Balance(Balance),
    Scheduled(Scheduled),
}

/// Per-damper state of the outer loop.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct OuterState {
    /// ∫e dt [m/s].
    pub integral: f64,
    /// Filtered de/dt [m/s³].
    pub deriv: f64,
    /// Previous error [m/s²].
    pub e_prev: f64,
    /// Envelope of the scheduled controller's input, or of |z̈| for an envelope fuzzy PID.
    pub env: f64,
    /// Envelope of |ż| for an envelope fuzzy PID.
    pub env2: f64,
    /// The washout's previous input and output [m/s²].
    pub wash_in: f64,
    pub wash_out: f64,
    /// The engine-order estimator's phase \[rad\] and in-phase and quadrature parts [m/s].
    pub phase: f64,
    pub order_i: f64,
    pub order_q: f64,
}

impl Outer {
    /// True for the passive rig (no damper forces, no damper states).
    pub fn is_passive(&self) -> bool {
        matches!(self, Outer::Passive)
    }

    /// One control period from the mount's signals (acceleration held from the previous step).
    #[inline(always)]
    pub fn step(&self, st: &mut OuterState, s: &Signals, dt: f64) -> Command {
        let (acc, vel) = (s.acc, s.vel);
        match self {
            Outer::Passive => Command::Current(0.0),
            Outer::Current(i) => Command::Current(*i),
            Outer::Pid {
                kp,
                ki,
                kd,
                tau_d,
                leak,
                limit,
                washout,
            } => {
                let e = -Self::wash(st, acc, dt, *washout);
                let d = Self::advance(st, e, dt, *tau_d, *leak, *limit);
                Command::Force(-(kp * e + ki * st.integral + kd * d))
            }
            Outer::FuzzyPid {
                sched,
                kd,
                tau_d,
                envelope_tau,
                leak,
                limit,
                washout,
                order_tau,
            } => {
                let (acc, vel) = if *order_tau > 0.0 {
                    Self::engine_order(st, vel, s.speed_hz, dt, *order_tau)
                } else {
                    (acc, vel)
                };
                let acc = Self::wash(st, acc, dt, *washout);
                let e = -acc;
                let d = Self::advance(st, e, dt, *tau_d, *leak, *limit);
                let (kp, ki) = if *envelope_tau > 0.0 {
                    let k = (dt / envelope_tau).min(1.0);
                    st.env += k * (acc.abs() - st.env);
                    st.env2 += k * (vel.abs() - st.env2);
                    sched.schedule(st.env, st.env2)
                } else {
                    sched.schedule(acc, vel)
                };
                Command::Force(-(kp * e + ki * st.integral + kd * d))
            }
            Outer::Skyhook {
                c_sky,
                on_off,
                i_max,
            } => {
                if *on_off {
                    // v_abs · v_rel > 0 with v_abs = v_rel on a rigid base.
                    Command::Current(if vel * vel > 0.0 { *i_max } else { 0.0 })
                } else {
                    Command::Force(c_sky * vel)
                }
            }
            Outer::Balance(b) => b.step(s),
            Outer::Scheduled(c) => c.step(&mut st.env, &mut st.env2, s, dt),
        }
    }

    /// The engine-order component of the mount velocity and its derivative, (z̈̂, ż̂): the
    /// phase θ integrates the reported engine speed, and the in-phase and quadrature parts
    /// I, Q follow an LMS fit of ż̂ = I cos θ + Q sin θ to ż (an adaptive notch) with time
    /// constant τ; z̈̂ = ω (Q cos θ − I sin θ). A constant offset or a harmonic of ż leaves
    /// the fit's error, and moves I and Q only by a ripple at a multiple of ω, which the
    /// slow fit attenuates.
    #[inline(always)]
    pub fn engine_order(
        st: &mut OuterState,
        vel: f64,
        speed_hz: f64,
        dt: f64,
        tau: f64,
    ) -> (f64, f64) {
        let (w, sn, cs) = Self::order_phase(&mut st.phase, speed_hz, dt);
        Self::order_fit(
            &mut st.order_i,
            &mut st.order_q,
            vel,
            dt / (tau + dt),
            w,
            sn,
            cs,
        )
    }

    /// The estimator's phase step, θ += ω dt wrapped to [−π, π]: returns ω, sin θ and cos θ.
    #[inline(always)]
    pub fn order_phase(phase: &mut f64, speed_hz: f64, dt: f64) -> (f64, f64, f64) {
        let two_pi = 2.0 * std::f64::consts::PI;
        let w = two_pi * speed_hz;
        *phase += w * dt;
        *phase -= two_pi * libm::round(*phase / two_pi);
        let (sn, cs) = libm::sincos(*phase);
        (w, sn, cs)
    }

    /// One step of the estimator's LMS fit with gain `k` = dt/(τ + dt) at the phase's sine and
    /// cosine: updates I and Q and returns (z̈̂, ż̂). The error, not ż itself, is
    /// demodulated, so the fitted part leaves no ripple at 2ω.
    #[inline(always)]
    pub fn order_fit(
        i: &mut f64,
        q: &mut f64,
        vel: f64,
        k: f64,
        w: f64,
        sn: f64,
        cs: f64,
    ) -> (f64, f64) {
        let e = vel - (*i * cs + *q * sn);
        *i += 2.0 * k * e * cs;
        *q += 2.0 * k * e * sn;
        (w * (*q * cs - *i * sn), *i * cs + *q * sn)
    }

    /// The washout of the acceleration input, y_k = a·(y_{k−1} + x_k − x_{k−1}) with
    /// a = τ/(τ + dt), from rest; τ = 0 passes the input through.
    #[inline(always)]
    pub fn wash(st: &mut OuterState, acc: f64, dt: f64, tau: f64) -> f64 {
        if tau > 0.0 {
            let a = tau / (tau + dt);
            st.wash_out = a * (st.wash_out + acc - st.wash_in);
            st.wash_in = acc;
            st.wash_out
        } else {
            acc
        }
    }

    /// The integrator (with its leak and anti-windup clamp; a leak of 0 and an infinite
    /// clamp leave the pure integrator's bits) and the filtered derivative.
    #[inline(always)]
    fn advance(st: &mut OuterState, e: f64, dt: f64, tau_d: f64, leak: f64, limit: f64) -> f64 {
        st.integral += e * dt - leak * st.integral * dt;
        st.integral = st.integral.clamp(-limit, limit);
        st.deriv += dt / (tau_d + dt) * ((e - st.e_prev) / dt - st.deriv);
        st.e_prev = e;
        st.deriv
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pid_integral_is_minus_velocity_so_ki_is_skyhook() {
        // constant acceleration a from rest: ∫e dt = −a t = −v
        let c = Outer::Pid {
            kp: 0.0,
            ki: 100.0,
            kd: 0.0,
            tau_d: 1e-3,
            leak: 0.0,
            limit: f64::INFINITY,
            washout: 0.0,
        };
        let mut st = OuterState::default();
        let mut cmd = Command::Current(0.0);
        for _ in 0..1000 {
            let s = Signals {
                acc: 2.0,
                vel: 0.0,
                disp: 0.0,
                stiffness: 0.0,
                speed_hz: 0.0,
            };
            cmd = c.step(&mut st, &s, 1e-3);
        }
        // v = 2 m/s after 1 s; F_mr,d = −F_d = −Ki·∫e = Ki·v = 200 N
        match cmd {
            Command::Force(f) => assert!((f - 200.0).abs() < 1e-9, "{f}"),
            _ => panic!("pid asks for force"),
        }
    }

    /// A velocity of 10 mm/s at 7 Hz with a 50 µm/s offset and a 5 % third harmonic: after
    /// 1 s the estimates are within 2 % of the fundamental and its derivative.
    #[test]
    fn the_engine_order_estimator_recovers_the_fundamental_past_an_offset() {
        let (f, dt, tau) = (7.0, 1e-3, 0.05);
        let w = 2.0 * std::f64::consts::PI * f;
        let mut st = OuterState::default();
        let mut worst: f64 = 0.0;
        for k in 0..3000 {
            let t = k as f64 * dt;
            // the phase the estimator integrates is w·(t + dt) at step k
            let tt = t + dt;
            let vel = 0.01 * libm::cos(w * tt + 0.7) + 5e-5 + 0.0005 * libm::sin(3.0 * w * tt);
            let (a, v) = Outer::engine_order(&mut st, vel, f, dt, tau);
            if t > 1.0 {
                let v_true = 0.01 * libm::cos(w * tt + 0.7);
                let a_true = -0.01 * w * libm::sin(w * tt + 0.7);
                worst = worst
                    .max((v - v_true).abs() / 0.01)
                    .max((a - a_true).abs() / (0.01 * w));
            }
        }
        assert!(worst < 0.02, "{worst}");
    }
}
