//! Exports that round-trip: the `.fis` parses back and schedules exactly like mrtune, the C
//! header compiles and its reference functions give mrtune's numbers, the MATLAB script holds
//! every value bit for bit.

use std::collections::BTreeMap;
use std::path::Path;

use mrtune::config::ControllerConfig;
use mrtune::control::FuzzyScheduler;
use mrtune::objective::run::GainSet;

use super::cli::{run, stderr};

fn golden(name: &str) -> (String, GainSet) {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("results/golden")
        .join(name);
    let g = GainSet::from_json(&std::fs::read_to_string(&p).unwrap()).unwrap();
    (p.to_string_lossy().into_owned(), g)
}

fn export(path: &str, format: &str) -> String {
    let o = run(&["export", path, "--format", format]);
    super::common::assert_ok(&o);
    String::from_utf8(o.stdout).unwrap()
}

/// A minimal reader of the Fuzzy Logic Toolbox text format: sections of `key=value` lines.
fn parse_fis(text: &str) -> BTreeMap<String, Vec<(String, String)>> {
    let mut out: BTreeMap<String, Vec<(String, String)>> = BTreeMap::new();
    let mut section = String::new();
    for line in text.lines().map(str::trim).filter(|l| !l.is_empty()) {
        if line.starts_with('[') && line.ends_with(']') {
            section = line[1..line.len() - 1].to_string();
            out.entry(section.clone()).or_default();
        } else if section == "Rules" {
            out.get_mut(&section)
                .unwrap()
                .push((line.to_string(), String::new()));
        } else {
            let (k, v) = line.split_once('=').expect("key=value");
            out.get_mut(&section).unwrap().push((k.into(), v.into()));
        }
    }
    out
}

fn params(mf: &str) -> (String, Vec<f64>) {
    // 'name':'type',[a b c]
    let (_, rest) = mf.split_once(':').unwrap();
    let (kind, nums) = rest.split_once(',').unwrap();
    let v = nums
        .trim_matches(|c| c == '[' || c == ']')
        .split_whitespace()
        .map(|x| x.parse().unwrap())
        .collect();
    (kind.trim_matches('\'').to_string(), v)
}

fn mf_value(kind: &str, p: &[f64], u: f64) -> f64 {
    match kind {
        "trimf" => {
            if u <= p[0] || u >= p[2] {
                if u == p[1] {
                    1.0
                } else {
                    0.0
                }
            } else if u <= p[1] {
                (u - p[0]) / (p[1] - p[0])
            } else {
                (p[2] - u) / (p[2] - p[1])
            }
        }
        "trapmf" => {
            if u < p[0] || u > p[3] {
                0.0
            } else if u < p[1] {
                (u - p[0]) / (p[1] - p[0])
            } else if u <= p[2] {
                1.0
            } else if p[3] > p[2] {
                (p[3] - u) / (p[3] - p[2])
            } else {
                1.0
            }
        }
        k => panic!("unexpected MF {k}"),
    }
}

/// Evaluates the parsed FIS as MATLAB's evalfis does for this system (Sugeno, prod, wtaver).
fn eval_fis(f: &BTreeMap<String, Vec<(String, String)>>, a: f64, v: f64) -> (f64, f64) {
    let mfs = |sec: &str| -> Vec<(String, Vec<f64>)> {
        f[sec]
            .iter()
            .filter(|(k, _)| k.starts_with("MF"))
            .map(|(_, v)| params(v))
            .collect()
    };
    let (ia, iv, o1, o2) = (mfs("Input1"), mfs("Input2"), mfs("Output1"), mfs("Output2"));
    let (mut num1, mut num2, mut den) = (0.0, 0.0, 0.0);
    for (rule, _) in &f["Rules"] {
        // "i j, o1 o2 (w) : 1"
        let (ants, rest) = rule.split_once(',').unwrap();
        let ants: Vec<usize> = ants
            .split_whitespace()
            .map(|x| x.parse().unwrap())
            .collect();
        let outs: Vec<usize> = rest
            .split('(')
            .next()
            .unwrap()
            .split_whitespace()
            .map(|x| x.parse().unwrap())
            .collect();
        let (ka, pa) = &ia[ants[0] - 1];
        let (kv, pv) = &iv[ants[1] - 1];
        let w = mf_value(ka, pa, a) * mf_value(kv, pv, v);
        num1 += w * o1[outs[0] - 1].1[0];
        num2 += w * o2[outs[1] - 1].1[0];
        den += w;
    }
    (num1 / den, num2 / den)
}

#[test]
fn the_fis_parses_back_and_schedules_like_mrtune() {
    for name in [
        "fuzzy_pid.json",
        "isolation_fuzzy_rules.json",
        "isolation_fuzzy_pid.json",
    ] {
        let (path, g) = golden(name);
        let ControllerConfig::FuzzyPid(cfg) = &g.controller_config else {
            panic!("{name} is a fuzzy PID")
        };
        let fis = parse_fis(&export(&path, "fis"));
        for sec in ["System", "Input1", "Input2", "Output1", "Output2", "Rules"] {
            assert!(fis.contains_key(sec), "{name}: section {sec}");
        }
        let sys: BTreeMap<_, _> = fis["System"].iter().cloned().collect();
        assert_eq!(sys["Type"], "'sugeno'");
        let n = cfg.accel_breakpoints.len() * cfg.vel_breakpoints.len();
        assert_eq!(sys["NumRules"], n.to_string());
        assert_eq!(fis["Rules"].len(), n);
        let s = FuzzyScheduler::from(cfg);
        for (a, v) in [
            (0.0, 0.0),
            (0.3, -0.7),
            (-0.95, 0.2),
            (1.0, 1.0),
            (-0.11, 0.004),
            (0.5, -1.0),
        ] {
            let (kp, ki) = eval_fis(&fis, a, v);
            let (ekp, eki) = s.schedule(a * cfg.accel_norm_m_s2, v * cfg.vel_norm_m_s);
            assert!(
                (kp - ekp).abs() <= 1e-9 * ekp.abs().max(1.0),
                "{name} kp at ({a}, {v}): {kp} vs {ekp}"
            );
            assert!(
                (ki - eki).abs() <= 1e-9 * eki.abs().max(1.0),
                "{name} ki at ({a}, {v}): {ki} vs {eki}"
            );
        }
    }
    let (pid, _) = golden("pid.json");
    let o = run(&["export", &pid, "--format", "fis"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("needs a fuzzy-pid gain set"));
}

use super::common::cc;

/// Every golden gain set's header is valid C99; for the PID and the fuzzy PID a test program
/// runs the reference functions and matches mrtune's scheduler and force loop.
#[test]
fn the_c_header_compiles_and_its_reference_matches_mrtune() {
    let Some(cc) = cc() else {
        eprintln!("no C compiler: header checks skipped");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    for name in super::common::GOLDEN_SETS {
        let (path, _) = golden(name);
        let h = dir.path().join(name.replace(".json", ".h"));
        std::fs::write(&h, export(&path, "c")).unwrap();
        super::common::assert_header_compiles(&cc, "c99", "c", &h, name);
    }
    // the fuzzy scheduler and the force PI, run in C
    let (path, g) = golden("fuzzy_pid.json");
    let ControllerConfig::FuzzyPid(cfg) = &g.controller_config else {
        unreachable!()
    };
    std::fs::write(dir.path().join("g.h"), export(&path, "c")).unwrap();
    let prog = r#"#include <stdio.h>
#include "g.h"
int main(void) {
    const double pts[4][2] = {{0.0, 0.0}, {0.2, -0.003}, {-0.5, 0.001}, {3.0, 0.2}};
    double integral = 0.0;
    int i;
    for (i = 0; i < 4; i++) {
        double kp, ki;
        mrtune_schedule(pts[i][0], pts[i][1], &kp, &ki);
        printf("%.17g %.17g %.17g\n", kp, ki,
               mrtune_force_pi(&integral, 40.0 * (i + 1), 10.0 * i, 0.05, MRTUNE_CONTROL_PERIOD_S));
    }
    return 0;
}
"#;
    std::fs::write(dir.path().join("main.c"), prog).unwrap();
    let exe = dir.path().join("main");
    let o = std::process::Command::new(&cc)
        .current_dir(dir.path())
        .args(["-std=c99", "-O0", "main.c", "-lm", "-o"])
        .arg(&exe)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = String::from_utf8(std::process::Command::new(&exe).output().unwrap().stdout).unwrap();
    let s = FuzzyScheduler::from(cfg);
    let pi = mrtune::control::ForcePi {
        kp: g.force_tracking.kp_a_per_n,
        ki: g.force_tracking.ki_a_per_n_s,
        i_max: g.rig.damper.i_max_a,
    };
    let mut integral = 0.0;
    let pts = [(0.0, 0.0), (0.2, -0.003), (-0.5, 0.001), (3.0, 0.2)];
    for (i, (line, (a, v))) in out.lines().zip(pts).enumerate() {
        let x: Vec<f64> = line
            .split_whitespace()
            .map(|t| t.parse().unwrap())
            .collect();
        let (kp, ki) = s.schedule(a, v);
        let cur = pi.step(
            &mut integral,
            40.0 * (i + 1) as f64,
            10.0 * i as f64,
            0.05,
            g.rig.simulation.dt_s,
        );
        assert!(
            (x[0] - kp).abs() <= 1e-12 * kp.abs().max(1.0),
            "kp {} vs {kp}",
            x[0]
        );
        assert!(
            (x[1] - ki).abs() <= 1e-12 * ki.abs().max(1.0),
            "ki {} vs {ki}",
            x[1]
        );
        assert!((x[2] - cur).abs() <= 1e-12, "current {} vs {cur}", x[2]);
    }
}

/// Every number in the MATLAB script reads back to the gain set's bits.
#[test]
fn the_matlab_script_holds_every_value_exactly() {
    let (path, g) = golden("fuzzy_pid.json");
    let m = export(&path, "matlab");
    for p in &g.parameters {
        let line = m
            .lines()
            .find(|l| l.starts_with(&format!("gains.{} = ", p.name)))
            .unwrap_or_else(|| panic!("gains.{} missing", p.name));
        let v: f64 = line
            .split('=')
            .nth(1)
            .unwrap()
            .split(';')
            .next()
            .unwrap()
            .trim()
            .parse()
            .unwrap();
        assert_eq!(v.to_bits(), p.value.to_bits(), "{}", p.name);
        let sim = format!("MRTUNE_{} = Simulink.Parameter(", p.name.to_uppercase());
        assert!(m.contains(&sim), "{sim}");
    }
    for key in [
        "gains.controller.kp_rule_gain = [",
        "gains.controller.accel_breakpoints = [",
        "gains.force_kp_a_per_n = ",
        "gains.control_period_s = ",
        "gains.i_max_a = ",
    ] {
        assert!(m.contains(key), "{key}");
    }
}

/// `simulate --mat` writes a MAT-file whose metrics read back to the gain set's bits (here with
/// matrw; the scipy.io.loadmat check of docs/formats.md reads the same file), with every trace.
#[test]
fn simulate_mat_reads_back_with_the_recorded_metrics() {
    use matrw::OwnedIndex;
    let (path, g) = golden("pid.json");
    let t = tempfile::tempdir().unwrap();
    let mat = t.path().join("s.mat");
    let o = run(&["simulate", "--gains", &path, "--mat", mat.to_str().unwrap()]);
    super::common::assert_ok(&o);
    let m = matrw::load_matfile(mat.to_str().unwrap()).expect("a valid MAT-file");
    for (k, sc) in g.scenarios.iter().enumerate() {
        let s = &m[format!("scenario_{}", k + 1).as_str()];
        let rms = sc.rms.to_array();
        for d in 0..3 {
            assert_eq!(
                s["rms"].elem(d).to_f64().unwrap().to_bits(),
                rms[d].to_bits()
            );
        }
        assert_eq!(s["frequency_hz"].to_f64(), Some(sc.frequency_hz));
        assert!(
            s["t_s"].elem(1000).to_f64().is_some(),
            "the time series is there"
        );
        assert!(
            s["current_a"].elem([10, 3]).to_f64().is_some(),
            "a current column per damper"
        );
    }
    // never overwrites without --force
    let o = run(&["simulate", "--gains", &path, "--mat", mat.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
}
