//! Spencer's modified Bouc–Wen model fitted to a record, as Spencer et al. (1997) wrote it:
//! the command filter η and the accumulator's preload are parameters beside the eleven of
//! the force law, and n is free or fixed. Every candidate is driven along the record by
//! [`super::predict::drive`] (the same path as the report and `mrtune score`), and the cost is
//! the RMS force error. The search is the engine's (CMA-ES by default), started at the
//! published SD-1000 parameters scaled to the record's force level.
//!
//! # References
//! - B. F. Spencer Jr., S. J. Dyke, M. K. Sain, J. D. Carlson, "Phenomenological model for
//!   magnetorheological dampers", J. Eng. Mech. 123(3) (1997) 230–238,
//!   doi:10.1061/(ASCE)0733-9399(1997)123:3(230).

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::data::Sample;
use super::predict::{rms_error, Drive};
use crate::config::{BoucWenConfig, DamperConfig, DamperModelConfig, TestMachine};
use crate::ga::{
    Algorithm, Engine, Evaluation, GaConfig, GaResult, Gene, GeneSet, Observer, Problem, Scale,
    Termination,
};
use crate::model::DamperModel;

/// Spencer's published SD-1000 parameters in SI (N, m, V): c0a, c0b, k0, c1a, c1b, k1, αa,
/// αb, γ, β, A, n, η, the preload −k1·x0, and no measured inertia.
pub const SD1000: [f64; 15] = [
    2.10e3,
    3.50e2,
    4.69e3,
    2.83e4,
    2.95e2,
    5.00e2,
    1.40e4,
    6.95e4,
    3.63e6,
    3.63e6,
    301.0,
    2.0,
    190.0,
    -5.00e2 * 0.143,
    0.0,
];

/// Peak force of the SD-1000 record Spencer's parameters were identified on, about \[N\]: the
/// force scale of [`SD1000`].
const SD1000_PEAK_N: f64 = 1900.0;

const NAMES: [(&str, &str); 15] = [
    ("c0a", "N·s/m"),
    ("c0b", "N·s/(m·V)"),
    ("k0", "N/m"),
    ("c1a", "N·s/m"),
    ("c1b", "N·s/(m·V)"),
    ("k1", "N/m"),
    ("alpha_a", "N/m"),
    ("alpha_b", "N/(m·V)"),
    ("gamma", "1/m²"),
    ("beta", "1/m²"),
    ("a", "-"),
    ("n", "-"),
    ("coil_lag_per_s", "1/s"),
    ("preload_n", "N"),
    ("inertia_kg", "kg"),
];

/// Settings of a Bouc–Wen fit (`[fit]` of a fit config).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoucWenFit {
    /// The exponent n: a value fixes it, absent leaves it free in [1, 4].
    #[serde(default = "default_n")]
    pub n: Option<f64>,
    /// The command filter η [1/s]: a value fixes it, absent fits it in [20, 2000].
    #[serde(default)]
    pub coil_lag_per_s: Option<f64>,
    /// Fit the preload (a constant force offset) as well.
    #[serde(default = "yes")]
    pub preload: bool,
    /// The force the damper rests at when nothing moves \[N\], if the data's documentation
    /// gives it and the record never rests: the preload is then not fitted but set so that the
    /// model rests there at the record's mean displacement, F₀ = F_rest − k1·x̄.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rest_force_n: Option<f64>,
    /// Fit the measured inertia m·ẍ (the mass between the load cell and the moving end).
    #[serde(default = "yes")]
    pub inertia: bool,
    /// Command voltage per coil current [V/A]: the model's u = volts_per_amp · I. Not a key
    /// of its own: `fit` sets it from the data's `[data] volts_per_amp`.
    #[serde(skip, default = "one")]
    pub volts_per_amp: f64,
    /// Candidates per generation (the first λ of CMA-ES).
    #[serde(default = "default_population")]
    pub population: usize,
    /// Evaluation budget.
    #[serde(default = "default_evaluations")]
    pub max_evaluations: u64,
    /// Search algorithm (default CMA-ES with σ0 = 0.1 and IPOP restarts).
    #[serde(default = "default_algorithm")]
    pub algorithm: Algorithm,
    #[serde(default = "one_u64")]
    pub seed: u64,
}

fn default_n() -> Option<f64> {
    Some(2.0)
}
fn yes() -> bool {
    true
}
fn one() -> f64 {
    1.0
}
fn one_u64() -> u64 {
    1
}
fn default_population() -> usize {
    16
}
fn default_evaluations() -> u64 {
    3000
}
/// IPOP with the passive update and reflected bounds: on the SD-1000 record (seed 1, 3000
/// evaluations) it fits to 129.382 N RMS, the BIPOP, active, projected default to 129.768 N;
/// it is also the form `configs/dampers/sd1000_mount.toml` was fitted with.
fn default_algorithm() -> Algorithm {
    use crate::ga::cmaes::{BoundHandling, CmaesConfig, RestartPolicy};
    Algorithm::Cmaes(CmaesConfig {
        sigma0: 0.1,
        restarts: RestartPolicy::Ipop,
        active: false,
        bounds: BoundHandling::Reflect,
        ..Default::default()
    })
}

impl Default for BoucWenFit {
    fn default() -> Self {
        BoucWenFit {
            n: default_n(),
            coil_lag_per_s: None,
            preload: true,
            rest_force_n: None,
            inertia: true,
            volts_per_amp: 1.0,
            population: default_population(),
            max_evaluations: default_evaluations(),
            algorithm: default_algorithm(),
            seed: 1,
        }
    }
}

impl BoucWenFit {
    /// The problem with a setting, if any, naming the key.
    pub fn check(&self) -> Option<String> {
        if let Some(n) = self.n {
            if !(n.is_finite() && (0.5..=10.0).contains(&n)) {
                return Some(format!("n = {n}: must be in [0.5, 10]"));
            }
        }
        if let Some(e) = self.coil_lag_per_s {
            if !(e.is_finite() && e >= 0.0) {
                return Some(format!("coil_lag_per_s = {e}: must be >= 0"));
            }
        }
        if let Some(r) = self.rest_force_n {
            if !r.is_finite() {
                return Some(format!("rest_force_n = {r}: must be finite"));
            }
        }
        if !(self.volts_per_amp.is_finite() && self.volts_per_amp > 0.0) {
            return Some(format!(
                "volts_per_amp = {}: must be > 0",
                self.volts_per_amp
            ));
        }
        if !(2..=10_000).contains(&self.population) {
            return Some(format!(
                "population = {}: must be in [2, 10000]",
                self.population
            ));
        }
        if !(1..=10_000_000).contains(&self.max_evaluations) {
            return Some(format!(
                "max_evaluations = {}: must be in [1, 10000000]",
                self.max_evaluations
            ));
        }
        None
    }
}

/// The genes: force-type parameters two decades either side of the SD-1000's scaled to the
/// record's peak force, the shape parameters over their usual decades, log-scaled; n, η, the
/// preload and the measured inertia free or frozen as set.
pub fn genes(s: &[Sample], f: &BoucWenFit) -> (GeneSet, Vec<f64>) {
    let peak = s
        .iter()
        .map(|x| x.force.abs())
        .fold(0.0, f64::max)
        .max(1e-6);
    let sf = peak / SD1000_PEAK_N;
    let mut start = SD1000.to_vec();
    for (k, v) in start.iter_mut().enumerate() {
        if k < 8 {
            *v *= sf;
        }
    }
    start[13] = 0.0;
    let mut g = Vec::new();
    for (k, &(name, unit)) in NAMES.iter().enumerate() {
        let r = start[k];
        g.push(match k {
            0..=7 => Gene::real(name, unit, r / 100.0, r * 100.0, Scale::Log),
            8 | 9 => Gene::real(name, unit, 1e4, 1e8, Scale::Log),
            10 => Gene::real(name, unit, 10.0, 3e3, Scale::Log),
            11 => match f.n {
                Some(n) => Gene::frozen(name, unit, n),
                None => Gene::real(name, unit, 1.0, 4.0, Scale::Linear),
            },
            12 => match f.coil_lag_per_s {
                Some(e) => Gene::frozen(name, unit, e),
                None => Gene::real(name, unit, 20.0, 2000.0, Scale::Log),
            },
            13 => {
                if f.preload && f.rest_force_n.is_none() {
                    Gene::real(name, unit, -0.5 * peak, 0.5 * peak, Scale::Linear)
                } else {
                    Gene::frozen(name, unit, 0.0)
                }
            }
            _ => {
                if f.inertia {
                    Gene::real(name, unit, 0.0, 50.0 * sf, Scale::Linear)
                } else {
                    Gene::frozen(name, unit, 0.0)
                }
            }
        });
    }
    if let Some(n) = f.n {
        start[11] = n;
    }
    if let Some(e) = f.coil_lag_per_s {
        start[12] = e;
    }
    (
        GeneSet {
            genes: g,
            ordered: vec![],
        },
        start,
    )
}

/// Where the model must rest: the force and the displacement (see
/// [`BoucWenFit::rest_force_n`]).
pub type Rest = Option<(f64, f64)>;

/// The damper of a genome.
pub fn damper_of(g: &[f64], volts_per_amp: f64, i_max_a: f64, rest: Rest) -> DamperConfig {
    DamperConfig {
        i_max_a,
        coil_lag_per_s: g[12],
        slew_limit_a_per_s: None,
        test_machine: TestMachine {
            preload_n: match rest {
                Some((f, x)) => f - g[5] * x,
                None => g[13],
            },
            inertia_kg: g[14],
            cutoff_hz: None,
        },
        model: DamperModelConfig::BoucWen(BoucWenConfig {
            force_scale: 1.0,
            volts_per_amp,
            c0a: g[0],
            c0b: g[1],
            k0: g[2],
            c1a: g[3],
            c1b: g[4],
            k1: g[5],
            alpha_a: g[6],
            alpha_b: g[7],
            gamma: g[8],
            beta: g[9],
            a: g[10],
            n: g[11],
        }),
    }
}

/// The fit as an engine problem: RMS force error of the record.
pub struct BoucWenProblem<'a> {
    pub genes: GeneSet,
    pub samples: &'a [Sample],
    pub volts_per_amp: f64,
    pub rest: Rest,
}

impl Problem for BoucWenProblem<'_> {
    fn genes(&self) -> &GeneSet {
        &self.genes
    }
    fn evaluate(&self, g: &[f64]) -> Evaluation {
        let d = damper_of(g, self.volts_per_amp, 1.0, self.rest);
        let m = DamperModel::from(&d.model);
        match rms_error(&m, &Drive::of(&d), self.samples) {
            Ok(rms) if rms.is_finite() => Evaluation::feasible(rms),
            Ok(_) => Evaluation::failed(1.0, "non-finite force"),
            Err(e) => Evaluation::failed(1.0, format!("internal states diverged at {} s", e.t)),
        }
    }
}

/// Result of a Bouc–Wen fit.
#[derive(Debug, Clone)]
pub struct Fitted {
    pub damper: DamperConfig,
    pub result: GaResult,
}

/// Fits the model to the samples. The first generation is the start point and small
/// perturbations of it (seeded), so the search begins at the scaled published damper.
pub fn fit(
    s: &[Sample],
    f: &BoucWenFit,
    i_max_a: f64,
    observer: &mut dyn Observer,
) -> Result<Fitted, String> {
    let (gs, start) = genes(s, f);
    let rest = f.rest_force_n.map(|r| {
        let xm = s.iter().map(|x| x.x).sum::<f64>() / s.len().max(1) as f64;
        (r, xm)
    });
    let p = BoucWenProblem {
        genes: gs.clone(),
        samples: s,
        volts_per_amp: f.volts_per_amp,
        rest,
    };
    let free = gs.free();
    let mut rng = crate::ga::stream(f.seed, 0, 0, 0xF17_5EED);
    let mut seeds = vec![start.clone()];
    for _ in 1..f.population {
        let mut g = start.clone();
        for &i in &free {
            let u = gs.genes[i].to_unit(g[i]) + 0.02 * (rng.gen::<f64>() - 0.5);
            g[i] = gs.genes[i].from_unit(u.clamp(0.0, 1.0));
        }
        seeds.push(g);
    }
    let cfg = GaConfig {
        population: f.population,
        algorithm: f.algorithm,
        termination: Termination {
            max_evaluations: Some(f.max_evaluations),
            ..Termination::default()
        },
        ..GaConfig::default()
    };
    let mut e = Engine::new(cfg, gs, f.seed, &seeds).map_err(|e| e.to_string())?;
    let result = e.run(&p, observer, None);
    let best = result
        .best
        .eval
        .is_feasible()
        .then(|| result.best.genes.clone())
        .ok_or("no candidate stayed finite on the record")?;
    Ok(Fitted {
        damper: damper_of(&best, f.volts_per_amp, i_max_a, rest),
        result,
    })
}
