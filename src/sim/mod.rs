//! The fixed-step simulation loop: plant + dampers + controllers, metrics and traces.
//!
//! One call of [`Simulator::run`] simulates one scenario from rest in the step order of spec
//! §6.4 and returns [`Metrics`] or a typed [`Diverged`]. It never panics on any finite
//! configuration and allocates nothing inside the step loop: every buffer lives in a reusable
//! [`Workspace`]. No rayon here; parallelism belongs to the optimiser.
//!
//! Step k (t = k·dt), every discrete state advanced once:
//! 1. mount velocities from the state;
//! 2. outer controller from the held accelerations (previous step) and velocities;
//! 3. force-tracking PI with the force measured at the end of the previous step → I_cmd;
//! 4. coil lag (explicit Euler);
//! 5. RK4 over [t, t+dt] with currents and branch weights held;
//! 6. right-hand side at t+dt for the body and mount accelerations;
//! 7. new branch weights, then the measured damper forces;
//! 8. samples at t+dt enter the metrics when t0 < t+dt ≤ t1.

mod bank;
pub mod batch;
mod fuzzy_lanes;
mod metrics;
pub mod report;
pub mod rk4;
pub mod sensing;
mod settings;
pub mod tracking;
pub mod zn;

use crate::model::indices::upto;
use std::fmt;

use serde::{Deserialize, Serialize};

use crate::control::{Command, ForcePi, Outer, OuterState, Signals};
use crate::model::damper::antisymmetric_parts;
use crate::model::{BranchMode, DamperModel, Excitation, Held, Plant};
use bank::{BankLines, Lanes, PolyBank, CHUNKS, LANES};
pub use batch::{batch_width, Isa, LaneParams, RunResult};
use metrics::Accum;
pub use metrics::{
    reduction_pct, ControlRead, MemoryTrace, MetricSet, Metrics, NoTrace, TraceSink, TraceStep,
};
pub use rk4::Rk4;
use sensing::SensorsConfig;
pub use settings::SimulationConfig;

/// One damper position and the signals its controller sees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Site {
    /// Position (x, y) \[m\].
    pub x: f64,
    pub y: f64,
    /// Feed the controller the body's vertical signals instead of the local ones.
    pub body_feedback: bool,
    /// Stiffness the damper works against [N/m]: its mount's, or all mounts' for a single
    /// damper (balance logic needs it).
    pub stiffness: f64,
}

/// One excitation case.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scenario {
    /// Nominal (final) excitation frequency \[Hz\].
    pub frequency_hz: f64,
    pub excitation: Excitation,
    /// Seed of this scenario's sensor-noise stream (from the sensors' seed and the
    /// excitation; unused with ideal sensors).
    pub noise_seed: u64,
}

impl Scenario {
    /// The same scenario with another excitation (a run-down, a jittered speed), its noise
    /// stream re-seeded from the new excitation.
    pub fn with_excitation(&self, excitation: Excitation, sensor_seed: u64) -> Scenario {
        Scenario {
            frequency_hz: self.frequency_hz,
            excitation,
            noise_seed: sensing::scenario_seed(
                sensor_seed,
                &[excitation.omega0, excitation.omega1, excitation.ramp_s],
            ),
        }
    }
}

/// Why a run was stopped.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum DivergenceReason {
    /// A state became NaN or infinite.
    NonFinite,
    /// |bounce| exceeded `simulation.max_displacement_m` \[m\].
    Displacement { value: f64, bound: f64 },
    /// |pitch| or |roll| exceeded `simulation.max_angle_rad` \[rad\].
    Angle { value: f64, bound: f64 },
}

/// A diverged run: an infeasible candidate, not an error.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Diverged {
    /// Simulated time at which the bound was crossed \[s\].
    pub t: f64,
    pub reason: DivergenceReason,
}

impl fmt::Display for Diverged {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.reason {
            DivergenceReason::NonFinite => write!(f, "non-finite state at t = {:.4} s", self.t),
            DivergenceReason::Displacement { value, bound } => write!(
                f,
                "|bounce| = {value:.4e} m exceeds {bound} m at t = {:.4} s",
                self.t
            ),
            DivergenceReason::Angle { value, bound } => write!(
                f,
                "|angle| = {value:.4e} rad exceeds {bound} rad at t = {:.4} s",
                self.t
            ),
        }
    }
}

/// The heap buffers of a run whose state length is not known at compile time (internal damper
/// states), reused across runs of the same simulator shape. The common shapes run entirely on
/// stack arrays and do not touch it.
#[derive(Debug, Clone)]
pub struct Workspace {
    x: Vec<f64>,
    rk: Rk4,
}

impl Workspace {
    fn new(n_state: usize) -> Self {
        Workspace {
            x: vec![0.0; n_state],
            rk: Rk4::new(n_state),
        }
    }

    fn fits(&self, n_state: usize) -> bool {
        self.x.len() == n_state
    }
}

/// Where the dampers sit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Layout {
    /// One damper beside each mount, fed by its mount's signals.
    PerMount,
    /// One damper at `position` (x, y) \[m\], fed by the local signals or the body's.
    Single {
        position: [f64; 2],
        body_feedback: bool,
    },
}

/// Everything a [`Simulator`] is assembled from, in the physics' own types.
#[derive(Debug, Clone)]
pub struct Parts {
    pub plant: Plant,
    pub damper: DamperModel,
    pub branch: BranchMode,
    pub layout: Layout,
    pub outer: Outer,
    pub force_pi: ForcePi,
    /// Coil lag rate η [1/s] (0 = none).
    pub coil_rate: f64,
    pub sim: SimulationConfig,
    /// The scenarios' excitation frequencies \[Hz\], in order.
    pub frequencies: Vec<f64>,
    /// A run-up from this speed \[Hz\] over this time \[s\], for every scenario.
    pub run_up: Option<(f64, f64)>,
    pub sensors: SensorsConfig,
    /// The current driver's slew limit [A/s] (∞ = none).
    pub slew: f64,
    /// The rubber damping is removed when dampers are fitted.
    pub replace_passive_damping: bool,
}

/// The simulator of one rig with one controller.
#[derive(Debug, Clone)]
pub struct Simulator {
    pub plant: Plant,
    pub damper: DamperModel,
    pub branch: BranchMode,
    pub sites: Vec<Site>,
    pub outer: Outer,
    pub force_pi: ForcePi,
    /// Coil lag rate η [1/s] (0 = none).
    pub coil_rate: f64,
    pub i_max: f64,
    pub sim: SimulationConfig,
    /// Validity limit of the damper model in velocity [m/s] (∞ if none).
    pub v_lim: f64,
    frequencies: Vec<f64>,
    run_up: Option<(f64, f64)>,
    site_x: Lanes,
    site_y: Lanes,
    bank_eligible: bool,
    bank_lines: BankLines,
    /// Mount positions, stiffnesses and rubber damping, for the transmitted force.
    mount_lines: MountLines,
    /// Damper d sits at mount d (per-mount placement), so its force is that mount's.
    per_mount_dampers: bool,
    /// The rubber damping is removed when dampers are fitted.
    replace_passive_damping: bool,
    /// The sensors between the plant and the controllers.
    pub sensors: SensorsConfig,
    /// The current driver's slew limit [A/s] (∞ = none).
    pub slew: f64,
}

/// The mounts as plain arrays for the transmitted force of spec §4.6.
#[derive(Debug, Clone, Copy, Default)]
struct MountLines {
    n: usize,
    x: [f64; MAX_DAMPERS],
    y: [f64; MAX_DAMPERS],
    k: [f64; MAX_DAMPERS],
    c: [f64; MAX_DAMPERS],
}

/// The excitation of a run at the RK4 stage times t, t + dt/2 and t + dt, shared by the
/// scalar and the batched loop. A constant speed advances the phase with one `sincos` per
/// step (the half-step values by the exact rotation); a run-up evaluates the force at each
/// stage time.
struct Drive {
    ex: Excitation,
    dt: f64,
    constant: bool,
    sh: f64,
    ch: f64,
    amp: f64,
    s0: f64,
    c0: f64,
}

impl Drive {
    fn new(ex: &Excitation, dt: f64) -> Self {
        let (sh, ch) = libm::sincos(0.5 * ex.omega0 * dt);
        Drive {
            ex: *ex,
            dt,
            constant: ex.is_constant(),
            sh,
            ch,
            amp: ex.unbalance_moment * ex.omega0 * ex.omega0,
            s0: 0.0,
            c0: 1.0,
        }
    }

    /// The generalised excitation at the stage times of the step from `t`; call once per step.
    #[inline(always)]
    fn stages(&mut self, plant: &Plant, t: f64) -> [[f64; 3]; 3] {
        self.stages_with(plant, t, None)
    }

    /// [`Drive::stages`], with the step end's `sincos` taken from `end` where given (a
    /// [`DriveTable`] entry: the same expression, evaluated once for every batch).
    #[inline(always)]
    pub(super) fn stages_with(
        &mut self,
        plant: &Plant,
        t: f64,
        end: Option<(f64, f64)>,
    ) -> [[f64; 3]; 3] {
        let (dt, amp) = (self.dt, self.amp);
        if self.constant {
            let (s0, c0, sh, ch) = (self.s0, self.c0, self.sh, self.ch);
            let (s1, c1) = end.unwrap_or_else(|| libm::sincos(self.ex.omega0 * (t + dt)));
            let sm = s0 * ch + c0 * sh;
            let cm = c0 * ch - s0 * sh;
            let g = [
                plant.generalised_excitation(amp * s0, amp * c0),
                plant.generalised_excitation(amp * sm, amp * cm),
                plant.generalised_excitation(amp * s1, amp * c1),
            ];
            self.s0 = s1;
            self.c0 = c1;
            g
        } else {
            let f = |tt: f64| {
                let (fv, fh) = self.ex.force(tt);
                plant.generalised_excitation(fv, fh)
            };
            [f(t), f(t + 0.5 * dt), f(t + dt)]
        }
    }
}

/// The `sincos` of a constant-speed excitation's phase at the end of every step, computed once
/// per scenario and shared by all its lane batches (each batch computed them itself before:
/// one `sincos` per step and batch). The entries are the step loops' own expression,
/// `sincos(ω (k·dt + dt))`, so a batch reading them keeps its bits.
#[derive(Debug, Clone, PartialEq)]
pub struct DriveTable {
    omega0: f64,
    dt: f64,
    end: Vec<(f64, f64)>,
}

/// The longest run a [`DriveTable`] is made for (16 MiB of table); longer runs compute their
/// `sincos` per batch as before.
const DRIVE_TABLE_MAX_STEPS: usize = 1 << 20;

impl Simulator {
    /// The shared `sincos` table of scenario `sc` on this simulator's step, where the batched
    /// loop will read it: a rig it runs ([`Simulator::batchable`]), a constant speed and a run
    /// of at most 2^20 steps (16 MiB of table).
    pub fn drive_table(&self, sc: &Scenario) -> Option<DriveTable> {
        let (dt, steps) = (self.sim.dt_s, self.sim.steps());
        if !self.batchable() || !sc.excitation.is_constant() || steps > DRIVE_TABLE_MAX_STEPS {
            return None;
        }
        let w = sc.excitation.omega0;
        Some(DriveTable {
            omega0: w,
            dt,
            end: (0..steps)
                .map(|k| libm::sincos(w * (k as f64 * dt + dt)))
                .collect(),
        })
    }
}

impl DriveTable {
    /// The entries, where this table was made for scenario `sc` on a step `dt` over at least
    /// `steps` steps.
    pub(super) fn entries(&self, sc: &Scenario, dt: f64, steps: usize) -> Option<&[(f64, f64)]> {
        (sc.excitation.is_constant()
            && self.omega0.to_bits() == sc.excitation.omega0.to_bits()
            && self.dt.to_bits() == dt.to_bits()
            && self.end.len() >= steps)
            .then(|| &self.end[..steps])
    }
}

/// The simulator's right-hand side at one RK4 stage, with everything held over the step.
struct StageRhs<'a> {
    sim: &'a Simulator,
    nd: usize,
    ni: usize,
    gens: &'a [[f64; 3]; 3],
    held: &'a [Held],
    w: &'a [f64],
    bank: Option<&'a PolyBank>,
}

impl rk4::Derivatives for StageRhs<'_> {
    #[inline(always)]
    fn eval(&mut self, stage: usize, x: &[f64], dx: &mut [f64]) {
        let g = self.gens[stage.div_ceil(2)];
        self.sim.rhs(
            self.nd, self.ni, x, g, self.held, self.w, dx, None, self.bank,
        );
    }
}

/// Most dampers a simulator supports (validated in the config).
pub const MAX_DAMPERS: usize = 16;

/// The damper-count parameter of the step loop for a count known only at run time.
const ANY: usize = usize::MAX;

impl Simulator {
    /// Assembles the simulator from its parts (`Simulator::from(&RigConfig)` builds the parts
    /// from a validated rig file).
    pub fn new(parts: Parts) -> Self {
        let Parts {
            plant,
            damper,
            branch,
            layout,
            outer,
            force_pi,
            coil_rate,
            sim,
            frequencies,
            run_up,
            sensors,
            slew,
            replace_passive_damping,
        } = parts;
        // the coil's range is the force loop's clamp
        let i_max = force_pi.i_max;
        let sites = match layout {
            Layout::PerMount => plant
                .mounts
                .iter()
                .map(|m| Site {
                    x: m.x,
                    y: m.y,
                    body_feedback: false,
                    stiffness: m.k,
                })
                .collect(),
            Layout::Single {
                position,
                body_feedback,
            } => vec![Site {
                x: position[0],
                y: position[1],
                body_feedback,
                stiffness: plant.mounts.iter().map(|m| m.k).sum(),
            }],
        };
        let per_mount_dampers = matches!(layout, Layout::PerMount);
        let mut mount_lines = MountLines {
            n: plant.mounts.len().min(MAX_DAMPERS),
            ..MountLines::default()
        };
        for (j, m) in plant.mounts.iter().take(MAX_DAMPERS).enumerate() {
            mount_lines.x[j] = m.x;
            mount_lines.y[j] = m.y;
            mount_lines.k[j] = m.k;
            mount_lines.c[j] = m.c;
        }
        let v_lim = match &damper {
            DamperModel::Polynomial(p) => p.v_lim,
            DamperModel::HardPoint(h) => h
                .velocities
                .first()
                .map_or(f64::INFINITY, |v| v.abs())
                .min(h.velocities.last().map_or(f64::INFINITY, |v| v.abs())),
            DamperModel::BoucWen(_) => f64::INFINITY,
        };
        let mut site_x: Lanes = Default::default();
        let mut site_y: Lanes = Default::default();
        for (d, s) in sites.iter().take(MAX_DAMPERS).enumerate() {
            site_x[d / LANES][d % LANES] = s.x;
            site_y[d / LANES][d % LANES] = s.y;
        }
        let bank_eligible = matches!(&damper, DamperModel::Polynomial(p) if p.antisymmetric && p.n <= 7)
            && sites.len() <= MAX_DAMPERS;
        let mut bank_lines = BankLines::default();
        if let DamperModel::Polynomial(p) = &damper {
            if p.n <= 7 {
                bank_lines.pos_b[..p.n].copy_from_slice(&p.pos_b[..p.n]);
                bank_lines.pos_c[..p.n].copy_from_slice(&p.pos_c[..p.n]);
                bank_lines.neg_b[..p.n].copy_from_slice(&p.neg_b[..p.n]);
                bank_lines.neg_c[..p.n].copy_from_slice(&p.neg_c[..p.n]);
                bank_lines.c_post = p.c_post;
            }
        }
        Simulator {
            mount_lines,
            per_mount_dampers,
            replace_passive_damping,
            site_x,
            site_y,
            bank_eligible,
            bank_lines,
            plant,
            branch,
            damper,
            sites,
            i_max,
            outer,
            force_pi,
            coil_rate,
            sim,
            v_lim,
            frequencies,
            run_up,
            sensors,
            slew,
        }
    }

    /// The same rig with another outer controller.
    pub fn with_outer(&self, outer: Outer) -> Self {
        let mut s = self.clone();
        s.outer = outer;
        s
    }

    /// The passive baseline of this rig (no MR force).
    pub fn passive(&self) -> Self {
        self.with_outer(Outer::Passive)
    }

    /// True when the dampers' forces come from the structure-of-arrays polynomial bank.
    #[cfg(test)]
    pub(crate) fn uses_bank(&self) -> bool {
        self.bank_eligible
    }

    /// The same simulator on the generic per-damper path (for the bank's bit-for-bit test).
    #[cfg(test)]
    pub(crate) fn without_bank(&self) -> Self {
        let mut s = self.clone();
        s.bank_eligible = false;
        s
    }

    /// Scenario at frequency `f` with this rig's run-up setting.
    pub fn scenario(&self, f: f64) -> Scenario {
        let mut excitation = Excitation::constant(self.plant.unbalance_moment, f);
        if let Some((from, ramp)) = self.run_up {
            excitation.omega0 = 2.0 * std::f64::consts::PI * from;
            excitation.ramp_s = ramp;
        }
        Scenario {
            frequency_hz: f,
            excitation,
            noise_seed: 0,
        }
        .with_excitation(excitation, self.sensors.seed)
    }

    /// The configured scenarios, in order.
    pub fn scenarios(&self) -> Vec<Scenario> {
        self.frequencies.iter().map(|&f| self.scenario(f)).collect()
    }

    /// The mount names, in order.
    pub fn mount_names(&self) -> Vec<String> {
        self.plant.mounts.iter().map(|m| m.name.clone()).collect()
    }

    /// Number of active dampers (0 for the passive rig).
    pub fn dampers(&self) -> usize {
        if self.outer.is_passive() {
            0
        } else {
            self.sites.len()
        }
    }

    fn state_len(&self) -> usize {
        6 + self.dampers() * self.damper.internal_states()
    }

    /// A workspace sized for this simulator.
    pub fn workspace(&self) -> Workspace {
        Workspace::new(self.state_len())
    }

    /// Runs one scenario and returns its metrics, or where and why it diverged.
    pub fn run(&self, sc: &Scenario, ws: &mut Workspace) -> Result<Metrics, Diverged> {
        self.run_traced(sc, ws, &mut NoTrace)
    }

    /// Body and mount accelerations from the state with held currents and branch weights;
    /// writes ẋ into `dx` and returns q̈. `forces` receives F_mr per damper when given.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn rhs(
        &self,
        nd: usize,
        ni: usize,
        x: &[f64],
        gen: [f64; 3],
        held: &[Held],
        w: &[f64],
        dx: &mut [f64],
        mut parts: Option<&mut [(f64, f64)]>,
        bank: Option<&PolyBank>,
    ) -> [f64; 3] {
        let (q, rest) = x.split_at(3);
        let qd = &rest[..3];
        let mut g = gen;
        if let Some(b) = bank {
            // Structure-of-arrays path of the default model: no dispatch and no branches.
            let (mut s0, mut s1, mut s2) = (0.0, 0.0, 0.0);
            // Lanes of four dampers on fixed-size arrays (one bounds check per chunk), laid out
            // so the per-lane arithmetic can vectorise (the compiler packs part of it; the
            // step is latency-bound either way, see docs/benchmarks.md). Padding lanes have
            // zero coefficients and add exact zeros, and the sums run in damper order.
            let chunks = nd.div_ceil(LANES).min(CHUNKS);
            let (vl, qd0, qd1, qd2) = (b.v_lim, qd[0], qd[1], qd[2]);
            for c in upto(chunks) {
                let (sx, sy) = (&self.site_x[c], &self.site_y[c]);
                let (m1, m3, m5) = (&b.m1[c], &b.m3[c], &b.m5[c]);
                let (d0, d2, d4, d6) = (&b.d0[c], &b.d2[c], &b.d4[c], &b.d6[c]);
                let (cp, w) = (&b.c_post[c], &b.w[c]);
                let mut f0 = [0.0; LANES];
                let mut f1 = [0.0; LANES];
                let mut f = [0.0; LANES];
                for l in upto(LANES) {
                    let v = qd0 + sx[l] * qd1 + sy[l] * qd2;
                    // the clamp as selects: NaN passes through
                    let vc = if v > vl {
                        vl
                    } else if v < -vl {
                        -vl
                    } else {
                        v
                    };
                    (f0[l], f1[l]) = antisymmetric_parts(
                        [m1[l], m3[l], m5[l]],
                        [d0[l], d2[l], d4[l], d6[l]],
                        cp[l],
                        v,
                        vc,
                    );
                    f[l] = f0[l] + w[l] * f1[l];
                }
                for l in upto(LANES) {
                    s0 += f[l];
                    s1 += sx[l] * f[l];
                    s2 += sy[l] * f[l];
                }
                if let Some(p) = parts.as_deref_mut() {
                    let o = c * LANES;
                    for l in upto(LANES.min(nd - o)) {
                        p[o + l] = (f0[l], f1[l]);
                    }
                }
            }
            g[0] -= s0;
            g[1] -= s1;
            g[2] -= s2;
        } else {
            // summed as in the bank (damper order, then subtracted), so that both paths give
            // the same bits for the default model (a unit test checks)
            let (mut s0, mut s1, mut s2) = (0.0, 0.0, 0.0);
            for d in upto(nd) {
                let s = &self.sites[d];
                let disp = q[0] + s.x * q[1] + s.y * q[2];
                let v = qd[0] + s.x * qd[1] + s.y * qd[2];
                let internal = &x[6 + d * ni..6 + (d + 1) * ni];
                let (f0, f1) = self.damper.force_parts(&held[d], disp, v, internal);
                if let Some(p) = parts.as_deref_mut() {
                    p[d] = (f0, f1);
                }
                let f = f0 + w[d] * f1;
                s0 += f;
                s1 += s.x * f;
                s2 += s.y * f;
                if ni > 0 {
                    self.damper.internal_derivatives(
                        &held[d],
                        disp,
                        v,
                        internal,
                        &mut dx[6 + d * ni..6 + (d + 1) * ni],
                    );
                }
            }
            g[0] -= s0;
            g[1] -= s1;
            g[2] -= s2;
        }
        let c = if nd > 0 {
            &self.plant.c_semi_active
        } else {
            &self.plant.c_passive
        };
        let acc = self.plant.accelerations(c, q, qd, g);
        dx[0] = qd[0];
        dx[1] = qd[1];
        dx[2] = qd[2];
        dx[3] = acc[0];
        dx[4] = acc[1];
        dx[5] = acc[2];
        acc
    }

    /// [`Simulator::run`] with every step's signals sent to `sink`.
    ///
    /// On x86-64 CPUs with AVX2 the step loop runs in a copy compiled for it (four-wide
    /// registers for the damper lanes). The results are bit-identical to the baseline build's:
    /// FMA is not enabled, and Rust never contracts `a * b + c` anyway, so both copies perform
    /// the same IEEE-754 operations in the same order (a test compares them).
    pub fn run_traced<T: TraceSink>(
        &self,
        sc: &Scenario,
        ws: &mut Workspace,
        sink: &mut T,
    ) -> Result<Metrics, Diverged> {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: `run_avx2` is only unsafe to call on a CPU without AVX2, the one feature
            // it is compiled with, and AVX2 was detected just above.
            #[allow(unsafe_code)]
            return unsafe { self.run_avx2(sc, ws, sink) };
        }
        self.run_shaped(sc, ws, sink)
    }

    /// [`Simulator::run_traced`] on the baseline instruction set whatever the CPU offers
    /// (for the test that both builds of the step loop agree bit for bit).
    #[doc(hidden)]
    pub fn run_traced_baseline<T: TraceSink>(
        &self,
        sc: &Scenario,
        ws: &mut Workspace,
        sink: &mut T,
    ) -> Result<Metrics, Diverged> {
        self.run_shaped(sc, ws, sink)
    }

    /// The step loop compiled for AVX2 (callers check the CPU first).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    #[allow(unsafe_code)]
    unsafe fn run_avx2<T: TraceSink>(
        &self,
        sc: &Scenario,
        ws: &mut Workspace,
        sink: &mut T,
    ) -> Result<Metrics, Diverged> {
        self.run_shaped(sc, ws, sink)
    }

    /// Picks the step loop compiled for this simulator's shape. The common shapes (no internal
    /// damper states; no damper or the four of the default layout) are compiled for their
    /// sizes: stack arrays, unrolled loops, no bounds checks.
    #[inline(always)]
    fn run_shaped<T: TraceSink>(
        &self,
        sc: &Scenario,
        ws: &mut Workspace,
        sink: &mut T,
    ) -> Result<Metrics, Diverged> {
        match (self.state_len(), self.dampers()) {
            (6, 0) => self.run_core::<6, 0, T>(sc, ws, sink),
            (6, 4) => self.run_core::<6, 4, T>(sc, ws, sink),
            (6, _) => self.run_core::<6, ANY, T>(sc, ws, sink),
            _ => self.run_core::<0, ANY, T>(sc, ws, sink),
        }
    }

    /// The step loop. `N > 0` is the state length known at compile time (stack buffers),
    /// `N = 0` uses the workspace's vectors; `D` is the number of dampers, or [`ANY`] for a
    /// count known only at run time. Per-damper signals always live on the stack. Inlined into
    /// each instruction-set copy of the loop.
    #[inline(always)]
    fn run_core<const N: usize, const D: usize, T: TraceSink>(
        &self,
        sc: &Scenario,
        ws: &mut Workspace,
        sink: &mut T,
    ) -> Result<Metrics, Diverged> {
        let nd = if D == ANY { self.dampers() } else { D };
        debug_assert_eq!(nd, self.dampers());
        // validated in the config; the bound lets the compiler drop the index checks
        let nd = nd.min(MAX_DAMPERS);
        let ni = self.damper.internal_states();
        let n_state = self.state_len();
        if !ws.fits(n_state) {
            *ws = Workspace::new(n_state);
        }
        let Workspace { x, rk } = ws;
        let mut stack = [[0.0_f64; N]; 6];
        let [sx, sk1, sk2, sk3, sk4, stmp] = &mut stack;
        let (x, mut kbuf, tmp): (&mut [f64], [&mut [f64]; 4], &mut [f64]) = if N > 0 {
            (
                &mut sx[..],
                [&mut sk1[..], &mut sk2[..], &mut sk3[..], &mut sk4[..]],
                &mut stmp[..],
            )
        } else {
            let (k, t) = rk.buffers();
            let [a, b, c, d] = k;
            (
                &mut x[..],
                [&mut a[..], &mut b[..], &mut c[..], &mut d[..]],
                t,
            )
        };
        x.fill(0.0);
        // per damper: positions, feedback choice and every signal of the step
        let mut px = [0.0_f64; MAX_DAMPERS];
        let mut py = [0.0_f64; MAX_DAMPERS];
        let mut body_fb = [false; MAX_DAMPERS];
        let mut stiff = [0.0_f64; MAX_DAMPERS];
        for (d, s) in self.sites.iter().take(nd).enumerate() {
            (px[d], py[d], body_fb[d], stiff[d]) = (s.x, s.y, s.body_feedback, s.stiffness);
        }
        // transmitted force (spec §4.6): the rubber damping that acts in this run
        let ml = self.mount_lines;
        let nm = ml.n.min(MAX_DAMPERS);
        let mut mc = ml.c;
        if nd > 0 && self.replace_passive_damping {
            mc = [0.0; MAX_DAMPERS];
        }
        let dampers_at_mounts = self.per_mount_dampers;
        let mut ft = [0.0_f64; MAX_DAMPERS];
        let mut held = [Held::default(); MAX_DAMPERS];
        let mut current = [0.0_f64; MAX_DAMPERS];
        let mut i_cmd = [0.0_f64; MAX_DAMPERS];
        let mut w = [self.branch.initial_weight(); MAX_DAMPERS];
        let mut acc = [0.0_f64; MAX_DAMPERS];
        let mut v = [0.0_f64; MAX_DAMPERS];
        let mut f_meas = [0.0_f64; MAX_DAMPERS];
        let mut f_des = [f64::NAN; MAX_DAMPERS];
        let mut outer = [OuterState::default(); MAX_DAMPERS];
        let mut pi = [0.0_f64; MAX_DAMPERS];
        let mut parts = [(0.0_f64, 0.0_f64); MAX_DAMPERS];
        let mut read = ControlRead::default();

        let dt = self.sim.dt_s;
        let steps = self.sim.steps();
        let mut clock = sensing::ControlClock::new(&self.sim);
        let dt_c = clock.period();
        let n0 = (self.sim.window_s[0] / dt).round() as usize;
        let n1 = ((self.sim.window_s[1] / dt).round() as usize).min(steps);
        let lag = (self.coil_rate * dt).min(1.0);
        let has_lag = self.coil_rate > 0.0;
        let (slewed, slew_step) = (self.slew.is_finite(), self.slew * dt);
        let mut driver = [0.0_f64; MAX_DAMPERS];
        let mut drive = Drive::new(&sc.excitation, dt);
        let mut sensors = sensing::Sensors::new(&self.sensors, dt_c, sc.noise_seed);
        let two_pi = 2.0 * std::f64::consts::PI;

        let mut m = Accum::default();
        let mut acc_body = [0.0_f64; 3];
        let uses_branch = self.damper.uses_branch();
        let use_bank = self.bank_eligible && nd > 0;
        let mut bank = PolyBank {
            v_lim: self.v_lim,
            ..PolyBank::default()
        };

        for k in upto(steps) {
            let t = k as f64 * dt;
            // 1. mount velocities
            for d in upto(nd) {
                v[d] = x[3] + px[d] * x[4] + py[d] * x[5];
            }
            // 2.–3. outer loop and force tracking, once per control period, on what the
            // sensors read
            let ticked = clock.tick(k);
            if ticked {
                sensors.sample(nd);
                let speed = sensors.read(sensing::SPEED, 0, sc.excitation.kinematics(t).1 / two_pi);
                if T::RECORDS {
                    read.speed_hz = speed;
                }
                for d in upto(nd) {
                    let (a, vel, disp) = if body_fb[d] {
                        (acc_body[0], x[3], x[0])
                    } else {
                        (acc[d], v[d], x[0] + px[d] * x[1] + py[d] * x[2])
                    };
                    let sig = Signals {
                        acc: sensors.read(sensing::ACC, d, a),
                        vel: sensors.read(sensing::VEL, d, vel),
                        disp: sensors.read(sensing::DISP, d, disp),
                        stiffness: stiff[d],
                        speed_hz: speed,
                    };
                    if T::RECORDS {
                        (read.acc[d], read.vel[d], read.disp[d]) = (sig.acc, sig.vel, sig.disp);
                        read.force[d] = f64::NAN;
                    }
                    match self.outer.step(&mut outer[d], &sig, dt_c) {
                        Command::Current(c) => {
                            f_des[d] = f64::NAN;
                            i_cmd[d] = c.clamp(0.0, self.i_max);
                        }
                        Command::Force(fd) => {
                            f_des[d] = fd;
                            // the force loop's velocity is the mount's own, measured
                            let vm = sensors.read(sensing::VEL, d, v[d]);
                            let fm = sensors.read(sensing::FORCE, d, f_meas[d]);
                            if T::RECORDS {
                                read.force[d] = fm;
                            }
                            i_cmd[d] = self.force_pi.step(&mut pi[d], fd, fm, vm, dt_c);
                        }
                    }
                }
            }
            // 4. current driver (slew limit) and coil lag; the held current fixes the
            // damper's per-step coefficients
            for d in upto(nd) {
                let target = if slewed {
                    driver[d] += (i_cmd[d] - driver[d]).clamp(-slew_step, slew_step);
                    driver[d]
                } else {
                    i_cmd[d]
                };
                if has_lag {
                    current[d] += lag * (target - current[d]);
                } else {
                    current[d] = target;
                }
            }
            if use_bank {
                bank.load(&self.bank_lines, nd, &current, &w);
            } else {
                for d in upto(nd) {
                    self.damper.hold(current[d], &mut held[d]);
                }
            }
            let bank_ref = if use_bank { Some(&bank) } else { None };
            // 5. RK4 with the excitation at t, t+dt/2 and t+dt
            let gens = drive.stages(&self.plant, t);
            {
                let [a, b, c, d] = &mut kbuf;
                rk4::step_with(
                    x,
                    [&mut **a, &mut **b, &mut **c, &mut **d],
                    &mut *tmp,
                    dt,
                    StageRhs {
                        sim: self,
                        nd,
                        ni,
                        gens: &gens,
                        held: &held[..nd],
                        w: &w[..nd],
                        bank: bank_ref,
                    },
                );
            }
            // divergence: non-finite or beyond the configured bounds
            let t1 = t + dt;
            let sum: f64 = x.iter().sum();
            if !sum.is_finite() {
                return Err(Diverged {
                    t: t1,
                    reason: DivergenceReason::NonFinite,
                });
            }
            if x[0].abs() > self.sim.max_displacement_m {
                return Err(Diverged {
                    t: t1,
                    reason: DivergenceReason::Displacement {
                        value: x[0].abs(),
                        bound: self.sim.max_displacement_m,
                    },
                });
            }
            let ang = x[1].abs().max(x[2].abs());
            if ang > self.sim.max_angle_rad {
                return Err(Diverged {
                    t: t1,
                    reason: DivergenceReason::Angle {
                        value: ang,
                        bound: self.sim.max_angle_rad,
                    },
                });
            }
            // 6. accelerations at t+dt with the held currents and branches
            acc_body = self.rhs(
                nd,
                ni,
                x,
                gens[2],
                &held[..nd],
                &w[..nd],
                &mut *tmp,
                Some(&mut parts[..nd]),
                bank_ref,
            );
            // 7. branch weights, then measured forces at the end of the step
            for d in upto(nd) {
                acc[d] = acc_body[0] + px[d] * acc_body[1] + py[d] * acc_body[2];
                if uses_branch {
                    w[d] = self.branch.weight(acc[d], w[d]);
                }
                v[d] = x[3] + px[d] * x[4] + py[d] * x[5];
                // same state and current as step 6, only the branch weight moved
                f_meas[d] = parts[d].0 + w[d] * parts[d].1;
            }
            // 8. samples
            let kk = k + 1;
            let in_window = kk > n0 && kk <= n1;
            let mut ft_total = 0.0;
            if in_window || T::RECORDS {
                // F_T,i = k z_i + c ż_i + F_mr,i at x_new, with F_mr,i = F_meas,i of step 7.
                // In lanes of four over fixed arrays, so it vectorises like the damper bank;
                // padding mounts have k = c = 0 and no damper force, so they add exact zeros
                // and the sums keep mount order.
                let (x0, x1, x2, x3, x4, x5) = (x[0], x[1], x[2], x[3], x[4], x[5]);
                for c in upto(nm.div_ceil(LANES).min(CHUNKS)) {
                    let mut lane = [0.0_f64; LANES];
                    for l in upto(LANES) {
                        let j = c * LANES + l;
                        let z = x0 + ml.x[j] * x1 + ml.y[j] * x2;
                        let zd = x3 + ml.x[j] * x4 + ml.y[j] * x5;
                        let at = if dampers_at_mounts { f_meas[j] } else { 0.0 };
                        lane[l] = ml.k[j] * z + mc[j] * zd + at;
                    }
                    for l in upto(LANES) {
                        ft[c * LANES + l] = lane[l];
                        ft_total += lane[l];
                    }
                }
                if !dampers_at_mounts {
                    for d in upto(nd) {
                        ft_total += f_meas[d];
                    }
                }
            }
            if in_window {
                m.add(
                    &acc_body,
                    &current[..nd],
                    &v[..nd],
                    &f_meas[..nd],
                    &f_des[..nd],
                    self.v_lim,
                );
                m.add_transmitted(ft_total, &ft, nm);
            }
            if T::RECORDS {
                sink.record(&TraceStep {
                    t: t1,
                    x,
                    acc: &acc_body,
                    v: &v[..nd],
                    f: &f_meas[..nd],
                    i: &current[..nd],
                    i_cmd: &i_cmd[..nd],
                    f_des: &f_des[..nd],
                    ft: &ft[..nm],
                    ft_total,
                    read: ticked.then_some(&read),
                });
            }
        }
        Ok(m.finish(nd, nm))
    }
}
