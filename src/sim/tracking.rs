//! Force-tracking bench (spec §4.2, after thesis Fig. 5.6): one damper driven at a prescribed
//! velocity, the PI asked to follow a desired force waveform.

use crate::control::ForcePi;
use crate::model::indices::upto;
use crate::model::{BranchMode, DamperModel, Held};

/// Desired-force waveform, in phase with the velocity.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Waveform {
    Sine,
    /// |ramp| restarting each half-cycle, with the sign of the velocity.
    SawTooth,
    Square,
}

/// Result of one tracking run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackingResult {
    /// RMS of F_des − F over the window \[N\].
    pub rms_error_n: f64,
    /// RMS of F_des over the window \[N\].
    pub rms_desired_n: f64,
}

/// Runs the bench: v = v_amp sin(2π f t), F_des = amp·shape(t), step order as the rig's.
#[allow(clippy::too_many_arguments)]
pub fn track(
    damper: &DamperModel,
    branch: BranchMode,
    pi: ForcePi,
    coil_rate: f64,
    waveform: Waveform,
    v_amp: f64,
    freq_hz: f64,
    f_amp: f64,
    dt: f64,
    duration: f64,
    window: [f64; 2],
) -> TrackingResult {
    let w = 2.0 * std::f64::consts::PI * freq_hz;
    let vel = |t: f64| v_amp * libm::sin(w * t);
    let accel = |t: f64| v_amp * w * libm::cos(w * t);
    let disp = |t: f64| v_amp / w * (1.0 - libm::cos(w * t));
    let desired = |t: f64| {
        let s = libm::sin(w * t);
        match waveform {
            Waveform::Sine => f_amp * s,
            Waveform::Square => f_amp * s.signum(),
            Waveform::SawTooth => {
                let half = 0.5 / freq_hz;
                f_amp * s.signum() * ((t % half) / half)
            }
        }
    };
    let steps = (duration / dt).round() as usize;
    let (n0, n1) = (
        (window[0] / dt).round() as usize,
        (window[1] / dt).round() as usize,
    );
    let mut held = Held::default();
    let (mut current, mut integ, mut f_meas, mut bw) = (0.0, 0.0, 0.0, branch.initial_weight());
    // Bouc–Wen internal states follow the prescribed displacement (explicit RK4 sub-steps)
    let mut internal = [0.0_f64; 2];
    let (mut e2, mut d2, mut n) = (0.0, 0.0, 0usize);
    let lag = (coil_rate * dt).min(1.0);
    for k in upto(steps) {
        let t = k as f64 * dt;
        let i_cmd = pi.step(&mut integ, desired(t), f_meas, vel(t), dt);
        current = if coil_rate > 0.0 {
            current + lag * (i_cmd - current)
        } else {
            i_cmd
        };
        damper.hold(current, &mut held);
        if damper.internal_states() > 0 {
            let f = |tt: f64, y: &[f64; 2]| {
                let mut d = [0.0; 2];
                damper.internal_derivatives(&held, disp(tt), vel(tt), y, &mut d);
                d
            };
            let k1 = f(t, &internal);
            let y2 = [
                internal[0] + 0.5 * dt * k1[0],
                internal[1] + 0.5 * dt * k1[1],
            ];
            let k2 = f(t + 0.5 * dt, &y2);
            let y3 = [
                internal[0] + 0.5 * dt * k2[0],
                internal[1] + 0.5 * dt * k2[1],
            ];
            let k3 = f(t + 0.5 * dt, &y3);
            let y4 = [internal[0] + dt * k3[0], internal[1] + dt * k3[1]];
            let k4 = f(t + dt, &y4);
            for j in upto(2) {
                internal[j] += dt / 6.0 * (k1[j] + 2.0 * (k2[j] + k3[j]) + k4[j]);
            }
        }
        let t1 = t + dt;
        bw = branch.weight(accel(t1), bw);
        f_meas = damper.force(&held, disp(t1), vel(t1), bw, &internal);
        if k + 1 > n0 && k < n1 {
            let fd = desired(t1);
            e2 += (fd - f_meas).powi(2);
            d2 += fd * fd;
            n += 1;
        }
    }
    let n = n.max(1) as f64;
    TrackingResult {
        rms_error_n: (e2 / n).sqrt(),
        rms_desired_n: (d2 / n).sqrt(),
    }
}
