//! The batched step loop: up to L candidates of one simulator shape and one scenario advanced
//! in lockstep, one candidate per lane.
//!
//! Candidates of a tuning run share the rig and the excitation and differ only in their
//! controller gains, so a batch holds one copy of everything shared (the excitation's
//! `sin`/`cos`, the mount geometry, the damper's coefficient lines) and one lane per candidate
//! of everything else (state, RK4 stages, controller and force-loop states, currents, branch
//! weights, metric sums). Every per-lane value lives in a `[f64; L]`, and every operation on it
//! is the scalar loop's operation written as `for l in upto(L)` (the indices `0..L`), calling
//! the same `#[inline]` kernels ([`antisymmetric_parts`],
//! [`Plant::accelerations`](crate::model::Plant::accelerations), the branch weight, the tanh
//! kernel). The compiler turns those loops into packed instructions, L wide; it cannot change
//! their results, because it never reorders or fuses floating-point operations (no FMA, no
//! fast-math). **So each lane computes exactly the scalar path's bits**, whatever its position
//! in the batch and whatever the other lanes hold; the tests in `tests/it/batch.rs` check it
//! bit for bit, metrics and traces.
//!
//! Branches become per-lane work. The PID, the fuzzy PID (its rule lookup included,
//! `sim/fuzzy_lanes.rs`) and the force PI are written with selects and packed; other laws,
//! and batches that mix laws, step each lane through the scalar law (its branches then only
//! ever see one candidate). The velocity clamp and the accumulators' conditions are selects,
//! and a lane that diverges is masked: its error is kept, its state is zeroed so the
//! arithmetic stays benign, and the batch ends when every lane has ended.
//!
//! The compiler decides how the lane loops pack, and small changes can undo it: an
//! `f64::clamp` (whose `min ≤ max` assertion kept its loop scalar) or a damper loop it could
//! unroll (it then packed the PID across the four dampers with gathers) each cost a tenth to a
//! fifth of the step. The damper loop of the laws is hidden from it
//! ([`std::hint::black_box`]), and `cargo bench --bench population` and `tools/c_lanes.sh`
//! are the guards (docs/benchmarks.md).
//!
//! On the tuning path a batch sums only the metrics the score reads ([`MetricSet`]) and reads
//! the excitation's step-end `sincos` from a table made once per scenario ([`DriveTable`]).
//!
//! The batch width is chosen at run time: 16 lanes where the CPU has AVX-512F (two 512-bit
//! registers of doubles per value; a batch of at most 8 runs in an 8-lane copy, one register),
//! 8 with AVX2 (two 256-bit registers), otherwise 4 (the baseline instruction set); see
//! [`batch_width`]. 16 lanes share the per-step work of a batch (the excitation, the control
//! clock, the loop) between twice as many candidates, and measured 7–10 % faster per candidate
//! than 8 (docs/benchmarks.md); on AVX2, 16 lanes measured slower than 8. AVX2 runs 8 lanes
//! rather than 4 because with 4 the compiler unrolled the lane loops completely and packed few
//! of them (2 323 scalar against 688 packed arithmetic instructions in that copy); with 8 it
//! vectorises them (678 against 2 519), and a candidate-scenario takes about half the time.
//! Shapes outside this loop (hard-point and Bouc–Wen dampers, a single damper, mount counts
//! other than four, internal damper states) keep the scalar loop: [`Simulator::batchable`].

use super::bank::BankLines;
use super::fuzzy_lanes::{SchedCache, SchedLanes};
use super::metrics::{Accum, MetricSet};
use super::rk4;
use super::sensing::{ControlClock, Sensors, ACC, DISP, FORCE, SPEED, VEL};
use super::{
    ControlRead, Diverged, DivergenceReason, Drive, DriveTable, Metrics, NoTrace, Scenario,
    Simulator, TraceSink, TraceStep, MAX_DAMPERS,
};
use crate::control::{Command, ForcePi, FuzzyScheduler, Outer, OuterState, Signals};
use crate::model::damper::antisymmetric_parts;
use crate::model::indices::upto;
use crate::model::tanh::tanh_lanes;
use crate::model::BranchMode;

/// Dampers (and mounts) of the batched shape.
const D: usize = 4;

/// One value per damper and lane.
type PerDamper<const L: usize> = [[f64; L]; D];

/// What differs between the lanes of a batch: the outer control law and the force loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LaneParams {
    pub outer: Outer,
    pub force_pi: ForcePi,
}

/// What a batch reads besides its lanes: the optional metrics to sum and the scenario's
/// shared excitation table.
#[derive(Clone, Copy)]
struct Shared<'a> {
    needs: MetricSet,
    drive: Option<&'a DriveTable>,
}

/// One run's outcome, as [`Simulator::run`] returns it.
pub type RunResult = Result<Metrics, Diverged>;

/// Instruction-set copies of the batched loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Isa {
    /// 16 lanes (two registers per value), or 8 for a batch of at most 8, compiled for
    /// AVX-512F (+DQ, VL).
    Avx512,
    /// 8 lanes (two registers per value), compiled for AVX2.
    Avx2,
    /// 4 lanes on the baseline instruction set of the target.
    Baseline,
}

impl Isa {
    /// The best copy this CPU runs.
    pub fn detect() -> Isa {
        [Isa::Avx512, Isa::Avx2]
            .into_iter()
            .find(|i| i.available())
            .unwrap_or(Isa::Baseline)
    }

    /// True when this CPU can run the copy.
    pub fn available(self) -> bool {
        match self {
            Isa::Baseline => true,
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => std::is_x86_feature_detected!("avx2"),
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => {
                std::is_x86_feature_detected!("avx512f")
                    && std::is_x86_feature_detected!("avx512dq")
                    && std::is_x86_feature_detected!("avx512vl")
            }
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// Lanes of this copy: the most candidates one batch holds (the AVX-512 copy also runs
    /// batches of up to 8 in 8 lanes).
    pub fn lanes(self) -> usize {
        match self {
            Isa::Avx512 => 16,
            Isa::Avx2 => 8,
            Isa::Baseline => 4,
        }
    }
}

/// Candidates per batch on this CPU (16 with AVX-512, 8 with AVX2, else 4).
pub fn batch_width() -> usize {
    Isa::detect().lanes()
}

/// Per-lane coefficients of the four dampers at their held currents (the lane form of the
/// scalar loop's bank).
#[derive(Clone, Copy)]
struct LaneBank<const L: usize> {
    v_lim: f64,
    m1: [[f64; L]; D],
    m3: [[f64; L]; D],
    m5: [[f64; L]; D],
    d0: [[f64; L]; D],
    d2: [[f64; L]; D],
    d4: [[f64; L]; D],
    d6: [[f64; L]; D],
    c_post: [[f64; L]; D],
}

impl<const L: usize> LaneBank<L> {
    /// The scalar bank's load, lane by lane. That load takes a_i = b_i + c_i I on each branch
    /// and then the half sum (odd powers) or half difference (even powers) of the two; on an
    /// antisymmetric polynomial (the only one batched) the negative branch's line is the
    /// positive one's, negated for even powers (the same operations on negated constants, and
    /// IEEE rounding is symmetric), so each half sum or difference is ½(2a_i) = a_i exactly
    /// ([`LaneBank::exact`] rules out the overflow that could break this). So a_i alone is
    /// loaded: the same bits in two operations instead of six.
    #[inline(always)]
    fn load(&mut self, k: &BankLines, current: &[[f64; L]; D]) {
        for d in upto(D) {
            for l in upto(L) {
                let i = current[d][l];
                let a = |j: usize| k.pos_b[j] + k.pos_c[j] * i;
                self.m1[d][l] = a(1);
                self.m3[d][l] = a(3);
                self.m5[d][l] = a(5);
                self.d0[d][l] = a(0);
                self.d2[d][l] = a(2);
                self.d4[d][l] = a(4);
                self.d6[d][l] = a(6);
                self.c_post[d][l] = k.c_post[0] + k.c_post[1] * i;
            }
        }
    }

    /// True when the lines are those of an antisymmetric polynomial and 2a_i cannot overflow
    /// for any current in \[0, `i_max`\], so that [`LaneBank::load`] gives the scalar bank's bits.
    fn exact(k: &BankLines, i_max: f64) -> bool {
        (0..7).all(|j| {
            let s = if j % 2 == 0 { -1.0 } else { 1.0 };
            k.neg_b[j] == s * k.pos_b[j]
                && k.neg_c[j] == s * k.pos_c[j]
                && k.pos_b[j].abs() + k.pos_c[j].abs() * i_max.abs() < 1e300
        })
    }
}

/// The metric sums of every lane (the lane form of the scalar loop's accumulator).
struct LaneAccum<const L: usize> {
    sq: [[f64; L]; 3],
    peak: [[f64; L]; 3],
    i_sum: [f64; L],
    i_max: [f64; L],
    e_sq: [f64; L],
    e_n: [u32; L],
    over: [u32; L],
    ft_sq: [f64; L],
    ft_peak: [f64; L],
    ftm_sq: [[f64; L]; D],
    ftm_peak: [[f64; L]; D],
    n: usize,
}

impl<const L: usize> LaneAccum<L> {
    fn new() -> Self {
        LaneAccum {
            sq: [[0.0; L]; 3],
            peak: [[0.0; L]; 3],
            i_sum: [0.0; L],
            i_max: [0.0; L],
            e_sq: [0.0; L],
            e_n: [0; L],
            over: [0; L],
            ft_sq: [0.0; L],
            ft_peak: [0.0; L],
            ftm_sq: [[0.0; L]; D],
            ftm_peak: [[0.0; L]; D],
            n: 0,
        }
    }

    /// The scalar accumulator's `add` and `add_transmitted`, lane by lane.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn add(
        &mut self,
        a: &[[f64; L]; 3],
        i: &[[f64; L]; D],
        v: &[[f64; L]; D],
        f: &[[f64; L]; D],
        fd: &[[f64; L]; D],
        v_lim: f64,
        ft_total: &[f64; L],
        ft: &[[f64; L]; D],
        needs: MetricSet,
    ) {
        for r in upto(3) {
            for l in upto(L) {
                self.sq[r][l] += a[r][l] * a[r][l];
                self.peak[r][l] = self.peak[r][l].max(a[r][l].abs());
            }
        }
        self.n += 1;
        let mut over = [false; L];
        for d in upto(D) {
            for l in upto(L) {
                self.i_sum[l] += i[d][l];
                over[l] |= v[d][l].abs() > v_lim;
            }
        }
        for l in upto(L) {
            self.over[l] += over[l] as u32;
        }
        if needs.tracking {
            for d in upto(D) {
                for l in upto(L) {
                    self.i_max[l] = self.i_max[l].max(i[d][l]);
                    let feasible = fd[d][l] * v[d][l] > 0.0;
                    let e = fd[d][l] - f[d][l];
                    // adding +0 leaves the sum's bits alone (it is never −0)
                    self.e_sq[l] += if feasible { e * e } else { 0.0 };
                    self.e_n[l] += feasible as u32;
                }
            }
        }
        if needs.transmitted {
            for l in upto(L) {
                self.ft_sq[l] += ft_total[l] * ft_total[l];
                self.ft_peak[l] = self.ft_peak[l].max(ft_total[l].abs());
            }
            for j in upto(D) {
                for l in upto(L) {
                    self.ftm_sq[j][l] += ft[j][l] * ft[j][l];
                    self.ftm_peak[j][l] = self.ftm_peak[j][l].max(ft[j][l].abs());
                }
            }
        }
    }

    /// Lane `l`'s sums as the scalar accumulator, whose `finish` makes the metrics.
    fn lane(&self, l: usize) -> Accum {
        let mut a = Accum {
            n: self.n,
            i_sum: self.i_sum[l],
            i_max: self.i_max[l],
            e_sq: self.e_sq[l],
            e_n: self.e_n[l] as usize,
            over: self.over[l] as usize,
            ft_sq: self.ft_sq[l],
            ft_peak: self.ft_peak[l],
            ..Accum::default()
        };
        for r in upto(3) {
            a.sq[r] = self.sq[r][l];
            a.peak[r] = self.peak[r][l];
        }
        for j in upto(D) {
            a.ftm_sq[j] = self.ftm_sq[j][l];
            a.ftm_peak[j] = self.ftm_peak[j][l];
        }
        a
    }
}

/// The right-hand side at one RK4 stage over all lanes, for [`rk4::step_with`] on the
/// flattened lane state (the stage update is element-wise, so any layout serves).
struct BatchRhs<'a, const L: usize> {
    sim: &'a Simulator,
    gens: &'a [[f64; 3]; 3],
    bank: &'a LaneBank<L>,
    w: &'a PerDamper<L>,
}

impl<const L: usize> rk4::Derivatives for BatchRhs<'_, L> {
    #[inline(always)]
    fn eval(&mut self, stage: usize, x: &[f64], dx: &mut [f64]) {
        let g = self.gens[stage.div_ceil(2)];
        let (x, _) = x.as_chunks::<L>();
        let (dx, _) = dx.as_chunks_mut::<L>();
        self.sim.rhs_lanes(x, g, self.bank, self.w, dx, None);
    }
}

/// The outer-loop state of one damper in every lane, as structure of arrays.
#[derive(Clone, Copy)]
struct PidLanes<const L: usize> {
    integral: [f64; L],
    deriv: [f64; L],
    e_prev: [f64; L],
    env: [f64; L],
    env2: [f64; L],
    wash_in: [f64; L],
    wash_out: [f64; L],
    /// The engine-order estimator's phase (the same in every lane: it integrates the
    /// reported engine speed only) and its in-phase and quadrature parts.
    phase: f64,
    order_i: [f64; L],
    order_q: [f64; L],
    /// The fuzzy PID's packed rule lookup: the centres and rules of each lane's active pairs.
    sched: SchedCache<L>,
}

impl<const L: usize> Default for PidLanes<L> {
    fn default() -> Self {
        PidLanes {
            integral: [0.0; L],
            deriv: [0.0; L],
            e_prev: [0.0; L],
            env: [0.0; L],
            env2: [0.0; L],
            wash_in: [0.0; L],
            wash_out: [0.0; L],
            phase: 0.0,
            order_i: [0.0; L],
            order_q: [0.0; L],
            sched: SchedCache::default(),
        }
    }
}

/// The washout of [`Outer::wash`] in every lane: `a` = τ/(τ + dt) where `on`, the input
/// passed through elsewhere (the scalar expressions, so the same bits).
#[inline(always)]
fn wash<const L: usize>(
    st: &mut PidLanes<L>,
    acc: &[f64; L],
    a: &[f64; L],
    on: &[bool; L],
) -> [f64; L] {
    if !on.contains(&true) {
        return *acc;
    }
    let mut out = *acc;
    for l in upto(L) {
        if on[l] {
            st.wash_out[l] = a[l] * (st.wash_out[l] + acc[l] - st.wash_in[l]);
            st.wash_in[l] = acc[l];
            out[l] = st.wash_out[l];
        }
    }
    out
}

/// How a batch steps its control laws: packed across lanes when every lane runs a PID or
/// every lane a fuzzy PID, otherwise lane by lane through [`Outer::step`] (skyhook, balance
/// and the schedulers: lane by lane they measured within 0–17 % of the packed PID's step,
/// docs/benchmarks.md).
enum Law<const L: usize> {
    Pid(PidGains<L>),
    Fuzzy(FuzzyGains<L>),
    Generic,
}

/// PID gains per lane; `alpha` = dt/(τ_d + dt), the scalar law's expression, evaluated once.
struct PidGains<const L: usize> {
    kp: [f64; L],
    ki: [f64; L],
    kd: [f64; L],
    alpha: [f64; L],
    leak: [f64; L],
    limit: [f64; L],
    wash_a: [f64; L],
    washed: [bool; L],
}

/// Fuzzy-PID settings per lane; `k_env` = min(dt/τ_env, 1) for the lanes on envelopes.
struct FuzzyGains<const L: usize> {
    sched: [FuzzyScheduler; L],
    /// The same schedulers packed for a lookup across lanes, where their shapes allow it.
    packed: Option<SchedLanes<L>>,
    kd: [f64; L],
    alpha: [f64; L],
    leak: [f64; L],
    limit: [f64; L],
    wash_a: [f64; L],
    washed: [bool; L],
    envelope: [bool; L],
    k_env: [f64; L],
    any_envelope: bool,
    /// The lanes on engine-order inputs, their fit's dt/(τ + dt), and whether any lane is.
    order: [bool; L],
    k_order: [f64; L],
    any_order: bool,
}

impl<const L: usize> Law<L> {
    fn of(params: &[LaneParams; L], dt: f64) -> Law<L> {
        let limit = |p: &LaneParams| match p.outer {
            Outer::Pid { limit, .. } | Outer::FuzzyPid { limit, .. } => limit,
            _ => 0.0,
        };
        // the packed integrator's clamp needs −limit ≤ limit (validated; else the scalar
        // law, which asserts it)
        if !params.iter().all(|p| -limit(p) <= limit(p)) {
            return Law::Generic;
        }
        if params.iter().all(|p| matches!(p.outer, Outer::Pid { .. })) {
            let mut g = PidGains {
                kp: [0.0; L],
                ki: [0.0; L],
                kd: [0.0; L],
                alpha: [0.0; L],
                leak: [0.0; L],
                limit: [0.0; L],
                wash_a: [0.0; L],
                washed: [false; L],
            };
            for (l, p) in params.iter().enumerate() {
                if let Outer::Pid {
                    kp,
                    ki,
                    kd,
                    tau_d,
                    leak,
                    limit,
                    washout,
                } = p.outer
                {
                    (g.kp[l], g.ki[l], g.kd[l]) = (kp, ki, kd);
                    g.alpha[l] = dt / (tau_d + dt);
                    g.leak[l] = leak;
                    g.limit[l] = limit;
                    g.washed[l] = washout > 0.0;
                    g.wash_a[l] = washout / (washout + dt);
                }
            }
            return Law::Pid(g);
        }
        if params
            .iter()
            .all(|p| matches!(p.outer, Outer::FuzzyPid { .. }))
        {
            let sched = std::array::from_fn(|l| match params[l].outer {
                Outer::FuzzyPid { sched, .. } => sched,
                _ => unreachable!("checked above"),
            });
            let mut g = FuzzyGains {
                sched,
                packed: SchedLanes::of(&sched),
                kd: [0.0; L],
                alpha: [0.0; L],
                leak: [0.0; L],
                limit: [0.0; L],
                wash_a: [0.0; L],
                washed: [false; L],
                envelope: [false; L],
                k_env: [0.0; L],
                any_envelope: false,
                order: [false; L],
                k_order: [0.0; L],
                any_order: false,
            };
            for (l, p) in params.iter().enumerate() {
                if let Outer::FuzzyPid {
                    kd,
                    tau_d,
                    envelope_tau,
                    leak,
                    limit,
                    washout,
                    order_tau,
                    ..
                } = p.outer
                {
                    g.order[l] = order_tau > 0.0;
                    g.k_order[l] = dt / (order_tau + dt);
                    g.kd[l] = kd;
                    g.leak[l] = leak;
                    g.limit[l] = limit;
                    g.washed[l] = washout > 0.0;
                    g.wash_a[l] = washout / (washout + dt);
                    g.alpha[l] = dt / (tau_d + dt);
                    g.envelope[l] = envelope_tau > 0.0;
                    if g.envelope[l] {
                        g.k_env[l] = (dt / envelope_tau).min(1.0);
                    }
                }
            }
            g.any_order = g.order.iter().any(|&o| o);
            g.any_envelope = g.envelope.iter().any(|&o| o);
            return Law::Fuzzy(g);
        }
        Law::Generic
    }
}

/// `x.clamp(lo, hi)` without its `lo ≤ hi` assertion, whose panic branch kept the lane
/// loops around it from packing: the same two comparisons in the same order, so the same
/// result (NaN included) wherever the assertion holds. Callers' bounds hold it: the
/// integrator limit and the slew rate are validated positive, and a lane whose limit is not
/// takes the scalar law ([`Law::of`]).
#[inline(always)]
pub(super) fn clamp(x: f64, lo: f64, hi: f64) -> f64 {
    let x = if x < lo { lo } else { x };
    if x > hi {
        hi
    } else {
        x
    }
}

/// The integrator and filtered derivative of [`Outer::step`]'s PID, lane by lane (the same
/// expressions, so the same bits).
#[inline(always)]
fn advance<const L: usize>(
    st: &mut PidLanes<L>,
    e: &[f64; L],
    dt: f64,
    alpha: &[f64; L],
    leak: &[f64; L],
    limit: &[f64; L],
) {
    for l in upto(L) {
        st.integral[l] += e[l] * dt - leak[l] * st.integral[l] * dt;
        st.integral[l] = clamp(st.integral[l], -limit[l], limit[l]);
        st.deriv[l] += alpha[l] * ((e[l] - st.e_prev[l]) / dt - st.deriv[l]);
    }
    st.e_prev = *e;
}

impl<const L: usize> PidGains<L> {
    /// One control period of [`Outer::step`]'s PID in every lane: the force demands.
    #[inline(always)]
    fn step(&self, st: &mut PidLanes<L>, acc: &[f64; L], dt: f64, f_des: &mut [f64; L]) {
        let acc = wash(st, acc, &self.wash_a, &self.washed);
        let e: [f64; L] = std::array::from_fn(|l| -acc[l]);
        advance(st, &e, dt, &self.alpha, &self.leak, &self.limit);
        for l in upto(L) {
            f_des[l] =
                -(self.kp[l] * e[l] + self.ki[l] * st.integral[l] + self.kd[l] * st.deriv[l]);
        }
    }
}

impl<const L: usize> FuzzyGains<L> {
    /// One control period of [`Outer::step`]'s fuzzy PID in every lane, packed (the rule
    /// lookup lane by lane where the lanes' schedulers differ in shape).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn step(
        &self,
        st: &mut PidLanes<L>,
        acc: &[f64; L],
        vel: &[f64; L],
        speed_hz: f64,
        dt: f64,
        f_des: &mut [f64; L],
    ) {
        let (mut acc_in, mut vel_in) = (*acc, *vel);
        if self.any_order {
            // [`Outer::engine_order`]: the phase and its sine and cosine once for every lane,
            // the fit in each lane, kept where the lane is on engine-order inputs
            let (w, sn, cs) = Outer::order_phase(&mut st.phase, speed_hz, dt);
            for l in upto(L) {
                let (mut oi, mut oq) = (st.order_i[l], st.order_q[l]);
                let (a, v) = Outer::order_fit(&mut oi, &mut oq, vel[l], self.k_order[l], w, sn, cs);
                let on = self.order[l];
                st.order_i[l] = if on { oi } else { st.order_i[l] };
                st.order_q[l] = if on { oq } else { st.order_q[l] };
                acc_in[l] = if on { a } else { acc[l] };
                vel_in[l] = if on { v } else { vel[l] };
            }
        }
        let vel = &vel_in;
        let acc = &wash(st, &acc_in, &self.wash_a, &self.washed);
        let e: [f64; L] = std::array::from_fn(|l| -acc[l]);
        advance(st, &e, dt, &self.alpha, &self.leak, &self.limit);
        // the scheduler's inputs, its rule lookup (packed where the lanes' set counts agree,
        // else lane by lane), then the demand
        let (mut a, mut v) = (*acc, *vel);
        if self.any_envelope {
            for l in upto(L) {
                let (env, env2) = (
                    st.env[l] + self.k_env[l] * (acc[l].abs() - st.env[l]),
                    st.env2[l] + self.k_env[l] * (vel[l].abs() - st.env2[l]),
                );
                let on = self.envelope[l];
                st.env[l] = if on { env } else { st.env[l] };
                st.env2[l] = if on { env2 } else { st.env2[l] };
                a[l] = if on { env } else { acc[l] };
                v[l] = if on { env2 } else { vel[l] };
            }
        }
        let (kp, ki) = match &self.packed {
            Some(p) => p.schedule(&mut st.sched, &a, &v),
            None => {
                let mut k = ([0.0; L], [0.0; L]);
                for l in upto(L) {
                    (k.0[l], k.1[l]) = self.sched[l].schedule(a[l], v[l]);
                }
                k
            }
        };
        for l in upto(L) {
            f_des[l] = -(kp[l] * e[l] + ki[l] * st.integral[l] + self.kd[l] * st.deriv[l]);
        }
    }
}

/// The force-tracking PI of every lane ([`ForcePi::step`] as selects).
struct ForcePiLanes<const L: usize> {
    kp: [f64; L],
    ki: [f64; L],
    i_max: [f64; L],
}

impl<const L: usize> ForcePiLanes<L> {
    fn of(params: &[LaneParams; L]) -> Self {
        ForcePiLanes {
            kp: params.map(|p| p.force_pi.kp),
            ki: params.map(|p| p.force_pi.ki),
            i_max: params.map(|p| p.force_pi.i_max),
        }
    }

    /// [`ForcePi::step`] in every lane: each branch's value is computed and the taken one
    /// selected, so every lane gets the scalar step's bits.
    #[inline(always)]
    fn step(
        &self,
        integral: &mut [f64; L],
        f_des: &[f64; L],
        f_meas: &[f64; L],
        v: &[f64; L],
        dt: f64,
        i_cmd: &mut [f64; L],
    ) {
        for l in upto(L) {
            let feasible = f_des[l] * v[l] > 0.0;
            let e = v[l].signum() * (f_des[l] - f_meas[l]);
            let int1 = integral[l] + e * dt;
            let i = self.kp[l] * e + self.ki[l] * int1;
            let over = i > self.i_max[l];
            let int2 = if over { int1 - e * dt } else { int1 };
            let i = if over {
                self.i_max[l]
            } else if i < 0.0 {
                0.0
            } else {
                i
            };
            let int3 = if int2 < 0.0 { 0.0 } else { int2 };
            integral[l] = if feasible { int3 } else { 0.0 };
            i_cmd[l] = if feasible { i } else { 0.0 };
        }
    }
}

impl Simulator {
    /// True when this rig runs in the batched loop: the default polynomial damper model
    /// (antisymmetric, order ≤ 6, coefficients below 1e300) at each of four mounts. Batches of other shapes run each
    /// lane in the scalar loop.
    pub fn batchable(&self) -> bool {
        self.bank_eligible
            && self.per_mount_dampers
            && self.sites.len() == D
            && self.mount_lines.n == D
            && self.damper.internal_states() == 0
            && LaneBank::<1>::exact(&self.bank_lines, self.i_max)
    }

    /// This simulator with a lane's control law and force loop.
    pub fn with_lane(&self, p: &LaneParams) -> Simulator {
        let mut s = self.clone();
        s.outer = p.outer;
        s.force_pi = p.force_pi;
        s
    }

    /// Runs scenario `sc` once per entry of `lanes`, each with that entry's control law in
    /// place of this simulator's: the same results, bit for bit, as [`Simulator::run`] on
    /// [`Simulator::with_lane`] of each. Batches of [`batch_width`] lanes run in the batched
    /// loop where the shape allows it ([`Simulator::batchable`]; a passive lane or a lone
    /// candidate takes the scalar loop).
    pub fn run_batch(&self, sc: &Scenario, lanes: &[LaneParams]) -> Vec<RunResult> {
        self.run_batch_for(sc, lanes, MetricSet::ALL, None)
    }

    /// [`Simulator::run_batch`] accumulating only the optional metrics of `needs` in the
    /// batched loop (the others read 0; a lane that takes the scalar loop has them all), with
    /// the excitation of `drive` ([`Simulator::run_batch_sinks`]). Every metric it does
    /// accumulate has the scalar loop's bits.
    pub fn run_batch_for(
        &self,
        sc: &Scenario,
        lanes: &[LaneParams],
        needs: MetricSet,
        drive: Option<&DriveTable>,
    ) -> Vec<RunResult> {
        let mut sinks: Vec<NoTrace> = lanes.iter().map(|_| NoTrace).collect();
        self.run_batch_sinks(Isa::detect(), sc, lanes, &mut sinks, needs, drive)
    }

    /// [`Simulator::run_batch`] on a chosen instruction-set copy (falling back to the
    /// baseline one where the CPU lacks it), with each lane's signals sent to its own sink.
    pub fn run_batch_traced<T: TraceSink>(
        &self,
        isa: Isa,
        sc: &Scenario,
        lanes: &[LaneParams],
        sinks: &mut [T],
    ) -> Vec<RunResult> {
        self.run_batch_sinks(isa, sc, lanes, sinks, MetricSet::ALL, None)
    }

    /// [`Simulator::run_batch_traced`] with the optional metrics of `needs`, and the
    /// excitation's `sincos` read from `drive` where it was made for this scenario and step
    /// ([`Simulator::drive_table`]; computed per batch otherwise).
    pub fn run_batch_sinks<T: TraceSink>(
        &self,
        isa: Isa,
        sc: &Scenario,
        lanes: &[LaneParams],
        sinks: &mut [T],
        needs: MetricSet,
        drive: Option<&DriveTable>,
    ) -> Vec<RunResult> {
        let shared = Shared { needs, drive };
        assert_eq!(lanes.len(), sinks.len(), "one sink per lane");
        let isa = if isa.available() { isa } else { Isa::Baseline };
        let width = isa.lanes();
        let batched = self.batchable() && lanes.iter().all(|p| !p.outer.is_passive());
        let mut out = Vec::with_capacity(lanes.len());
        let mut start = 0;
        while start < lanes.len() {
            let n = (lanes.len() - start).min(width);
            let (ps, ss) = (&lanes[start..start + n], &mut sinks[start..start + n]);
            if !batched || n == 1 {
                for (p, s) in ps.iter().zip(ss.iter_mut()) {
                    let sim = self.with_lane(p);
                    out.push(sim.run_traced(sc, &mut sim.workspace(), s));
                }
            } else {
                let mut res = [None; 16];
                match isa {
                    #[cfg(target_arch = "x86_64")]
                    Isa::Avx512 => {
                        // SAFETY: the copy is compiled for AVX-512F/DQ/VL, whose presence
                        // `isa.available()` checked above.
                        #[allow(unsafe_code)]
                        unsafe {
                            self.batch_avx512(sc, ps, ss, &mut res, shared)
                        }
                    }
                    #[cfg(target_arch = "x86_64")]
                    Isa::Avx2 => {
                        // SAFETY: `isa.available()` checked AVX2 above.
                        #[allow(unsafe_code)]
                        unsafe {
                            self.batch_avx2(sc, ps, ss, &mut res, shared)
                        }
                    }
                    _ => self.batch_core::<4, T>(sc, ps, ss, &mut res, shared),
                }
                out.extend(res[..n].iter().map(|r| r.expect("every lane ends")));
            }
            start += n;
        }
        out
    }

    /// The batched loop compiled for AVX-512 (callers check the CPU first): 16 lanes, two
    /// registers per value, or 8 for a batch of at most 8.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512dq,avx512vl")]
    #[allow(unsafe_code)]
    unsafe fn batch_avx512<T: TraceSink>(
        &self,
        sc: &Scenario,
        lanes: &[LaneParams],
        sinks: &mut [T],
        out: &mut [Option<RunResult>; 16],
        shared: Shared<'_>,
    ) {
        if lanes.len() <= 8 {
            self.batch_core::<8, T>(sc, lanes, sinks, out, shared)
        } else {
            self.batch_core::<16, T>(sc, lanes, sinks, out, shared)
        }
    }

    /// The batched loop compiled for AVX2 (callers check the CPU first).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    #[allow(unsafe_code)]
    unsafe fn batch_avx2<T: TraceSink>(
        &self,
        sc: &Scenario,
        lanes: &[LaneParams],
        sinks: &mut [T],
        out: &mut [Option<RunResult>; 16],
        shared: Shared<'_>,
    ) {
        self.batch_core::<8, T>(sc, lanes, sinks, out, shared)
    }

    /// Body accelerations of every lane, the lane form of the scalar `rhs` on the bank path,
    /// with branch weights `w`: writes ẋ into `dx` (six rows of L) and returns q̈; `parts` receives (F_odd, F_even) per
    /// damper and lane when given.
    #[inline(always)]
    fn rhs_lanes<const L: usize>(
        &self,
        x: &[[f64; L]],
        gen: [f64; 3],
        b: &LaneBank<L>,
        w: &PerDamper<L>,
        dx: &mut [[f64; L]],
        parts: Option<(&mut PerDamper<L>, &mut PerDamper<L>)>,
    ) -> [[f64; L]; 3] {
        let (x, dx) = (&x[..6], &mut dx[..6]);
        let vl = b.v_lim;
        let mut s = [[0.0_f64; L]; 3];
        let mut p0 = [[0.0_f64; L]; D];
        let mut p1 = [[0.0_f64; L]; D];
        for d in upto(D) {
            let (sx, sy) = (self.site_x[0][d], self.site_y[0][d]);
            for l in upto(L) {
                let v = x[3][l] + sx * x[4][l] + sy * x[5][l];
                // the clamp as selects: NaN passes through
                let vc = if v > vl {
                    vl
                } else if v < -vl {
                    -vl
                } else {
                    v
                };
                let (f0, f1) = antisymmetric_parts(
                    [b.m1[d][l], b.m3[d][l], b.m5[d][l]],
                    [b.d0[d][l], b.d2[d][l], b.d4[d][l], b.d6[d][l]],
                    b.c_post[d][l],
                    v,
                    vc,
                );
                let f = f0 + w[d][l] * f1;
                // summed in damper order, as the scalar bank does
                s[0][l] += f;
                s[1][l] += sx * f;
                s[2][l] += sy * f;
                p0[d][l] = f0;
                p1[d][l] = f1;
            }
        }
        if let Some((a, c)) = parts {
            *a = p0;
            *c = p1;
        }
        let cs = &self.plant.c_semi_active;
        let mut acc = [[0.0_f64; L]; 3];
        for l in upto(L) {
            let q = [x[0][l], x[1][l], x[2][l]];
            let qd = [x[3][l], x[4][l], x[5][l]];
            let g = [gen[0] - s[0][l], gen[1] - s[1][l], gen[2] - s[2][l]];
            let a = self.plant.accelerations(cs, &q, &qd, g);
            for r in upto(3) {
                acc[r][l] = a[r];
            }
        }
        dx[..3].copy_from_slice(&x[3..6]);
        dx[3..].copy_from_slice(&acc);
        acc
    }

    /// The batched step loop on `lanes.len() ≤ L` candidates (lanes beyond them repeat the
    /// last one and are ignored). The step order and every operation are the scalar loop's
    /// (`run_core` with six states and four dampers), lane by lane.
    #[inline(always)]
    fn batch_core<const L: usize, T: TraceSink>(
        &self,
        sc: &Scenario,
        lanes: &[LaneParams],
        sinks: &mut [T],
        out: &mut [Option<RunResult>; 16],
        shared: Shared<'_>,
    ) {
        // a trace receives every signal
        let needs = if T::RECORDS {
            MetricSet::ALL
        } else {
            shared.needs
        };
        let n_live = lanes.len().min(L);
        let params: [LaneParams; L] = std::array::from_fn(|l| lanes[l.min(n_live - 1)]);
        let mut alive = [false; L];
        alive[..n_live].fill(true);

        let mut x = [[0.0_f64; L]; 6];
        let mut kb = [[[0.0_f64; L]; 6]; 4];
        let mut tmp = [[0.0_f64; L]; 6];

        let mut px = [0.0_f64; D];
        let mut py = [0.0_f64; D];
        let mut stiff = [0.0_f64; D];
        for (d, s) in self.sites.iter().take(D).enumerate() {
            (px[d], py[d], stiff[d]) = (s.x, s.y, s.stiffness);
        }
        let ml = self.mount_lines;
        let mc = if self.replace_passive_damping {
            [0.0; MAX_DAMPERS]
        } else {
            ml.c
        };

        let mut outer = [[OuterState::default(); L]; D];
        let mut pid = [PidLanes::<L>::default(); D];
        let fpi = ForcePiLanes::of(&params);
        let mut pi = [[0.0_f64; L]; D];
        let mut current = [[0.0_f64; L]; D];
        let mut i_cmd = [[0.0_f64; L]; D];
        let mut w = [[self.branch.initial_weight(); L]; D];
        let mut acc = [[0.0_f64; L]; D];
        let mut v = [[0.0_f64; L]; D];
        let mut f_meas = [[0.0_f64; L]; D];
        let mut f_des = [[f64::NAN; L]; D];
        let mut p0 = [[0.0_f64; L]; D];
        let mut p1 = [[0.0_f64; L]; D];
        let mut ft = [[0.0_f64; L]; D];
        let mut ft_total = [0.0_f64; L];

        let dt = self.sim.dt_s;
        let steps = self.sim.steps();
        let mut clock = ControlClock::new(&self.sim);
        let dt_c = clock.period();
        let law = Law::of(&params, dt_c);
        let n0 = (self.sim.window_s[0] / dt).round() as usize;
        let n1 = ((self.sim.window_s[1] / dt).round() as usize).min(steps);
        let lag = (self.coil_rate * dt).min(1.0);
        let has_lag = self.coil_rate > 0.0;
        let (slewed, slew_step) = (self.slew.is_finite(), self.slew * dt);
        let mut driver = [[0.0_f64; L]; D];
        let mut drive = Drive::new(&sc.excitation, dt);
        let table = shared.drive.and_then(|d| d.entries(sc, dt, steps));
        let mut sensors = Sensors::new(&self.sensors, dt_c, sc.noise_seed);
        let two_pi = 2.0 * std::f64::consts::PI;
        // what the sensors read (unused with ideal sensors, where the true signals are read)
        let mut acc_r = [[0.0_f64; L]; D];
        let mut v_r = [[0.0_f64; L]; D];
        let mut f_r = [[0.0_f64; L]; D];
        // what the law read, for a trace (only written when the sink records)
        let mut read_acc = [[0.0_f64; L]; D];
        let mut read_vel = [[0.0_f64; L]; D];
        let mut read_disp = [[0.0_f64; L]; D];
        let mut read_force = [[f64::NAN; L]; D];
        let mut read_speed = 0.0;

        let mut m = LaneAccum::<L>::new();
        let uses_branch = self.damper.uses_branch();
        let i_max = self.i_max;
        let mut bank = LaneBank::<L> {
            v_lim: self.v_lim,
            m1: [[0.0; L]; D],
            m3: [[0.0; L]; D],
            m5: [[0.0; L]; D],
            d0: [[0.0; L]; D],
            d2: [[0.0; L]; D],
            d4: [[0.0; L]; D],
            d6: [[0.0; L]; D],
            c_post: [[0.0; L]; D],
        };

        for k in 0..steps {
            let t = k as f64 * dt;
            // 1. mount velocities
            for d in upto(D) {
                for l in upto(L) {
                    v[d][l] = x[3][l] + px[d] * x[4][l] + py[d] * x[5][l];
                }
            }
            // 2.–3. outer loop and force tracking, on what the sensors read
            let ticked = clock.tick(k);
            if ticked {
                sensors.sample(D);
                let speed = sensors.read(SPEED, 0, sc.excitation.kinematics(t).1 / two_pi);
                let (acc_s, v_s, f_s) = if sensors.ideal {
                    (&acc, &v, &f_meas)
                } else {
                    for d in upto(D) {
                        for l in upto(L) {
                            acc_r[d][l] = sensors.read(ACC, d, acc[d][l]);
                            v_r[d][l] = sensors.read(VEL, d, v[d][l]);
                            f_r[d][l] = sensors.read(FORCE, d, f_meas[d][l]);
                        }
                    }
                    (&acc_r, &v_r, &f_r)
                };
                match &law {
                    Law::Generic => {
                        // lane by lane through the scalar laws
                        for d in upto(D) {
                            for l in upto(L) {
                                let disp = x[0][l] + px[d] * x[1][l] + py[d] * x[2][l];
                                let sig = Signals {
                                    acc: acc_s[d][l],
                                    vel: v_s[d][l],
                                    disp: sensors.read(DISP, d, disp),
                                    stiffness: stiff[d],
                                    speed_hz: speed,
                                };
                                let p = &params[l];
                                if T::RECORDS {
                                    (read_acc[d][l], read_vel[d][l], read_disp[d][l]) =
                                        (sig.acc, sig.vel, sig.disp);
                                    read_force[d][l] = f64::NAN;
                                }
                                match p.outer.step(&mut outer[d][l], &sig, dt_c) {
                                    Command::Current(c) => {
                                        f_des[d][l] = f64::NAN;
                                        i_cmd[d][l] = c.clamp(0.0, i_max);
                                    }
                                    Command::Force(fd) => {
                                        f_des[d][l] = fd;
                                        if T::RECORDS {
                                            read_force[d][l] = f_s[d][l];
                                        }
                                        i_cmd[d][l] = p.force_pi.step(
                                            &mut pi[d][l],
                                            fd,
                                            f_s[d][l],
                                            v_s[d][l],
                                            dt_c,
                                        );
                                    }
                                }
                            }
                        }
                    }
                    Law::Pid(g) => {
                        // a damper count the compiler cannot see: unrolled over the dampers,
                        // the laws were vectorised across them, with gathers and scatters,
                        // instead of across the lanes (docs/benchmarks.md)
                        for d in upto(std::hint::black_box(D)) {
                            g.step(&mut pid[d], &acc_s[d], dt_c, &mut f_des[d]);
                            fpi.step(&mut pi[d], &f_des[d], &f_s[d], &v_s[d], dt_c, &mut i_cmd[d]);
                        }
                    }
                    Law::Fuzzy(g) => {
                        for d in upto(std::hint::black_box(D)) {
                            g.step(&mut pid[d], &acc_s[d], &v_s[d], speed, dt_c, &mut f_des[d]);
                            fpi.step(&mut pi[d], &f_des[d], &f_s[d], &v_s[d], dt_c, &mut i_cmd[d]);
                        }
                    }
                }
                if T::RECORDS {
                    read_speed = speed;
                    if !matches!(law, Law::Generic) {
                        // the packed laws read acceleration, velocity and force
                        for d in upto(D) {
                            for l in upto(L) {
                                let disp = x[0][l] + px[d] * x[1][l] + py[d] * x[2][l];
                                read_acc[d][l] = acc_s[d][l];
                                read_vel[d][l] = v_s[d][l];
                                read_disp[d][l] = sensors.read(DISP, d, disp);
                                read_force[d][l] = f_s[d][l];
                            }
                        }
                    }
                }
            }
            // 4. current driver (slew limit) and coil lag; the held currents fix the damper
            // coefficients of the step
            for d in upto(D) {
                for l in upto(L) {
                    let target = if slewed {
                        driver[d][l] += clamp(i_cmd[d][l] - driver[d][l], -slew_step, slew_step);
                        driver[d][l]
                    } else {
                        i_cmd[d][l]
                    };
                    if has_lag {
                        current[d][l] += lag * (target - current[d][l]);
                    } else {
                        current[d][l] = target;
                    }
                }
            }
            bank.load(&self.bank_lines, &current);
            // 5. RK4 with the excitation at t, t+dt/2 and t+dt (shared by the lanes)
            let gens = drive.stages_with(&self.plant, t, table.map(|e| e[k]));
            {
                let [k1, k2, k3, k4] = &mut kb;
                rk4::step_with(
                    x.as_flattened_mut(),
                    [
                        k1.as_flattened_mut(),
                        k2.as_flattened_mut(),
                        k3.as_flattened_mut(),
                        k4.as_flattened_mut(),
                    ],
                    tmp.as_flattened_mut(),
                    dt,
                    BatchRhs {
                        sim: self,
                        gens: &gens,
                        bank: &bank,
                        w: &w,
                    },
                );
            }
            // divergence, per lane: that lane ends, its state is zeroed. The bounds are tested
            // over all lanes at once; only a step where one fails looks at the lanes.
            let t1 = t + dt;
            let (max_d, max_a) = (self.sim.max_displacement_m, self.sim.max_angle_rad);
            let mut any_bad = false;
            for l in upto(L) {
                // the scalar loop's left-to-right sum (its sign of zero cannot matter here)
                let sum = ((((x[0][l] + x[1][l]) + x[2][l]) + x[3][l]) + x[4][l]) + x[5][l];
                let ang = x[1][l].abs().max(x[2][l].abs());
                let bad = !sum.is_finite() || x[0][l].abs() > max_d || ang > max_a;
                any_bad |= bad & alive[l];
            }
            if any_bad {
                for l in upto(L) {
                    if !alive[l] {
                        continue;
                    }
                    let xl = [x[0][l], x[1][l], x[2][l], x[3][l], x[4][l], x[5][l]];
                    let sum: f64 = xl.iter().sum();
                    let reason = if !sum.is_finite() {
                        Some(DivergenceReason::NonFinite)
                    } else if xl[0].abs() > max_d {
                        Some(DivergenceReason::Displacement {
                            value: xl[0].abs(),
                            bound: max_d,
                        })
                    } else {
                        let ang = xl[1].abs().max(xl[2].abs());
                        (ang > max_a).then_some(DivergenceReason::Angle {
                            value: ang,
                            bound: max_a,
                        })
                    };
                    if let Some(reason) = reason {
                        alive[l] = false;
                        out[l] = Some(Err(Diverged { t: t1, reason }));
                        for row in &mut x {
                            row[l] = 0.0;
                        }
                    }
                }
            }
            if !alive.iter().any(|&a| a) {
                break;
            }
            // 6. accelerations at t+dt with the held currents and branches
            let acc_body =
                self.rhs_lanes(&x, gens[2], &bank, &w, &mut tmp, Some((&mut p0, &mut p1)));
            // 7. branch weights, then measured forces at the end of the step
            for d in upto(D) {
                for l in upto(L) {
                    acc[d][l] = acc_body[0][l] + px[d] * acc_body[1][l] + py[d] * acc_body[2][l];
                }
                // the branch mode is matched once, outside the lanes, so that the tanh
                // kernel's selects pack across them
                match self.branch {
                    BranchMode::Tanh { accel_scale } => {
                        let u: [f64; L] = std::array::from_fn(|l| acc[d][l] / accel_scale);
                        w[d] = tanh_lanes(&u);
                    }
                    _ if uses_branch => {
                        for l in upto(L) {
                            w[d][l] = self.branch.weight(acc[d][l], w[d][l]);
                        }
                    }
                    _ => {}
                }
                for l in upto(L) {
                    v[d][l] = x[3][l] + px[d] * x[4][l] + py[d] * x[5][l];
                    f_meas[d][l] = p0[d][l] + w[d][l] * p1[d][l];
                }
            }
            // 8. samples
            let kk = k + 1;
            let in_window = kk > n0 && kk <= n1;
            if (in_window && needs.transmitted) || T::RECORDS {
                // F_T,i = k z_i + c ż_i + F_mr,i, summed in mount order from +0
                ft_total = [0.0; L];
                for j in upto(D) {
                    for l in upto(L) {
                        let z = x[0][l] + ml.x[j] * x[1][l] + ml.y[j] * x[2][l];
                        let zd = x[3][l] + ml.x[j] * x[4][l] + ml.y[j] * x[5][l];
                        ft[j][l] = ml.k[j] * z + mc[j] * zd + f_meas[j][l];
                        ft_total[l] += ft[j][l];
                    }
                }
            }
            if in_window {
                m.add(
                    &acc_body, &current, &v, &f_meas, &f_des, self.v_lim, &ft_total, &ft, needs,
                );
            }
            if T::RECORDS {
                for (l, sink) in sinks.iter_mut().enumerate().take(n_live) {
                    if !alive[l] {
                        continue;
                    }
                    let col = |a: &[[f64; L]; D]| [a[0][l], a[1][l], a[2][l], a[3][l]];
                    let r = ticked.then(|| {
                        let mut r = ControlRead {
                            speed_hz: read_speed,
                            ..ControlRead::default()
                        };
                        for d in upto(D) {
                            (r.acc[d], r.vel[d], r.disp[d]) =
                                (read_acc[d][l], read_vel[d][l], read_disp[d][l]);
                            r.force[d] = read_force[d][l];
                        }
                        r
                    });
                    sink.record(&TraceStep {
                        t: t1,
                        x: &[x[0][l], x[1][l], x[2][l], x[3][l], x[4][l], x[5][l]],
                        acc: &[acc_body[0][l], acc_body[1][l], acc_body[2][l]],
                        v: &col(&v),
                        f: &col(&f_meas),
                        i: &col(&current),
                        i_cmd: &col(&i_cmd),
                        f_des: &col(&f_des),
                        ft: &col(&ft),
                        ft_total: ft_total[l],
                        read: r.as_ref(),
                    });
                }
            }
        }
        for l in 0..n_live {
            if alive[l] {
                out[l] = Some(Ok(m.lane(l).finish(D, D)));
            }
        }
    }
}
