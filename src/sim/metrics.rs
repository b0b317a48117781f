//! Metrics of a run and the trace sinks that receive every step's signals.

use crate::model::indices::upto;
use serde::{Deserialize, Serialize};

use super::bank::{CHUNKS, LANES};
use super::MAX_DAMPERS;

/// Metrics of one run over the metric window.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Metrics {
    /// RMS of [z̈ (m/s²), θ̈ (rad/s²), φ̈ (rad/s²)].
    pub rms: [f64; 3],
    /// Peak |·| of the same.
    pub peak: [f64; 3],
    /// Mean coil current over dampers and samples \[A\].
    pub mean_current_a: f64,
    /// Largest coil current \[A\].
    pub max_current_a: f64,
    /// RMS of F_mr,d − F_mr over samples with a feasible force demand \[N\] (0 if none).
    pub force_tracking_rms_n: f64,
    /// Fraction of samples at which any |v_i| exceeds the damper model's validity limit.
    pub over_v_lim_fraction: f64,
    /// Number of samples in the window.
    pub samples: usize,
    /// RMS of the total force transmitted to the base, F_T = Σ_i F_T,i (spec §4.6) \[N\].
    pub transmitted_rms_n: f64,
    /// Peak |F_T| \[N\].
    pub transmitted_peak_n: f64,
    /// RMS of each mount's transmitted force F_T,i = k z_i + c ż_i + F_mr,i \[N\] (first
    /// `mounts` entries).
    pub mount_transmitted_rms_n: [f64; MAX_DAMPERS],
    /// Peak |F_T,i| per mount \[N\].
    pub mount_transmitted_peak_n: [f64; MAX_DAMPERS],
    /// Number of mounts.
    pub mounts: usize,
}

/// The optional metrics a batched run accumulates ([`Simulator::run_batch_for`]): RMS and
/// peak accelerations, the mean current and the v_lim fraction are always summed; the rest
/// only where a caller needs them. A metric left out reads 0.
///
/// [`Simulator::run_batch_for`]: crate::sim::Simulator::run_batch_for
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MetricSet {
    /// The transmitted force, total and per mount (RMS and peak).
    pub transmitted: bool,
    /// The force-tracking RMS error and the largest coil current.
    pub tracking: bool,
}

impl MetricSet {
    /// Every metric (what the scalar loop and every traced run compute).
    pub const ALL: MetricSet = MetricSet {
        transmitted: true,
        tracking: true,
    };
}

/// What the controller of each damper read at one control sample: the sensors' output (the
/// true signals with ideal sensors), the inputs of the control law.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlRead {
    /// Acceleration [m/s²] (the previous step's, as every controller sees it).
    pub acc: [f64; MAX_DAMPERS],
    /// Velocity [m/s].
    pub vel: [f64; MAX_DAMPERS],
    /// Displacement \[m\].
    pub disp: [f64; MAX_DAMPERS],
    /// The damper force the force loop read \[N\] (NaN where the law asked for a current).
    pub force: [f64; MAX_DAMPERS],
    /// The engine speed \[Hz\].
    pub speed_hz: f64,
}

impl Default for ControlRead {
    fn default() -> Self {
        ControlRead {
            acc: [0.0; MAX_DAMPERS],
            vel: [0.0; MAX_DAMPERS],
            disp: [0.0; MAX_DAMPERS],
            force: [f64::NAN; MAX_DAMPERS],
            speed_hz: 0.0,
        }
    }
}

/// Everything one integration step leaves for a trace. Per-damper slices have one entry per
/// damper, per-mount slices one per mount.
#[derive(Debug, Clone, Copy)]
pub struct TraceStep<'a> {
    /// Time at the end of the step \[s\].
    pub t: f64,
    /// Body state \[z, θ, φ, ż, θ̇, φ̇\] (the first six entries are read).
    pub x: &'a [f64],
    /// Body accelerations \[z̈, θ̈, φ̈\].
    pub acc: &'a [f64; 3],
    /// Per damper: relative velocity [m/s].
    pub v: &'a [f64],
    /// Per damper: damper force F_mr \[N\].
    pub f: &'a [f64],
    /// Per damper: coil current \[A\] (after the driver and the coil lag).
    pub i: &'a [f64],
    /// Per damper: the current the law commanded for this step \[A\], in \[0, I_max\].
    pub i_cmd: &'a [f64],
    /// Per damper: the damper force the law asked for, F_mr,d \[N\] (NaN when the command was
    /// a current).
    pub f_des: &'a [f64],
    /// Per mount: force transmitted to the base F_T,i \[N\] (spec §4.6).
    pub ft: &'a [f64],
    /// Total transmitted force F_T \[N\] (a single damper away from the mounts counts in the
    /// total only).
    pub ft_total: f64,
    /// What the controller read at the start of this step, when it ran (a control sample);
    /// `None` between samples, where the previous command is held.
    pub read: Option<&'a ControlRead>,
}

/// Receives every step's signals (for `--trace`, energy checks and plots).
pub trait TraceSink {
    /// Called once per step, at its end.
    fn record(&mut self, s: &TraceStep<'_>);
    /// False for a sink that ignores everything, so that the loop computes the transmitted
    /// force only where the metrics need it.
    const RECORDS: bool = true;
}

/// A sink that records nothing (compiled away).
pub struct NoTrace;
impl TraceSink for NoTrace {
    #[inline(always)]
    fn record(&mut self, _: &TraceStep<'_>) {}
    const RECORDS: bool = false;
}

/// A sink that keeps everything in memory (tests, plots).
#[derive(Debug, Default, Clone)]
pub struct MemoryTrace {
    pub t: Vec<f64>,
    pub x: Vec<[f64; 6]>,
    pub acc: Vec<[f64; 3]>,
    pub v: Vec<Vec<f64>>,
    pub f: Vec<Vec<f64>>,
    pub i: Vec<Vec<f64>>,
    /// Per damper commanded current \[A\].
    pub i_cmd: Vec<Vec<f64>>,
    pub f_des: Vec<Vec<f64>>,
    /// Per mount transmitted force F_T,i \[N\].
    pub ft: Vec<Vec<f64>>,
    /// Total transmitted force F_T \[N\].
    pub ft_total: Vec<f64>,
    /// What the controller read, on the steps that began with a control sample.
    pub read: Vec<Option<ControlRead>>,
}

impl TraceSink for MemoryTrace {
    fn record(&mut self, s: &TraceStep<'_>) {
        let x = s.x;
        self.ft.push(s.ft.to_vec());
        self.ft_total.push(s.ft_total);
        self.t.push(s.t);
        self.x.push([x[0], x[1], x[2], x[3], x[4], x[5]]);
        self.acc.push(*s.acc);
        self.v.push(s.v.to_vec());
        self.f.push(s.f.to_vec());
        self.i.push(s.i.to_vec());
        self.i_cmd.push(s.i_cmd.to_vec());
        self.f_des.push(s.f_des.to_vec());
        self.read.push(s.read.copied());
    }
}

#[derive(Default)]
pub(super) struct Accum {
    pub(super) ft_sq: f64,
    pub(super) ft_peak: f64,
    pub(super) ftm_sq: [f64; MAX_DAMPERS],
    pub(super) ftm_peak: [f64; MAX_DAMPERS],
    pub(super) sq: [f64; 3],
    pub(super) peak: [f64; 3],
    pub(super) n: usize,
    pub(super) i_sum: f64,
    pub(super) i_max: f64,
    pub(super) e_sq: f64,
    pub(super) e_n: usize,
    pub(super) over: usize,
}

impl Accum {
    #[inline(always)]
    pub(super) fn add(
        &mut self,
        a: &[f64; 3],
        i: &[f64],
        v: &[f64],
        f: &[f64],
        fd: &[f64],
        v_lim: f64,
    ) {
        for r in upto(3) {
            self.sq[r] += a[r] * a[r];
            self.peak[r] = self.peak[r].max(a[r].abs());
        }
        self.n += 1;
        let mut over = false;
        for d in upto(i.len()) {
            self.i_sum += i[d];
            self.i_max = self.i_max.max(i[d]);
            // NaN demand (current commands) fails this test, as intended
            if fd[d] * v[d] > 0.0 {
                let e = fd[d] - f[d];
                self.e_sq += e * e;
                self.e_n += 1;
            }
            over |= v[d].abs() > v_lim;
        }
        if over {
            self.over += 1;
        }
    }

    /// `per_mount` holds whole lanes of four (padding mounts are exact zeros).
    #[inline(always)]
    pub(super) fn add_transmitted(
        &mut self,
        total: f64,
        per_mount: &[f64; MAX_DAMPERS],
        nm: usize,
    ) {
        self.ft_sq += total * total;
        self.ft_peak = self.ft_peak.max(total.abs());
        for c in upto(nm.div_ceil(LANES).min(CHUNKS)) {
            for l in upto(LANES) {
                let j = c * LANES + l;
                let f = per_mount[j];
                self.ftm_sq[j] += f * f;
                self.ftm_peak[j] = self.ftm_peak[j].max(f.abs());
            }
        }
    }

    pub(super) fn finish(&self, nd: usize, nm: usize) -> Metrics {
        let n = self.n.max(1) as f64;
        let mut mount_rms = [0.0; MAX_DAMPERS];
        for j in upto(nm.min(MAX_DAMPERS)) {
            mount_rms[j] = (self.ftm_sq[j] / n).sqrt();
        }
        Metrics {
            transmitted_rms_n: (self.ft_sq / n).sqrt(),
            transmitted_peak_n: self.ft_peak,
            mount_transmitted_rms_n: mount_rms,
            mount_transmitted_peak_n: self.ftm_peak,
            mounts: nm,
            rms: [
                (self.sq[0] / n).sqrt(),
                (self.sq[1] / n).sqrt(),
                (self.sq[2] / n).sqrt(),
            ],
            peak: self.peak,
            mean_current_a: if nd == 0 {
                0.0
            } else {
                self.i_sum / (n * nd as f64)
            },
            max_current_a: self.i_max,
            force_tracking_rms_n: if self.e_n == 0 {
                0.0
            } else {
                (self.e_sq / self.e_n as f64).sqrt()
            },
            over_v_lim_fraction: self.over as f64 / n,
            samples: self.n,
        }
    }
}

/// Percent reduction `100 (passive − x) / passive` per DOF (0 where the passive value is 0).
pub fn reduction_pct(passive: &[f64; 3], x: &[f64; 3]) -> [f64; 3] {
    let mut r = [0.0; 3];
    for i in upto(3) {
        r[i] = if passive[i] != 0.0 {
            100.0 * (passive[i] - x[i]) / passive[i]
        } else {
            0.0
        };
    }
    r
}
