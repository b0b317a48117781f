//! The whole controller of a gain set, for tools outside mrtune: its values by name (shared
//! with the C header of `c_export.rs`), a MATLAB script with a struct and `Simulink.Parameter`
//! objects, and a Fuzzy Logic Toolbox `.fis` of the fuzzy scheduler.
//!
//! Every number is written as Rust's shortest round-trip text, so a reader that parses it back
//! gets the same bits. The controller's fields come from its serialised config (the same text
//! `best.json` holds), so a field added to a controller is exported without a change here.

use serde_json::Value;

use mrtune::config::{ControllerConfig, FuzzyInputs, FuzzyPidConfig};
use mrtune::objective::run::GainSet;
use mrtune::sim::sensing::ControlClock;
use mrtune::sim::Simulator;

/// One exported value.
#[derive(Debug, Clone, PartialEq)]
pub enum Leaf {
    Num(f64),
    Vector(Vec<f64>),
    Matrix(Vec<Vec<f64>>),
    Text(String),
    Bool(bool),
}

/// Shortest text that parses back to exactly `x`.
pub(super) fn num(x: f64) -> String {
    if x.is_finite() {
        format!("{x:?}")
    } else if x.is_nan() {
        "NAN".into()
    } else if x > 0.0 {
        "INFINITY".into()
    } else {
        "-INFINITY".into()
    }
}

fn flatten(v: &Value, path: &str, out: &mut Vec<(String, Leaf)>) {
    let join = |k: &str| {
        if path.is_empty() {
            k.to_string()
        } else {
            format!("{path}_{k}")
        }
    };
    match v {
        Value::Null => {}
        Value::Bool(b) => out.push((path.into(), Leaf::Bool(*b))),
        Value::Number(n) => out.push((path.into(), Leaf::Num(n.as_f64().unwrap_or(f64::NAN)))),
        Value::String(s) => out.push((path.into(), Leaf::Text(s.clone()))),
        Value::Array(a) => {
            if a.iter().all(Value::is_number) {
                let xs = a.iter().filter_map(Value::as_f64).collect();
                out.push((path.into(), Leaf::Vector(xs)));
            } else if !a.is_empty()
                && a.iter().all(|r| {
                    r.as_array().is_some_and(|r| {
                        r.iter().all(Value::is_number)
                            && r.len() == a[0].as_array().map_or(0, |x| x.len())
                    })
                })
            {
                let m = a
                    .iter()
                    .map(|r| {
                        r.as_array()
                            .into_iter()
                            .flatten()
                            .filter_map(Value::as_f64)
                            .collect()
                    })
                    .collect();
                out.push((path.into(), Leaf::Matrix(m)));
            } else {
                for (i, x) in a.iter().enumerate() {
                    flatten(x, &join(&(i + 1).to_string()), out);
                }
            }
        }
        Value::Object(m) => {
            for (k, x) in m {
                flatten(x, &join(k), out);
            }
        }
    }
}

/// The per-rule gains of a fuzzy PID (row: acceleration set, column: velocity set), each
/// rule's label or λ already resolved against the output constants.
pub fn rule_gains(f: &FuzzyPidConfig) -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
    let map = |rules: &Vec<Vec<mrtune::config::Rule>>, out: &[f64; 3]| {
        rules
            .iter()
            .map(|r| r.iter().map(|x| x.output(out)).collect())
            .collect()
    };
    (map(&f.kp_rules, &f.kp_out), map(&f.ki_rules, &f.ki_out))
}

/// Every value the controller needs, by name: the controller's own fields (a fuzzy PID's rule
/// tables resolved to gains), the force loop, the control period and the coil range.
pub fn controller_leaves(g: &GainSet) -> Vec<(String, Leaf)> {
    let mut out = Vec::new();
    let mut v = serde_json::to_value(&g.controller_config).unwrap_or(Value::Null);
    if let Value::Object(m) = &mut v {
        m.remove("kind");
        if let ControllerConfig::FuzzyPid(_) = g.controller_config {
            m.remove("kp_rules");
            m.remove("ki_rules");
        }
    }
    let mut ctrl = Vec::new();
    flatten(&v, "", &mut ctrl);
    if let ControllerConfig::FuzzyPid(f) = &g.controller_config {
        let (kp, ki) = rule_gains(f);
        ctrl.push(("kp_rule_gain".into(), Leaf::Matrix(kp)));
        ctrl.push(("ki_rule_gain".into(), Leaf::Matrix(ki)));
        // fields at their defaults are left out of the serialised config
        if !v.get("inputs").is_some_and(Value::is_string) {
            ctrl.push(("inputs".into(), Leaf::Text("signed".into())));
        }
        if v.get("envelope_tau_s").is_none() {
            ctrl.push(("envelope_tau_s".into(), Leaf::Num(f.envelope_tau_s)));
        }
    }
    if let ControllerConfig::Scheduled(c) = &g.controller_config {
        if v.get("hysteresis").is_none() {
            ctrl.push(("hysteresis".into(), Leaf::Num(c.hysteresis)));
        }
    }
    out.extend(ctrl.into_iter().map(|(k, l)| (format!("ctrl_{k}"), l)));
    out.push((
        "force_kp_a_per_n".into(),
        Leaf::Num(g.force_tracking.kp_a_per_n),
    ));
    out.push((
        "force_ki_a_per_n_s".into(),
        Leaf::Num(g.force_tracking.ki_a_per_n_s),
    ));
    // the rig the controller was tuned on: the objective's step, sampling and driver
    let rig = g.tuned_rig();
    let s = &rig.simulation;
    out.push((
        "control_period_s".into(),
        Leaf::Num(ControlClock::new(s).period()),
    ));
    out.push(("integration_step_s".into(), Leaf::Num(s.dt_s)));
    out.push(("i_max_a".into(), Leaf::Num(rig.damper.i_max_a)));
    out.push((
        "coil_lag_per_s".into(),
        Leaf::Num(rig.damper.coil_lag_per_s),
    ));
    out.push((
        "slew_limit_a_per_s".into(),
        Leaf::Num(rig.damper.slew_limit_a_per_s.unwrap_or(f64::INFINITY)),
    ));
    out
}

/// Where the dampers sit and what each works against, from the tuned rig: name, position
/// (x, y) on the body \[m\], the stiffness its balance law uses \[N/m\], and whether its
/// controller reads the body's signals instead of its own mount's.
pub struct DamperSite {
    pub name: String,
    pub x: f64,
    pub y: f64,
    pub stiffness: f64,
    pub reads_body: bool,
}

/// The dampers of a gain set's tuned rig, named by mount where there is one per mount.
pub fn damper_sites(g: &GainSet) -> Vec<DamperSite> {
    let sim = Simulator::from(&g.tuned_rig());
    // the same names as the trace's and the MAT-file's columns
    super::simulate::damper_names(&sim)
        .into_iter()
        .zip(&sim.sites)
        .map(|(name, s)| DamperSite {
            name,
            x: s.x,
            y: s.y,
            stiffness: s.stiffness,
            reads_body: s.body_feedback,
        })
        .collect()
}

/// The unit a field's name ends in, as a Simulink unit string ("" when unknown).
pub(super) fn unit_of(name: &str) -> &'static str {
    const SUFFIXES: [(&str, &str); 11] = [
        ("_a_per_n_s", "A/(N*s)"),
        ("_a_per_n", "A/N"),
        ("_n_s_per_m", "N*s/m"),
        ("_per_s", "1/s"),
        ("_m_s2", "m/s^2"),
        ("_m_s", "m/s"),
        ("_hz", "Hz"),
        ("_rad", "rad"),
        ("_a", "A"),
        ("_s", "s"),
        ("_n", "N"),
    ];
    for (s, u) in SUFFIXES {
        if name.ends_with(s) {
            return u;
        }
    }
    match name {
        "ctrl_kp" | "ctrl_kp_out" | "ctrl_kp_rule_gain" => "kg",
        "ctrl_ki" | "ctrl_ki_out" | "ctrl_ki_rule_gain" => "N*s/m",
        "ctrl_kd" => "kg*s",
        _ => "",
    }
}

pub(super) fn c_name(path: &str) -> String {
    let s: String = path
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_uppercase()
            } else {
                '_'
            }
        })
        .collect();
    format!("MRTUNE_{s}")
}

pub(super) fn ascii(u: &str) -> String {
    u.replace('·', "*").replace('²', "^2")
}

fn m_value(leaf: &Leaf) -> String {
    match leaf {
        Leaf::Num(x) => m_num(*x),
        Leaf::Bool(b) => if *b { "true" } else { "false" }.into(),
        Leaf::Text(t) => format!("'{}'", t.replace('\'', "''")),
        Leaf::Vector(v) => format!(
            "[{}]",
            v.iter().map(|x| m_num(*x)).collect::<Vec<_>>().join(", ")
        ),
        Leaf::Matrix(m) => format!(
            "[{}]",
            m.iter()
                .map(|r| r.iter().map(|x| m_num(*x)).collect::<Vec<_>>().join(", "))
                .collect::<Vec<_>>()
                .join("; ")
        ),
    }
}

fn m_num(x: f64) -> String {
    if x.is_finite() {
        format!("{x:?}")
    } else if x.is_nan() {
        "NaN".into()
    } else if x > 0.0 {
        "Inf".into()
    } else {
        "-Inf".into()
    }
}

/// A MATLAB script: the struct `gains` (tuned parameters and the whole controller under
/// `gains.controller`), and, where Simulink is installed, one `Simulink.Parameter` per value
/// (`MRTUNE_<NAME>`, with unit and description) for a Simulink model's workspace.
pub fn matlab_script(g: &GainSet, provenance: &str) -> String {
    let kind = g.controller.name();
    let mut s = format!(
        "% {provenance}\n% Defines the struct `gains` (units in the comments) and, with Simulink, one\n% Simulink.Parameter per value named MRTUNE_<NAME>.\ngains = struct();\ngains.controller_kind = '{kind}';\n"
    );
    for p in &g.parameters {
        s.push_str(&format!(
            "gains.{} = {};  % [{}]{}\n",
            ident(&p.name),
            m_num(p.value),
            ascii(&p.unit),
            if p.tuned { "" } else { " frozen" }
        ));
    }
    let leaves = controller_leaves(g);
    s.push_str("% the whole controller, the force loop, the control period and the coil range\n");
    if matches!(g.controller_config, ControllerConfig::FuzzyPid(_)) {
        s.push_str("% rule tables (kp_rule_gain, ki_rule_gain): row j = acceleration set j (centre\n% accel_breakpoints(j)), column k = velocity set k (centre vel_breakpoints(k))\n");
    }
    for (k, leaf) in &leaves {
        let u = unit_of(k);
        let field = match k.strip_prefix("ctrl_") {
            Some(c) => format!("controller.{c}"),
            None => k.clone(),
        };
        s.push_str(&format!(
            "gains.{} = {};{}\n",
            field,
            m_value(leaf),
            if u.is_empty() {
                String::new()
            } else {
                format!("  % [{u}]")
            }
        ));
    }
    let sites = damper_sites(g);
    s.push_str("% the dampers in mrtune's order: damper d at (x, y) on the body, where its mount's\n% displacement is z + x*theta + y*phi; the stiffness it works against\n");
    s.push_str(&format!(
        "gains.dampers.names = {{{}}};\ngains.dampers.x_m = [{}];  % [m]\ngains.dampers.y_m = [{}];  % [m]\ngains.dampers.stiffness_n_per_m = [{}];  % [N/m]\ngains.dampers.reads_body = [{}];\n",
        sites.iter().map(|d| format!("'{}'", d.name.replace('\'', "''"))).collect::<Vec<_>>().join(", "),
        sites.iter().map(|d| m_num(d.x)).collect::<Vec<_>>().join(", "),
        sites.iter().map(|d| m_num(d.y)).collect::<Vec<_>>().join(", "),
        sites.iter().map(|d| m_num(d.stiffness)).collect::<Vec<_>>().join(", "),
        sites.iter().map(|d| if d.reads_body { "true" } else { "false" }).collect::<Vec<_>>().join(", "),
    ));
    s.push_str("if exist('Simulink.Parameter', 'class') == 8\n");
    let tuned: std::collections::BTreeSet<String> = g
        .parameters
        .iter()
        .filter(|p| p.tuned)
        .map(|p| p.name.clone())
        .collect();
    for p in &g.parameters {
        let n = c_name(&p.name);
        s.push_str(&format!(
            "    {n} = Simulink.Parameter({});\n    {n}.Unit = '{}';\n    {n}.Description = '{} of the {kind} controller ({}; mrtune)';\n",
            m_num(p.value),
            simulink_unit(&ascii(&p.unit)),
            p.name,
            if tuned.contains(&p.name) { "tuned" } else { "frozen" }
        ));
    }
    for (k, leaf) in &leaves {
        if matches!(leaf, Leaf::Text(_) | Leaf::Bool(_)) {
            continue;
        }
        let n = c_name(k);
        s.push_str(&format!(
            "    {n} = Simulink.Parameter({});\n    {n}.Unit = '{}';\n    {n}.Description = '{}';\n",
            m_value(leaf),
            simulink_unit(unit_of(k)),
            k.replace('_', " ")
        ));
    }
    s.push_str("end\n");
    s
}

fn simulink_unit(u: &str) -> String {
    if u.is_empty() || u == "-" {
        "1".into()
    } else {
        u.to_string()
    }
}

fn ident(name: &str) -> String {
    name.chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect()
}

/// A Fuzzy Logic Toolbox `.fis` (Sugeno, product AND, weighted average) of a fuzzy PID's
/// scheduler. Its inputs are the normalised, clipped signals: clip(z̈/A_n, −1, 1) and
/// clip(ż/V_n, −1, 1), or of their envelopes with envelope inputs, or of their engine-order
/// estimates with engine-order inputs. Each rule has its own constant output, so tuned λ
/// rules export exactly.
pub fn fis(g: &GainSet) -> Result<String, String> {
    let ControllerConfig::FuzzyPid(f) = &g.controller_config else {
        return Err(format!(
            "--format fis needs a fuzzy-pid gain set, not {}",
            g.controller.name()
        ));
    };
    let (kp, ki) = rule_gains(f);
    let (na, nv) = (f.accel_breakpoints.len(), f.vel_breakpoints.len());
    let nr = na * nv;
    let mut s = String::new();
    s.push_str(&format!(
        "[System]\nName='mrtune_fuzzy_pid'\nType='sugeno'\nVersion=2.0\nNumInputs=2\nNumOutputs=2\nNumRules={nr}\nAndMethod='prod'\nOrMethod='probor'\nImpMethod='prod'\nAggMethod='sum'\nDefuzzMethod='wtaver'\n\n"
    ));
    let input = |k: usize, name: &str, c: &[f64]| {
        let n = c.len();
        let mut t = format!("[Input{k}]\nName='{name}'\nRange=[-1 1]\nNumMFs={n}\n");
        for j in 0..n {
            // the outer sets saturate: shoulders from −3 to −2 and from 2 to 3 lie outside
            // the clipped input range [−1, 1], and keep a < b and c < d as the Fuzzy Logic
            // Toolbox and Octave's toolkit require of a trapmf
            let mf = if j == 0 {
                format!(
                    "'trapmf',[-3 -2 {} {}]",
                    m_num(c[0]),
                    m_num(c[1.min(n - 1)])
                )
            } else if j == n - 1 {
                format!("'trapmf',[{} {} 2 3]", m_num(c[n - 2]), m_num(c[n - 1]))
            } else {
                format!(
                    "'trimf',[{} {} {}]",
                    m_num(c[j - 1]),
                    m_num(c[j]),
                    m_num(c[j + 1])
                )
            };
            t.push_str(&format!("MF{}='set{}':{mf}\n", j + 1, j + 1));
        }
        t.push('\n');
        t
    };
    let (ia, iv) = match f.inputs {
        FuzzyInputs::Envelope => ("accel_envelope_normalised", "vel_envelope_normalised"),
        FuzzyInputs::EngineOrder => (
            "accel_engine_order_normalised",
            "vel_engine_order_normalised",
        ),
        FuzzyInputs::Signed => ("accel_normalised", "vel_normalised"),
    };
    s.push_str(&input(1, ia, &f.accel_breakpoints));
    s.push_str(&input(2, iv, &f.vel_breakpoints));
    let output = |k: usize, name: &str, table: &[Vec<f64>]| {
        let all: Vec<f64> = table.iter().flatten().copied().collect();
        let lo = all.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = all.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let hi = if hi > lo { hi } else { lo + 1.0 };
        let mut t = format!(
            "[Output{k}]\nName='{name}'\nRange=[{} {}]\nNumMFs={}\n",
            m_num(lo),
            m_num(hi),
            all.len()
        );
        for (r, x) in all.iter().enumerate() {
            t.push_str(&format!(
                "MF{}='r{}_{}':'constant',[{}]\n",
                r + 1,
                r / nv + 1,
                r % nv + 1,
                m_num(*x)
            ));
        }
        t.push('\n');
        t
    };
    s.push_str(&output(1, "kp_kg", &kp));
    s.push_str(&output(2, "ki_N_s_per_m", &ki));
    s.push_str("[Rules]\n");
    for j in 0..na {
        for k in 0..nv {
            let r = j * nv + k + 1;
            s.push_str(&format!("{} {}, {r} {r} (1) : 1\n", j + 1, k + 1));
        }
    }
    Ok(s)
}
