//! Spec §4.6: transmitted force, the band objective and the controllers that can use it.

use std::path::PathBuf;

use mrtune::config::{
    BalanceConfig, BalanceMode, ControllerConfig, PidConfig, RigConfig, ScheduledConfig,
};
use mrtune::objective::{Evaluator, ObjectiveConfig};

use super::cli::{run, stderr};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn band() -> Evaluator {
    let text = std::fs::read_to_string(root().join("objectives/isolation_band.toml")).unwrap();
    Evaluator::new(
        &RigConfig::default(),
        &ObjectiveConfig::from_toml(&text).unwrap(),
    )
    .unwrap()
}

fn j(ev: &Evaluator, c: ControllerConfig) -> f64 {
    let s = ev.score(&c, &RigConfig::default().force_tracking);
    assert_eq!(s.violation, 0.0, "{c:?}: {:?}", s.failure);
    s.cost
}

/// The reference values of spec §4.6 (an independent implementation of the same step order),
/// printed to three decimals there, so the tolerance is half a unit of the last digit plus
/// the rounding of the 1/3 weights.
#[test]
fn band_objective_reproduces_the_spec_reference_values() {
    let ev = band();
    let cases = [
        (ControllerConfig::PassiveOff, 2.186),
        (ControllerConfig::Constant { current_a: 0.25 }, 2.336),
        (ControllerConfig::Constant { current_a: 0.5 }, 2.508),
        (ControllerConfig::Constant { current_a: 1.0 }, 2.813),
        (ControllerConfig::PassiveOn, 3.037),
        (
            ControllerConfig::Pid(PidConfig {
                kp: 10.0,
                ki: 2000.0,
                kd: 0.0,
                ..PidConfig::default()
            }),
            3.002,
        ),
        (
            ControllerConfig::Scheduled(ScheduledConfig {
                breakpoints: vec![1.0, 1.0],
                values: vec![1.5, 0.0],
                ..ScheduledConfig::default()
            }),
            1.891,
        ),
    ];
    for (c, want) in cases {
        let got = j(&ev, c.clone());
        eprintln!("{} J_band = {got:.5} (spec {want})", c.name());
        assert!((got - want).abs() < 6e-4, "{c:?}: {got} vs {want}");
    }
}

/// `simulate --format json` reports the total transmitted force of spec §4.6, and it agrees
/// with an independent computation from the `--trace` columns (state, damper velocity and
/// force): F_T = Σ_i k_i (z + x_i θ + y_i φ) + c_i v_i + F_mr,i, RMS over (1, 3] s without
/// mean removal. The trace holds every value to its last bit, so only the summation order
/// differs: the tolerance is 1e-12 relative.
#[test]
fn transmitted_force_agrees_with_an_independent_computation_from_the_trace() {
    let tmp = tempfile::tempdir().unwrap();
    let trace = tmp.path().join("t.csv");
    let args = [
        "simulate",
        "--controller",
        "passive-off",
        "--freq",
        "5",
        "--freq",
        "10",
        "--freq",
        "20",
        "--format",
        "json",
    ];
    let o = run(&args);
    super::common::assert_ok(&o);
    let json: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let mut with_trace = args.to_vec();
    with_trace.extend(["--trace", trace.to_str().unwrap()]);
    assert!(run(&with_trace).status.success());
    let rig = RigConfig::default();
    let text = std::fs::read_to_string(&trace).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (cf, ct, cz, cth, cph) = (
        col("frequency_hz"),
        col("time_s"),
        col("z_m"),
        col("theta_rad"),
        col("phi_rad"),
    );
    let mut sums = std::collections::BTreeMap::<String, (f64, usize, f64)>::new();
    for l in lines {
        let v: Vec<&str> = l.split(',').collect();
        let t: f64 = v[ct].parse().unwrap();
        if !(t > 1.0 + 1e-9 && t <= 3.0 + 1e-9) {
            continue;
        }
        let num = |i: usize| v[i].parse::<f64>().unwrap();
        let mut ft = 0.0;
        for m in &rig.plant.mounts {
            let z = num(cz) + m.position_m[0] * num(cth) + m.position_m[1] * num(cph);
            let vel = num(col(&format!("v_{}_m_s", m.name)));
            let f = num(col(&format!("f_{}_n", m.name)));
            ft += m.stiffness_n_per_m * z + m.damping_n_s_per_m * vel + f;
        }
        let e = sums.entry(v[cf].to_string()).or_insert((0.0, 0, 0.0));
        e.0 += ft * ft;
        e.1 += 1;
        // the trace's own total column, as a second check
        let total = num(col("ft_total_n"));
        e.2 = e.2.max((total - ft).abs() / ft.abs().max(1.0));
    }
    let sc = json["scenarios"].as_array().unwrap();
    assert_eq!(sums.len(), 3);
    for s in sc {
        let f = s["frequency_hz"].as_f64().unwrap();
        let (sq, n, worst) = sums[&f.to_string()];
        assert_eq!(n, 20_000, "(1, 3] s at dt = 1e-4");
        let rms = (sq / n as f64).sqrt();
        let reported = s["transmitted_force_rms_n"].as_f64().unwrap();
        assert!(
            (rms - reported).abs() <= 1e-12 * rms,
            "{f} Hz: trace {rms} vs json {reported}"
        );
        assert!(worst < 1e-12, "{f} Hz: ft_total_n column off by {worst}");
        // the per-mount forces are reported too, against the passive mount
        let per = s["transmitted_force_per_mount"].as_array().unwrap();
        assert_eq!(per.len(), 4);
        assert!(s["transmitted_force_rms_reduction_pct"].is_f64());
    }
    // the observation: at 20 Hz, 0 A transmits about 82 N RMS, 1.5 A about 200 N
    let at20 = sc[2]["transmitted_force_rms_n"].as_f64().unwrap();
    assert!((at20 - 82.5).abs() < 1.0, "{at20}");
}

/// Bad controller settings name their key and exit 2.
#[test]
fn bad_isolation_controller_settings_name_the_key() {
    let tmp = tempfile::tempdir().unwrap();
    let rig = std::fs::read_to_string(root().join("configs/rig.toml")).unwrap();
    let start = rig
        .find("[controller]")
        .expect("rig.toml has a [controller] table");
    let end = rig[start + 1..]
        .find("\n[")
        .map_or(rig.len(), |e| start + 1 + e);
    for (table, key) in [
        (
            "[controller]\nkind = \"scheduled\"\nenvelope_tau_s = 0.0\nbreakpoints = [1.0]\nvalues = [1.5]\n",
            "controller.envelope_tau_s",
        ),
        (
            "[controller]\nkind = \"scheduled\"\nenvelope_tau_s = 0.05\nbreakpoints = [1.0, 2.0]\nvalues = [1.5]\n",
            "controller.values",
        ),
        (
            "[controller]\nkind = \"scheduled\"\nenvelope_tau_s = 0.05\nbreakpoints = [2.0, 1.0]\nvalues = [1.5, 0.0]\n",
            "controller.breakpoints[1]",
        ),
        (
            "[controller]\nkind = \"balance\"\nmode = \"continuous\"\ngain = 1.5\n",
            "controller.gain",
        ),
        (
            "[controller]\nkind = \"fuzzy-pid\"\ninputs = \"envelope\"\nenvelope_tau_s = -1.0\naccel_norm_m_s2 = 5.0\nvel_norm_m_s = 0.05\naccel_breakpoints = [0.0, 1.0]\nvel_breakpoints = [0.0, 1.0]\nkp_out = [1.0, 2.0, 3.0]\nki_out = [1.0, 2.0, 3.0]\nkp_rules = [[\"S\", \"B\"], [0.5, 1.0]]\nki_rules = [[\"S\", \"B\"], [0.5, 1.0]]\n",
            "controller.envelope_tau_s",
        ),
        (
            "[controller]\nkind = \"fuzzy-pid\"\naccel_norm_m_s2 = 5.0\nvel_norm_m_s = 0.05\naccel_breakpoints = [0.0, 1.0]\nvel_breakpoints = [0.0, 1.0]\nkp_out = [1.0, 2.0, 3.0]\nki_out = [1.0, 2.0, 3.0]\nkp_rules = [[\"S\", \"B\"], [0.5, 1.5]]\nki_rules = [[\"S\", \"B\"], [0.5, 1.0]]\n",
            "controller.kp_rules[1][1]",
        ),
        (
            "[controller]\nkind = \"fuzzy-pid\"\naccel_norm_m_s2 = 5.0\nvel_norm_m_s = 0.05\naccel_breakpoints = [0.0, 1.0]\nvel_breakpoints = [0.0, 1.0]\nkp_out = [1.0, 2.0, 3.0]\nki_out = [1.0, 2.0, 3.0]\nkp_rules = [[\"S\", \"B\"]]\nki_rules = [[\"S\", \"B\"], [0.5, 1.0]]\n",
            "controller.kp_rules",
        ),
    ] {
        let p = tmp.path().join("rig.toml");
        std::fs::write(&p, format!("{}{table}{}", &rig[..start], &rig[end..])).unwrap();
        let o = run(&["simulate", "--config", p.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(2), "{key}: {}", stderr(&o));
        assert!(stderr(&o).contains(key), "{key}: {}", stderr(&o));
    }
}

/// Balance logic: on-off switches the coil only while z·ż < 0, so at 5 Hz it draws current
/// about half the time; the continuous form with g = 0 asks for nothing.
#[test]
fn balance_logic_switches_with_the_sign_of_z_times_zdot() {
    let ev = band();
    let on_off = ev.score(
        &ControllerConfig::Balance(BalanceConfig::default()),
        &RigConfig::default().force_tracking,
    );
    let i = on_off.reports[1].mean_current_a;
    assert!(i > 0.3 && i < 1.2, "5 Hz mean current {i}");
    let zero = ev.score(
        &ControllerConfig::Balance(BalanceConfig {
            mode: BalanceMode::Continuous,
            gain: 0.0,
        }),
        &RigConfig::default().force_tracking,
    );
    let off = ev.score(
        &ControllerConfig::PassiveOff,
        &RigConfig::default().force_tracking,
    );
    assert_eq!(zero.cost, off.cost, "g = 0 is the damper at 0 A");
}

/// The mission of spec §4.6, on the committed golden gain sets: on the band objective the
/// GA-tuned scheduled controller and the fuzzy PID with envelope inputs and tuned rules beat
/// the best constant current (a 1-D search over [0, I_max]) by at least 10 %, and the
/// scheduler comes within 1 % of the hindsight oracle schedule.
#[test]
fn tuned_band_controllers_beat_every_constant_current() {
    use mrtune::objective::{best_constant_current, oracle_schedule};
    let ev = band();
    let ft = RigConfig::default().force_tracking;
    let (i_best, best) = best_constant_current(&ev, &ft);
    // the best constant current is the damper at 0 A (spec §4.6: J rises with current)
    assert!(i_best < 1e-6, "{i_best}");
    let oracle = oracle_schedule(&ev, &ft);
    for (file, near_oracle) in [
        ("isolation_scheduled.json", true),
        ("isolation_fuzzy_rules.json", false),
    ] {
        let text = std::fs::read_to_string(root().join("results/golden").join(file)).unwrap();
        let g = mrtune::objective::run::GainSet::from_json(&text).unwrap();
        let tuned = ev.score(&g.controller_config, &g.force_tracking).cost;
        assert_eq!(tuned, g.objective.cost, "{file} scores as recorded");
        let gain = (best.cost - tuned) / best.cost;
        assert!(
            gain >= 0.10,
            "{file}: tuned {tuned} vs best constant {} ({i_best} A): {:.1} %",
            best.cost,
            100.0 * gain
        );
        if near_oracle {
            assert!(
                tuned < oracle * 1.01,
                "{file}: tuned {tuned}, oracle {oracle}"
            );
        }
    }
}

/// `mrtune sweep`: JSON with the per-DOF and transmitted-force ratios, the crossover √2·f_n,
/// a PNG, and exit 2 for a sweep with no points.
#[test]
fn sweep_reports_ratios_and_the_crossover_and_refuses_an_empty_grid() {
    let tmp = tempfile::tempdir().unwrap();
    let png = tmp.path().join("s.png");
    let o = run(&[
        "sweep",
        "--from",
        "5",
        "--to",
        "30",
        "--points",
        "4",
        "--format",
        "json",
        "--plot",
        png.to_str().unwrap(),
    ]);
    super::common::assert_ok(&o);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let fc = v["crossover_hz"].as_f64().unwrap();
    assert!((fc - 10.02).abs() < 0.01, "{fc}");
    let curves = v["curves"].as_array().unwrap();
    assert_eq!(curves.len(), 2, "0 A and I_max");
    // above the crossover any damping transmits more than the rubber mount; I_max most
    let off = curves[0]["force_ratio"].as_array().unwrap();
    let on = curves[1]["force_ratio"].as_array().unwrap();
    assert!(off[3].as_f64().unwrap() > 1.0);
    assert!(on[3].as_f64().unwrap() > off[3].as_f64().unwrap());
    let bytes = std::fs::read(&png).unwrap();
    assert!(bytes.starts_with(b"\x89PNG") && bytes.len() > 10_000);
    let o = run(&["sweep", "--points", "0"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--points"), "{}", stderr(&o));
    let o = run(&["sweep", "--from", "-1"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--from"), "{}", stderr(&o));
}

/// A tuning run on the band objective writes the sweep beside its other plots, and its gain
/// set (a scheduled controller, with transmitted-force metrics) verifies and exports.
#[test]
fn band_run_writes_its_sweep_and_verifies() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = super::common::shipped(tmp.path(), "isolation_scheduled.toml", "band.toml", |t| {
        t.replace("population = 32", "population = 4")
            .replace("elitism = 2", "elitism = 1")
            .replace("max_generations = 30", "max_generations = 1")
            .replace("max_evaluations = 80", "max_evaluations = 2")
    });
    let out = tmp.path().join("o");
    let o = super::common::tune(&cfg, &out);
    super::common::assert_ok(&o);
    for f in ["sweep.png", "sweep.csv", "best.json", "summary.md"] {
        assert!(out.join(f).exists(), "{f}");
    }
    let csv = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
    assert!(csv.lines().any(|l| l.starts_with("tuned scheduled,")));
    let summary = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(summary.contains("RMS F_T"), "{summary}");
    let best = out.join("best.json");
    let o = run(&["verify", best.to_str().unwrap()]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    let o = run(&["export", best.to_str().unwrap(), "--format", "c"]);
    assert!(o.status.success());
    let c = String::from_utf8(o.stdout).unwrap();
    assert!(
        c.contains("MRTUNE_ENVELOPE_TAU") && c.contains("MRTUNE_BP4"),
        "{c}"
    );
}

/// `simulate --gains` re-simulates a gain set on its own rig and objective settings, so its
/// JSON equals the gain set's recorded scenarios bit for bit, for every controller family;
/// `--plot` draws the run-up picture of docs/guide.md.
#[test]
fn simulate_gains_reproduces_the_recorded_metrics_bit_for_bit() {
    for name in [
        "pid",
        "fuzzy_pid",
        "isolation_scheduled",
        "isolation_balance",
        "isolation_fuzzy_rules",
    ] {
        let path = root().join(format!("results/golden/{name}.json"));
        let g: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        let o = run(&[
            "simulate",
            "--gains",
            path.to_str().unwrap(),
            "--format",
            "json",
        ]);
        assert!(o.status.success(), "{name}: {}", stderr(&o));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let now = v["scenarios"].as_array().unwrap();
        let rec = g["scenarios"].as_array().unwrap();
        assert_eq!(now.len(), rec.len(), "{name}");
        for (a, b) in now.iter().zip(rec) {
            for k in ["rms", "peak", "mean_current_a", "transmitted_force_rms_n"] {
                assert_eq!(a[k], b[k], "{name} {} {k}", b["label"]);
            }
        }
    }
    let tmp = tempfile::tempdir().unwrap();
    let png = tmp.path().join("runup.png");
    let path = root().join("results/golden/isolation_scheduled.json");
    let o = run(&[
        "simulate",
        "--gains",
        path.to_str().unwrap(),
        "--freq",
        "20",
        "--run-up-from",
        "0",
        "--ramp",
        "3",
        "--duration",
        "4",
        "--plot",
        png.to_str().unwrap(),
    ]);
    super::common::assert_ok(&o);
    assert!(std::fs::read(&png).unwrap().starts_with(b"\x89PNG"));
}
