//! `export --format c`: a self-contained C99 header with every value of the controller, the
//! dampers' geometry, and `static inline` reference functions of the whole law of every family
//! (`mrtune_law`, `mrtune_control`, `mrtune_coil`), the same operations in the same order as
//! `control/`, so that a replay of a trace matches mrtune's currents (tests/it/clients.rs).

use mrtune::config::{
    BalanceMode, ControllerConfig, EnvelopeSignal, FuzzyInputs, ScheduleKind, SkyhookMode,
};
use mrtune::objective::run::GainSet;

use super::controller_export::{
    ascii, c_name, controller_leaves, damper_sites, num, unit_of, DamperSite, Leaf,
};

/// A C99 header: the tuned parameters, every value of the controller, and `static inline`
/// reference functions of the outer loop (PID and fuzzy PID) and the force-tracking PI.
pub fn c_header(g: &GainSet, provenance: &str) -> String {
    let kind = g.controller.name();
    let mut s = format!(
        "/* {provenance}\n *\n * The whole controller: the tuned parameters, every value of the controller (MRTUNE_CTRL_*),\n * the force loop, the control period and the coil range, and reference functions that\n * reproduce mrtune's control law step for step. Units in the comments. C99.\n */\n#ifndef MRTUNE_GAINS_H\n#define MRTUNE_GAINS_H\n\n#include <math.h>\n\n#define MRTUNE_CONTROLLER \"{kind}\"\n\n/* tuned (and frozen) parameters, as in best.json */\n"
    );
    for p in &g.parameters {
        s.push_str(&format!(
            "static const double {} = {};  /* [{}]{} */\n",
            c_name(&p.name),
            num(p.value),
            ascii(&p.unit),
            if p.tuned { "" } else { " frozen" }
        ));
    }
    s.push_str("\n/* the controller, the force loop and the drive */\n");
    for (k, leaf) in controller_leaves(g) {
        let n = c_name(&k);
        let u = unit_of(&k);
        let unit = if u.is_empty() {
            String::new()
        } else {
            format!("  /* [{u}] */")
        };
        match leaf {
            Leaf::Num(x) => s.push_str(&format!("static const double {n} = {};{unit}\n", num(x))),
            Leaf::Bool(b) => s.push_str(&format!("static const int {n} = {};\n", b as i32)),
            Leaf::Text(t) => s.push_str(&format!("#define {n} \"{}\"\n", t.replace('"', "'"))),
            Leaf::Vector(v) => s.push_str(&format!(
                "static const double {n}[{}] = {{{}}};{unit}\n",
                v.len().max(1),
                if v.is_empty() {
                    "0".into()
                } else {
                    v.iter().map(|x| num(*x)).collect::<Vec<_>>().join(", ")
                }
            )),
            Leaf::Matrix(m) => {
                let cols = m.first().map_or(1, |r| r.len().max(1));
                s.push_str(&format!(
                    "static const double {n}[{}][{cols}] = {{\n",
                    m.len().max(1)
                ));
                for r in &m {
                    s.push_str(&format!(
                        "    {{{}}},\n",
                        r.iter().map(|x| num(*x)).collect::<Vec<_>>().join(", ")
                    ));
                }
                s.push_str(&format!("}};{unit}\n"));
            }
        }
    }
    s.push_str(&c_dampers(g));
    s.push_str(&c_reference(g));
    s.push_str("\n#endif /* MRTUNE_GAINS_H */\n");
    s
}

const C_FORCE_PI: &str = r#"
/* Force-tracking PI (spec §4.2), once per control period dt = MRTUNE_CONTROL_PERIOD_S for each
 * damper: f_des is the damper force asked for [N], f_meas the measured damper force [N], v the
 * damper's relative velocity [m/s]. Returns the coil current command in [0, I_max] [A]; the
 * integrator (start at 0) is reset when the demand cannot be met (f_des·v <= 0) and is held
 * when the current saturates at I_max. */
static inline double mrtune_force_pi(double *integral, double f_des, double f_meas, double v,
                                     double dt) {
    if (f_des * v > 0.0) {
        double e = (v > 0.0 ? 1.0 : -1.0) * (f_des - f_meas);
        double i;
        *integral += e * dt;
        i = MRTUNE_FORCE_KP_A_PER_N * e + MRTUNE_FORCE_KI_A_PER_N_S * *integral;
        if (i > MRTUNE_I_MAX_A) {
            *integral -= e * dt;
            i = MRTUNE_I_MAX_A;
        } else if (i < 0.0) {
            i = 0.0;
        }
        if (*integral < 0.0) *integral = 0.0;
        return i;
    }
    *integral = 0.0;
    return 0.0;
}
"#;

const C_STATE: &str = r#"
/* State of the outer loop of one damper; zero-initialise it. */
typedef struct {
    double integral; /* ∫e dt with e = −z̈ (= −ż from rest: Ki is a skyhook coefficient) */
    double deriv;    /* filtered de/dt */
    double e_prev;
    double env;      /* envelopes of |z̈| and |ż| (fuzzy PID with envelope inputs) */
    double env2;
    double wash_in;  /* the acceleration washout's previous input and output */
    double wash_out;
    double phase;    /* the engine-order estimator's phase [rad] and in-phase and */
    double order_i;  /* quadrature parts [m/s] (fuzzy PID with engine-order inputs) */
    double order_q;
} mrtune_outer_state;

/* The integrator (leak = 1/τ_leak, 0 = none; clamped to ±limit, INFINITY = none) and the
 * filtered derivative. */
static inline double mrtune_advance(mrtune_outer_state *st, double e, double dt, double tau_d,
                                    double leak, double limit) {
    st->integral += e * dt - leak * st->integral * dt;
    st->integral = fmin(limit, fmax(-limit, st->integral));
    st->deriv += dt / (tau_d + dt) * ((e - st->e_prev) / dt - st->deriv);
    st->e_prev = e;
    return st->deriv;
}

/* The washout (first-order high-pass) of the acceleration input, time constant tau [s]. */
static inline double mrtune_wash(mrtune_outer_state *st, double acc, double dt, double tau) {
    double a = tau / (tau + dt);
    st->wash_out = a * (st->wash_out + acc - st->wash_in);
    st->wash_in = acc;
    return st->wash_out;
}
"#;

const C_FUZZY: &str = r#"
/* The (at most two) active triangular sets of a normalised input u in [−1, 1]: centres c[0..n),
 * the outer sets saturate. Memberships sum to 1. */
static inline void mrtune_memberships(const double *c, int n, double u, int j[2], double m[2]) {
    int k = 0;
    double f;
    if (u <= c[0]) { j[0] = j[1] = 0; m[0] = 1.0; m[1] = 0.0; return; }
    if (u >= c[n - 1]) { j[0] = j[1] = n - 1; m[0] = 1.0; m[1] = 0.0; return; }
    while (k + 2 < n && u >= c[k + 1]) k++;
    f = (u - c[k]) / (c[k + 1] - c[k]);
    j[0] = k; j[1] = k + 1; m[0] = 1.0 - f; m[1] = f;
}

/* The engine-order component of the mount velocity and its derivative: the phase integrates
 * the engine speed the ECU reports, and an LMS fit (an adaptive notch) of
 * I cos(phase) + Q sin(phase) to vel with time constant tau [s] gives *vel_o and *acc_o. */
static inline void mrtune_engine_order(mrtune_outer_state *st, double vel, double speed_hz,
                                       double dt, double tau, double *acc_o, double *vel_o) {
    const double two_pi = 2.0 * 3.14159265358979323846;
    double w = two_pi * speed_hz, k = dt / (tau + dt), sn, cs, e;
    st->phase += w * dt;
    st->phase -= two_pi * round(st->phase / two_pi);
    sn = sin(st->phase);
    cs = cos(st->phase);
    e = vel - (st->order_i * cs + st->order_q * sn);
    st->order_i += 2.0 * k * e * cs;
    st->order_q += 2.0 * k * e * sn;
    *vel_o = st->order_i * cs + st->order_q * sn;
    *acc_o = w * (st->order_q * cs - st->order_i * sn);
}

/* Zero-order Sugeno schedule (spec §4.4): Kp [kg] and Ki [N·s/m] from the two inputs. */
static inline void mrtune_schedule(double acc, double vel, double *kp, double *ki) {
    enum { NA = sizeof MRTUNE_CTRL_ACCEL_BREAKPOINTS / sizeof(double),
           NV = sizeof MRTUNE_CTRL_VEL_BREAKPOINTS / sizeof(double) };
    double a = fmin(1.0, fmax(-1.0, acc / MRTUNE_CTRL_ACCEL_NORM_M_S2));
    double v = fmin(1.0, fmax(-1.0, vel / MRTUNE_CTRL_VEL_NORM_M_S));
    int ja[2], jv[2], p, q;
    double ma[2], mv[2];
    mrtune_memberships(MRTUNE_CTRL_ACCEL_BREAKPOINTS, NA, a, ja, ma);
    mrtune_memberships(MRTUNE_CTRL_VEL_BREAKPOINTS, NV, v, jv, mv);
    *kp = 0.0; *ki = 0.0;
    for (p = 0; p < 2; p++)
        for (q = 0; q < 2; q++) {
            *kp += ma[p] * mv[q] * MRTUNE_CTRL_KP_RULE_GAIN[ja[p]][jv[q]];
            *ki += ma[p] * mv[q] * MRTUNE_CTRL_KI_RULE_GAIN[ja[p]][jv[q]];
        }
}
"#;

/// The C expressions of an integrating law's leak and clamp arguments, and its washout
/// statement (empty without one), from the controller's optional settings.
fn c_integrator(
    leak: Option<f64>,
    limit: Option<f64>,
    washout: Option<f64>,
) -> (String, String, String) {
    (
        leak.map_or("0.0".to_string(), |_| {
            "1.0 / MRTUNE_CTRL_INTEGRATOR_LEAK_S".into()
        }),
        limit.map_or("INFINITY".to_string(), |_| {
            "MRTUNE_CTRL_INTEGRAL_LIMIT_M_S".into()
        }),
        washout.map_or(String::new(), |_| {
            "    acc = mrtune_wash(st, acc, dt, MRTUNE_CTRL_INPUT_WASHOUT_S);\n".into()
        }),
    )
}

/// The dampers' geometry: every per-damper constant a law needs (the balance law's stiffness)
/// and what a caller needs to form each damper's signals from the body's.
fn c_dampers(g: &GainSet) -> String {
    let sites = damper_sites(g);
    let n = sites.len().max(1);
    let list = |f: &dyn Fn(&DamperSite) -> String| {
        if sites.is_empty() {
            "0".to_string()
        } else {
            sites.iter().map(f).collect::<Vec<_>>().join(", ")
        }
    };
    format!(
        "\n/* the dampers, in mrtune's order: damper d sits at (x, y) on the body, where its mount's\n * displacement is z_d = z + x*theta + y*phi (likewise its velocity and acceleration) */\n#define MRTUNE_DAMPERS {}\nstatic const char *const MRTUNE_DAMPER_NAMES[{n}] = {{{}}};\nstatic const double MRTUNE_DAMPER_X_M[{n}] = {{{}}};  /* [m] */\nstatic const double MRTUNE_DAMPER_Y_M[{n}] = {{{}}};  /* [m] */\n/* the stiffness each damper works against (its mount's; all mounts' for a single damper) */\nstatic const double MRTUNE_DAMPER_STIFFNESS_N_PER_M[{n}] = {{{}}};  /* [N/m] */\n/* 1: the damper's controller reads the body's z, z', z'' instead of its own mount's */\nstatic const int MRTUNE_DAMPER_READS_BODY[{n}] = {{{}}};\n",
        sites.len(),
        list(&|s| format!("\"{}\"", s.name.replace(['"', '\\'], "_"))),
        list(&|s| num(s.x)),
        list(&|s| num(s.y)),
        list(&|s| num(s.stiffness)),
        list(&|s| (s.reads_body as i32).to_string()),
    )
}

const C_INPUTS: &str = r#"
/* What the law of one damper reads at a control sample (the sensors' output): the mount's
 * acceleration [m/s^2] (held from the previous integration step), velocity [m/s] and
 * displacement [m], the measured damper force [N] and the engine speed [Hz]. A law that does not
 * need a signal ignores it. */
typedef struct {
    double acc;
    double vel;
    double disp;
    double force;
    double speed_hz;
} mrtune_inputs;
"#;

const C_CONTROL: &str = r#"
/* The whole state of one damper's controller; zero-initialise it. */
typedef struct {
    mrtune_outer_state outer;
    double pi_integral; /* the force PI's integrator */
} mrtune_damper_state;

/* The complete law of damper d for one control period dt = MRTUNE_CONTROL_PERIOD_S: the
 * outer loop, then the force PI where the outer loop asks for a force. Returns the coil-current
 * command [A] in [0, I_max]; *f_des gets the damper force asked for [N] (NAN where the law
 * commands a current directly). The force PI reads the damper's velocity as in->vel. */
static inline double mrtune_control(mrtune_damper_state *st, int d, const mrtune_inputs *in,
                                    double dt, double *f_des) {
    double y;
    if (mrtune_law(&st->outer, d, in, dt, &y)) {
        *f_des = y;
        return mrtune_force_pi(&st->pi_integral, y, in->force, in->vel, dt);
    }
    *f_des = NAN;
    return fmin(MRTUNE_I_MAX_A, fmax(0.0, y));
}

/* The plant side, for a simulation: once per integration step h = MRTUNE_INTEGRATION_STEP_S
 * the driver slews towards the command by at most MRTUNE_SLEW_LIMIT_A_PER_S*h (INFINITY = no
 * limit), then the coil follows the driver with a first-order lag,
 * I += min(MRTUNE_COIL_LAG_PER_S*h, 1)*(target - I) (0 = no lag). Start both at 0. Returns I. */
static inline double mrtune_coil(double *driver, double *current, double i_cmd, double h) {
    double target = i_cmd;
    if (isfinite(MRTUNE_SLEW_LIMIT_A_PER_S)) {
        double step = MRTUNE_SLEW_LIMIT_A_PER_S * h;
        *driver += fmin(step, fmax(-step, i_cmd - *driver));
        target = *driver;
    }
    if (MRTUNE_COIL_LAG_PER_S > 0.0) {
        *current += fmin(MRTUNE_COIL_LAG_PER_S * h, 1.0) * (target - *current);
    } else {
        *current = target;
    }
    return *current;
}
"#;

const C_SCHEDULE: &str = r#"
/* The schedule y(p): linear between the breakpoints, held beyond the ends; equal neighbouring
 * breakpoints make a step (the right value holds at the breakpoint). */
static inline double mrtune_schedule_value(double p) {
    enum { N = sizeof MRTUNE_CTRL_BREAKPOINTS / sizeof(double) };
    const double *b = MRTUNE_CTRL_BREAKPOINTS, *y = MRTUNE_CTRL_VALUES;
    int k;
    if (p <= b[0]) return y[0];
    for (k = 0; k < N - 1; k++)
        if (p < b[k + 1]) return y[k] + (y[k + 1] - y[k]) * ((p - b[k]) / (b[k + 1] - b[k]));
    return y[N - 1];
}
"#;

/// The C body (statements) of `mrtune_law` for this controller family: returns 1 with `*y` a
/// damper force, or 0 with `*y` a coil current.
fn c_law_body(g: &GainSet) -> String {
    match &g.controller_config {
        ControllerConfig::Passive | ControllerConfig::PassiveOff => {
            "    (void)st; (void)d; (void)in; (void)dt;\n    *y = 0.0;\n    return 0;\n".into()
        }
        ControllerConfig::PassiveOn => {
            "    (void)st; (void)d; (void)in; (void)dt;\n    *y = MRTUNE_I_MAX_A;\n    return 0;\n"
                .into()
        }
        ControllerConfig::Constant { .. } => {
            "    (void)st; (void)d; (void)in; (void)dt;\n    *y = fmin(MRTUNE_CTRL_CURRENT_A, MRTUNE_I_MAX_A);\n    return 0;\n".into()
        }
        ControllerConfig::FuzzyPid(f) if f.inputs == FuzzyInputs::EngineOrder => {
            "    (void)d;\n    *y = mrtune_outer(st, in->acc, in->vel, in->speed_hz, dt);\n    return 1;\n".into()
        }
        ControllerConfig::Pid(_) | ControllerConfig::FuzzyPid(_) => {
            "    (void)d;\n    *y = mrtune_outer(st, in->acc, in->vel, dt);\n    return 1;\n".into()
        }
        ControllerConfig::Skyhook(k) => match k.mode {
            SkyhookMode::OnOff => "    (void)st; (void)d; (void)dt;\n    /* v_abs*v_rel > 0 with v_abs = v_rel on a rigid base */\n    *y = in->vel * in->vel > 0.0 ? MRTUNE_I_MAX_A : 0.0;\n    return 0;\n".into(),
            SkyhookMode::Continuous => "    (void)st; (void)d; (void)dt;\n    *y = MRTUNE_CTRL_C_SKY_N_S_PER_M * in->vel;\n    return 1;\n".into(),
        },
        ControllerConfig::Balance(b) => match b.mode {
            BalanceMode::OnOff => "    (void)st; (void)d; (void)dt;\n    /* the damper works only while z*z' < 0 */\n    *y = in->disp * in->vel < 0.0 ? MRTUNE_I_MAX_A : 0.0;\n    return 0;\n".into(),
            BalanceMode::Continuous => "    (void)st; (void)dt;\n    /* while z*z' < 0 the damper cancels the fraction g of its mount's spring force */\n    *y = in->disp * in->vel < 0.0\n             ? -MRTUNE_CTRL_GAIN * MRTUNE_DAMPER_STIFFNESS_N_PER_M[d] * in->disp\n             : 0.0;\n    return 1;\n".into(),
        },
        ControllerConfig::Scheduled(c) => {
            let u = match c.input {
                EnvelopeSignal::Accel => "fabs(in->acc)",
                EnvelopeSignal::Velocity => "fabs(in->vel)",
                EnvelopeSignal::Displacement => "fabs(in->disp)",
                EnvelopeSignal::Speed => "fabs(in->speed_hz)",
            };
            let play = if c.hysteresis > 0.0 {
                "    /* the play operator of the hysteresis band h: p follows e within +-h/2 */\n    {\n        double h = 0.5 * MRTUNE_CTRL_HYSTERESIS;\n        st->env2 = fmin(fmax(st->env2, st->env - h), st->env + h);\n        p = st->env2;\n    }\n"
            } else {
                "    p = st->env;\n"
            };
            let out = match c.output {
                ScheduleKind::Current => "    *y = mrtune_schedule_value(p);\n    return 0;\n",
                ScheduleKind::Skyhook => {
                    "    /* a skyhook coefficient [N*s/m] */\n    *y = mrtune_schedule_value(p) * in->vel;\n    return 1;\n"
                }
            };
            format!(
                "    double p;\n    (void)d;\n    /* the envelope e of the input, an explicit Euler step from e = 0 */\n    st->env += fmin(dt / MRTUNE_CTRL_ENVELOPE_TAU_S, 1.0) * ({u} - st->env);\n{play}{out}"
            )
        }
    }
}

/// The reference functions for this controller family: the force PI, the outer loop, the
/// complete law of one damper (`mrtune_control`) and the coil, for the plant side.
fn c_reference(g: &GainSet) -> String {
    let mut s = String::from("\n/* ---- reference implementation (mrtune's control law) ---- */\n");
    s.push_str(C_FORCE_PI);
    s.push_str(C_STATE);
    s.push_str(C_INPUTS);
    let outer_doc = "\n/* Outer loop, once per control period dt for each damper: acc and vel are the mount's\n * acceleration [m/s²] (held from the previous integration step) and velocity [m/s]. Returns\n * the damper force to track, F_mr,d [N], for mrtune_force_pi. The damper resists: the body\n * feels −F_mr. */\n";
    match &g.controller_config {
        ControllerConfig::Pid(p) => {
            s.push_str(outer_doc);
            let (leak, limit, wash) =
                c_integrator(p.integrator_leak_s, p.integral_limit_m_s, p.input_washout_s);
            s.push_str(&format!(
                "static inline double mrtune_outer(mrtune_outer_state *st, double acc, double vel, double dt) {{\n{wash}    double e = -acc;\n    double d = mrtune_advance(st, e, dt, MRTUNE_CTRL_DERIVATIVE_FILTER_S, {leak}, {limit});\n    (void)vel;\n    return -(MRTUNE_CTRL_KP * e + MRTUNE_CTRL_KI * st->integral + MRTUNE_CTRL_KD * d);\n}}\n",
            ));
        }
        ControllerConfig::FuzzyPid(f) => {
            s.push_str(C_FUZZY);
            s.push_str(outer_doc);
            let schedule = if f.inputs == FuzzyInputs::Envelope {
                "    double k = fmin(dt / MRTUNE_CTRL_ENVELOPE_TAU_S, 1.0);\n    st->env += k * (fabs(acc) - st->env);\n    st->env2 += k * (fabs(vel) - st->env2);\n    mrtune_schedule(st->env, st->env2, &kp, &ki);\n"
            } else {
                "    (void)dt;\n    mrtune_schedule(acc, vel, &kp, &ki);\n"
            };
            let (leak, limit, wash) =
                c_integrator(f.integrator_leak_s, f.integral_limit_m_s, f.input_washout_s);
            // on engine-order inputs the law also reads the engine speed
            let (speed, order) = if f.inputs == FuzzyInputs::EngineOrder {
                (
                    " double speed_hz,",
                    "    /* speed_hz is the engine speed the ECU reports [Hz]: the law runs on the engine-order\n     * estimates of the mount's velocity and acceleration */\n    mrtune_engine_order(st, vel, speed_hz, dt, MRTUNE_CTRL_ENVELOPE_TAU_S, &acc, &vel);\n",
                )
            } else {
                ("", "")
            };
            s.push_str(&format!(
                "static inline double mrtune_outer(mrtune_outer_state *st, double acc, double vel,{speed} double dt) {{\n{order}{wash}    double e = -acc, kp, ki;\n    double d = mrtune_advance(st, e, dt, MRTUNE_CTRL_DERIVATIVE_FILTER_S, {leak}, {limit});\n{schedule}    return -(kp * e + ki * st->integral + MRTUNE_CTRL_KD * d);\n}}\n"
            ));
        }
        ControllerConfig::Scheduled(_) => s.push_str(C_SCHEDULE),
        _ => {}
    }
    s.push_str(&format!(
        "\n/* The outer loop of damper d (the `{}` law) for one control period dt: returns 1 and sets\n * *y to the damper force to track, F_mr,d [N], or returns 0 and sets *y to a coil current [A]. */\nstatic inline int mrtune_law(mrtune_outer_state *st, int d, const mrtune_inputs *in, double dt,\n                             double *y) {{\n{}}}\n",
        g.controller_config.name(),
        c_law_body(g)
    ));
    s.push_str(C_CONTROL);
    s
}
