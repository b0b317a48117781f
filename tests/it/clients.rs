//! The exports opened in their real clients: a C compiler replays a recorded trace through
//! each family's exported law, GNU Octave (with its fuzzy-logic toolkit) loads the `.fis`, runs
//! the `.m` and loads the `.mat`, scipy loads the `.mat`, and headless Chromium renders
//! `report.html` at desktop and phone widths. Each test says so on stderr and passes where its
//! client is missing (`.ci/run` installs them all).

use std::path::{Path, PathBuf};
use std::process::Command;

use mrtune::config::ControllerConfig;
use mrtune::control::FuzzyScheduler;
use mrtune::objective::run::GainSet;

use super::cli::{run, stderr};

fn golden_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("results/golden")
        .join(name)
}

fn load(path: &Path) -> GainSet {
    GainSet::from_json(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// The first of `names` that answers `--version` (or `probe`), if any.
fn client(names: &[&str], probe: &[&str]) -> Option<String> {
    names
        .iter()
        .find(|c| {
            Command::new(c)
                .args(if probe.is_empty() {
                    &["--version"][..]
                } else {
                    probe
                })
                .output()
                .is_ok_and(|o| o.status.success())
        })
        .map(|c| c.to_string())
}

/// A gain set written to `dir` after `edit` changed its JSON (a family's other mode).
fn variant(dir: &Path, name: &str, tag: &str, edit: impl Fn(&mut serde_json::Value)) -> PathBuf {
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(golden_path(name)).unwrap()).unwrap();
    edit(&mut v);
    let p = dir.join(format!("{tag}.json"));
    std::fs::write(&p, serde_json::to_string(&v).unwrap()).unwrap();
    p
}

/// What one recorded trace holds for a replay: per row, whether the law ran and what it read,
/// and what mrtune commanded and drove.
struct Trace {
    dampers: usize,
    rows: Vec<Row>,
}

struct Row {
    read: Option<(Vec<[f64; 4]>, f64)>,
    i_cmd: Vec<f64>,
    f_des: Vec<f64>,
    current: Vec<f64>,
}

fn read_trace(path: &Path) -> Trace {
    let mut r = csv::Reader::from_path(path).unwrap();
    let h: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
    let col = |name: &str| {
        h.iter()
            .position(|c| c == name)
            .unwrap_or_else(|| panic!("{name}"))
    };
    let names: Vec<String> = h
        .iter()
        .filter_map(|c| {
            c.strip_prefix("icmd_")?
                .strip_suffix("_a")
                .map(String::from)
        })
        .collect();
    let num = |s: &str| -> f64 {
        if s == "NaN" {
            f64::NAN
        } else {
            s.parse().unwrap()
        }
    };
    let mut rows = Vec::new();
    for rec in r.records() {
        let rec = rec.unwrap();
        let get = |c: &str| num(&rec[col(c)]);
        let speed = &rec[col("read_speed_hz")];
        let read = (!speed.is_empty()).then(|| {
            let per: Vec<[f64; 4]> = names
                .iter()
                .map(|n| {
                    [
                        get(&format!("read_acc_{n}_m_s2")),
                        get(&format!("read_vel_{n}_m_s")),
                        get(&format!("read_disp_{n}_m")),
                        get(&format!("read_force_{n}_n")),
                    ]
                })
                .collect();
            (per, num(speed))
        });
        rows.push(Row {
            read,
            i_cmd: names.iter().map(|n| get(&format!("icmd_{n}_a"))).collect(),
            f_des: names.iter().map(|n| get(&format!("fdes_{n}_n"))).collect(),
            current: names.iter().map(|n| get(&format!("i_{n}_a"))).collect(),
        });
    }
    Trace {
        dampers: names.len(),
        rows,
    }
}

const REPLAY: &str = r#"#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "g.h"
/* stdin: per row a flag (1: the law ran), then per damper acc vel disp force, then the speed;
 * stdout: per row and damper the current command, the force demand and the coil current */
int main(void) {
    mrtune_damper_state st[MRTUNE_DAMPERS];
    double drv[MRTUNE_DAMPERS] = {0}, cur[MRTUNE_DAMPERS] = {0};
    double icmd[MRTUNE_DAMPERS] = {0}, fdes[MRTUNE_DAMPERS];
    mrtune_inputs in[MRTUNE_DAMPERS];
    char tok[64];
    int d, tick;
    memset(st, 0, sizeof st);
    for (d = 0; d < MRTUNE_DAMPERS; d++) fdes[d] = NAN;
    while (scanf("%d", &tick) == 1) {
        double speed;
        for (d = 0; d < MRTUNE_DAMPERS; d++) {
            double *v[4];
            int j;
            v[0] = &in[d].acc; v[1] = &in[d].vel; v[2] = &in[d].disp; v[3] = &in[d].force;
            for (j = 0; j < 4; j++) {
                if (scanf("%63s", tok) != 1) return 2;
                *v[j] = strtod(tok, NULL);
            }
        }
        if (scanf("%63s", tok) != 1) return 2;
        speed = strtod(tok, NULL);
        for (d = 0; d < MRTUNE_DAMPERS; d++) {
            in[d].speed_hz = speed;
            if (tick) icmd[d] = mrtune_control(&st[d], d, &in[d], MRTUNE_CONTROL_PERIOD_S, &fdes[d]);
            mrtune_coil(&drv[d], &cur[d], icmd[d], MRTUNE_INTEGRATION_STEP_S);
            printf("%.17g %.17g %.17g\n", icmd[d], fdes[d], cur[d]);
        }
    }
    return 0;
}
"#;

use super::common::{cc, skip};

/// Replays the gain set's recorded trace through its exported C law and compares every
/// current command, force demand and coil current with mrtune's.
fn replay(cc: &str, dir: &Path, gains: &Path, freq: f64, what: &str) {
    let g = load(gains);
    let rig = g.tuned_rig();
    // the shortest run with a metric window: the law's inputs and outputs are all recorded
    let duration = rig.simulation.window_s[0] + 0.25;
    let case = dir.join(what);
    std::fs::create_dir_all(&case).unwrap();
    let o = run(&[
        "export",
        gains.to_str().unwrap(),
        "--format",
        "c",
        "--out",
        case.join("g.h").to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{what}: {}", stderr(&o));
    let trace = case.join("t.csv");
    let o = run(&[
        "simulate",
        "--gains",
        gains.to_str().unwrap(),
        "--freq",
        &freq.to_string(),
        "--duration",
        &duration.to_string(),
        "--trace",
        trace.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{what}: {}", stderr(&o));
    let t = read_trace(&trace);
    assert_eq!(t.dampers, 4, "{what}: one damper per mount");
    let mut input = String::new();
    let mut ticks = 0;
    for row in &t.rows {
        match &row.read {
            Some((per, speed)) => {
                ticks += 1;
                input.push('1');
                for p in per {
                    for x in p {
                        input.push_str(&format!(" {x:e}"));
                    }
                }
                input.push_str(&format!(" {speed:e}\n"));
            }
            None => input.push_str(&format!("0{}\n", " 0 0 0 0".repeat(t.dampers) + " 0")),
        }
    }
    assert!(ticks > 100, "{what}: the law ran {ticks} times");
    std::fs::write(case.join("main.c"), REPLAY).unwrap();
    let exe = case.join("replay");
    let o = Command::new(cc)
        .current_dir(&case)
        .args([
            "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "main.c", "-lm", "-o",
        ])
        .arg(&exe)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{what}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    std::fs::write(case.join("in.txt"), input).unwrap();
    let o = Command::new(&exe)
        .stdin(std::fs::File::open(case.join("in.txt")).unwrap())
        .output()
        .unwrap();
    assert!(o.status.success(), "{what}: replay failed");
    let out = String::from_utf8(o.stdout).unwrap();
    let mut lines = out.lines();
    let (mut worst, mut forces) = (0.0_f64, 0usize);
    for (k, row) in t.rows.iter().enumerate() {
        for d in 0..t.dampers {
            let line = lines
                .next()
                .unwrap_or_else(|| panic!("{what}: row {k} missing"));
            let x: Vec<f64> = line.split(' ').map(|s| s.parse().unwrap()).collect();
            let (ic, fd, cur) = (row.i_cmd[d], row.f_des[d], row.current[d]);
            assert!(
                (x[0] - ic).abs() <= 1e-12,
                "{what}: row {k} damper {d}: command {} A in C, {ic} A in mrtune",
                x[0]
            );
            assert!(
                (x[2] - cur).abs() <= 1e-12,
                "{what}: row {k} damper {d}: coil {} A in C, {cur} A in mrtune",
                x[2]
            );
            if fd.is_nan() {
                assert!(x[1].is_nan(), "{what}: row {k}: a force demand in C only");
            } else {
                forces += 1;
                assert!(
                    (x[1] - fd).abs() <= 1e-9 * fd.abs().max(1.0),
                    "{what}: row {k} damper {d}: demand {} N in C, {fd} N in mrtune",
                    x[1]
                );
            }
            worst = worst.max((x[0] - ic).abs()).max((x[2] - cur).abs());
        }
    }
    assert!(lines.next().is_none(), "{what}: extra output");
    let moved = t.rows.iter().any(|r| r.i_cmd.iter().any(|&i| i > 1e-3));
    assert!(moved, "{what}: the law never commanded a current");
    eprintln!(
        "{what}: {} rows, {ticks} control samples, {forces} force demands, worst |ΔI| {worst:e} A",
        t.rows.len()
    );
}

/// Every tuned family's exported C law (and each family's other modes) reproduces mrtune's
/// current commands from a recorded trace within 1e-12 A: PID, fuzzy PID, the fuzzy PID with
/// rules, the fuzzy PID on engine-order inputs, envelope- and speed-scheduled (with sensors,
/// 1 kHz sampling and a slew-limited driver), balance logic continuous and on-off, and a
/// skyhook-output schedule.
#[test]
fn every_family_s_c_law_replays_its_trace() {
    let Some(cc) = cc() else {
        return skip("a C compiler");
    };
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    for (name, freq) in [
        ("pid.json", 10.0),
        ("fuzzy_pid.json", 5.0),
        ("isolation_fuzzy_pid.json", 10.0),
        ("isolation_fuzzy_rules.json", 3.0),
        ("isolation_scheduled.json", 10.0),
        ("isolation_speed.json", 10.0),
        ("isolation_balance.json", 10.0),
    ] {
        replay(&cc, d, &golden_path(name), freq, name);
    }
    let on_off = variant(d, "isolation_balance.json", "balance_on_off", |v| {
        v["controller_config"]["mode"] = "on-off".into();
    });
    replay(&cc, d, &on_off, 10.0, "balance on-off");
    let sky = variant(d, "isolation_scheduled.json", "scheduled_skyhook", |v| {
        let values = [2000.0, 1500.0, 300.0, 0.0];
        let c = &mut v["controller_config"];
        c["output"] = "skyhook".into();
        c["values"] = serde_json::json!(values);
        // the parameters are a copy of the config's genes
        for p in v["parameters"].as_array_mut().unwrap() {
            if let Some(k) = p["name"].as_str().and_then(|n| n.strip_prefix("value")) {
                p["value"] = values[k.parse::<usize>().unwrap() - 1].into();
            }
        }
    });
    replay(&cc, d, &sky, 5.0, "scheduled skyhook output");
    let order = variant(d, "isolation_fuzzy_pid.json", "fuzzy_engine_order", |v| {
        v["controller_config"]["inputs"] = "engine-order".into();
    });
    replay(&cc, d, &order, 10.0, "fuzzy PID on engine-order inputs");
}

/// The header compiles as C++17 too (a C++ ECU project includes it).
#[test]
fn the_c_header_compiles_as_cxx() {
    let Some(cxx) = client(&["c++", "g++", "clang++"], &[]) else {
        return skip("a C++ compiler");
    };
    let dir = tempfile::tempdir().unwrap();
    for name in [
        "isolation_speed.json",
        "isolation_balance.json",
        "fuzzy_pid.json",
    ] {
        let h = dir.path().join("g.h");
        export_golden(name, "c", &h);
        super::common::assert_header_compiles(&cxx, "c++17", "c++", &h, name);
    }
}

/// Octave with the fuzzy-logic toolkit, or None.
fn octave() -> Option<String> {
    let oct = client(
        &["octave-cli", "octave"],
        &["--no-gui", "--quiet", "--eval", "1;"],
    )?;
    Some(oct)
}

/// Runs an Octave script; its stdout.
fn octave_eval(oct: &str, script: &str) -> String {
    let o = Command::new(oct)
        .args(["--no-gui", "--quiet", "--no-init-file", "--eval", script])
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "octave failed: {}\n{}",
        String::from_utf8_lossy(&o.stderr),
        script
    );
    String::from_utf8(o.stdout).unwrap()
}

fn has_fuzzy_toolkit(oct: &str) -> bool {
    // Octave 7 may print an unrelated "error: ignoring const execution_exception" at exit,
    // so the answer is read from stdout
    Command::new(oct)
        .args([
            "--no-gui",
            "--quiet",
            "--eval",
            "pkg load fuzzy-logic-toolkit; printf('loaded\\n')",
        ])
        .output()
        .is_ok_and(|o| o.status.success() && String::from_utf8_lossy(&o.stdout).contains("loaded"))
}

/// Every fuzzy golden set's `.fis` loads in Octave's fuzzy-logic toolkit (`readfis`) and
/// `evalfis` matches mrtune's scheduler within 1e-9 on a grid over the clipped inputs.
#[test]
fn every_fis_loads_and_evaluates_in_octave() {
    let Some(oct) = octave() else {
        return skip("GNU Octave");
    };
    if !has_fuzzy_toolkit(&oct) {
        return skip("Octave's fuzzy-logic-toolkit");
    }
    let dir = tempfile::tempdir().unwrap();
    let grid: Vec<(f64, f64)> = (0..=12)
        .flat_map(|i| (0..=12).map(move |j| (-1.2 + 0.2 * i as f64, -1.2 + 0.2 * j as f64)))
        .chain([(0.0, 0.0), (0.013, -0.004), (-0.37, 0.91)])
        .collect();
    let pts = grid
        .iter()
        .map(|(a, v)| format!("{a:e} {v:e}"))
        .collect::<Vec<_>>()
        .join("; ");
    for name in [
        "fuzzy_pid.json",
        "isolation_fuzzy_pid.json",
        "isolation_fuzzy_rules.json",
    ] {
        let g = load(&golden_path(name));
        let ControllerConfig::FuzzyPid(cfg) = &g.controller_config else {
            unreachable!()
        };
        let fis = dir.path().join(name.replace(".json", ".fis"));
        let o = run(&[
            "export",
            golden_path(name).to_str().unwrap(),
            "--format",
            "fis",
            "--out",
            fis.to_str().unwrap(),
        ]);
        super::common::assert_ok(&o);
        let out = octave_eval(
            &oct,
            &format!(
                "pkg load fuzzy-logic-toolkit; f = readfis('{}'); u = max(-1, min(1, [{pts}])); y = evalfis(u, f); printf('%.17g %.17g\\n', y');",
                fis.display()
            ),
        );
        let s = FuzzyScheduler::from(cfg);
        let ys: Vec<Vec<f64>> = out
            .lines()
            .map(|l| l.split_whitespace().map(|x| x.parse().unwrap()).collect())
            .collect();
        assert_eq!(ys.len(), grid.len(), "{name}: {out}");
        for ((a, v), y) in grid.iter().zip(&ys) {
            let (kp, ki) = s.schedule(a * cfg.accel_norm_m_s2, v * cfg.vel_norm_m_s);
            for (got, want, what) in [(y[0], kp, "Kp"), (y[1], ki, "Ki")] {
                assert!(
                    (got - want).abs() <= 1e-9 * want.abs().max(1.0),
                    "{name}: {what} at ({a}, {v}): Octave {got}, mrtune {want}"
                );
            }
        }
    }
}

/// The `.m` script runs in Octave, and the struct it defines holds every tuned parameter bit
/// for bit, the rule tables and the damper geometry.
#[test]
fn the_matlab_script_runs_in_octave() {
    let Some(oct) = octave() else {
        return skip("GNU Octave");
    };
    let dir = tempfile::tempdir().unwrap();
    for name in ["isolation_fuzzy_rules.json", "isolation_speed.json"] {
        let g = load(&golden_path(name));
        let m = dir.path().join("gains_export.m");
        export_golden(name, "matlab", &m);
        let fields = g
            .parameters
            .iter()
            .map(|p| format!("printf('%s %.17g\\n', '{0}', gains.{0});", p.name))
            .collect::<String>();
        let out = octave_eval(
            &oct,
            &format!(
                "run('{}'); {fields} printf('dampers %d\\n', numel(gains.dampers.names)); printf('stiffness %.17g\\n', gains.dampers.stiffness_n_per_m(1)); printf('period %.17g\\n', gains.control_period_s);",
                m.display()
            ),
        );
        let got: std::collections::BTreeMap<&str, f64> = out
            .lines()
            .filter_map(|l| {
                let (k, v) = l.split_once(' ')?;
                Some((k, v.trim().parse().ok()?))
            })
            .collect();
        for p in &g.parameters {
            assert_eq!(
                got.get(p.name.as_str()).map(|x| x.to_bits()),
                Some(p.value.to_bits()),
                "{name}: {}",
                p.name
            );
        }
        assert_eq!(got.get("dampers"), Some(&4.0), "{name}: {out}");
        let rig = g.tuned_rig();
        assert_eq!(
            got.get("stiffness").copied(),
            Some(rig.plant.mounts[0].stiffness_n_per_m),
            "{name}"
        );
        let period = mrtune::sim::sensing::ControlClock::new(&rig.simulation).period();
        assert_eq!(
            got.get("period").map(|x| x.to_bits()),
            Some(period.to_bits()),
            "{name}"
        );
    }
}

/// `simulate --mat` loads in Octave and in scipy with the recorded metrics' bits, the commanded
/// current and force demand per damper, and the mount names.
#[test]
fn the_mat_file_loads_in_octave_and_scipy() {
    let g = load(&golden_path("isolation_balance.json"));
    let dir = tempfile::tempdir().unwrap();
    let mat = dir.path().join("s.mat");
    let o = run(&[
        "simulate",
        "--gains",
        golden_path("isolation_balance.json").to_str().unwrap(),
        "--freq",
        "10",
        "--mat",
        mat.to_str().unwrap(),
    ]);
    super::common::assert_ok(&o);
    let rig = g.tuned_rig();
    let sc = &g.scenarios.iter().find(|s| s.frequency_hz == 10.0).unwrap();
    let want = sc.rms.to_array()[0];
    let mut tried = 0;
    if let Some(oct) = octave() {
        tried += 1;
        let out = octave_eval(
            &oct,
            &format!(
                "s = load('{}'); c = s.scenario_1; printf('%.17g\\n', c.rms(1)); printf('%d %d\\n', size(c.current_command_a)); printf('%d\\n', size(c.force_demand_n, 2)); printf('%s\\n', c.damper_names{{1}}); printf('%.17g\\n', s.meta.damper_x_m(1));",
                mat.display()
            ),
        );
        let l: Vec<&str> = out.lines().collect();
        assert_eq!(
            l[0].parse::<f64>().unwrap().to_bits(),
            want.to_bits(),
            "{out}"
        );
        assert!(l[1].ends_with(" 4"), "four command columns: {out}");
        assert_eq!(l[2], "4", "{out}");
        assert_eq!(l[3], rig.plant.mounts[0].name, "{out}");
        assert_eq!(
            l[4].parse::<f64>().unwrap(),
            rig.plant.mounts[0].position_m[0]
        );
    } else {
        skip("GNU Octave");
    }
    let py = std::env::var("MRTUNE_TEST_PYTHON").unwrap_or_else(|_| "python3".into());
    if client(&[&py], &["-c", "import scipy.io"]).is_some() {
        tried += 1;
        let o = Command::new(&py)
            .args([
                "-c",
                "import sys, scipy.io as s; m = s.loadmat(sys.argv[1], squeeze_me=True); c = m['scenario_1']; print(repr(float(c['rms'].item()[0]))); print(c['current_command_a'].item().shape[1]); print(c['damper_names'].item()[0].strip())",
                mat.to_str().unwrap(),
            ])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let out = String::from_utf8(o.stdout).unwrap();
        let l: Vec<&str> = out.lines().collect();
        assert_eq!(
            l[0].parse::<f64>().unwrap().to_bits(),
            want.to_bits(),
            "{out}"
        );
        assert_eq!(l[1], "4", "{out}");
        assert_eq!(l[2], rig.plant.mounts[0].name, "{out}");
    } else {
        skip("scipy (set MRTUNE_TEST_PYTHON to a Python with scipy)");
    }
    eprintln!("the MAT-file was read by {tried} client(s)");
}

/// Headless Chromium, if installed.
fn chromium() -> Option<String> {
    client(&["chromium", "chromium-browser", "google-chrome"], &[])
}

/// Runs headless Chromium on `url` with `extra` flags and returns its stdout; fails after two
/// minutes (a hung browser must not hang the suite).
fn chromium_run(bin: &str, profile: &Path, extra: &[&str], url: &str) -> String {
    let mut child = Command::new(bin)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--allow-file-access-from-files",
            "--virtual-time-budget=5000",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .args(extra)
        .arg(url)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let start = std::time::Instant::now();
    loop {
        if child.try_wait().unwrap().is_some() {
            break;
        }
        if start.elapsed() > std::time::Duration::from_secs(120) {
            let _ = child.kill();
            panic!("chromium did not finish within 120 s");
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !err.contains("Uncaught") && !err.contains("CONSOLE"),
        "console errors: {err}"
    );
    String::from_utf8(o.stdout).unwrap()
}

/// `report.html` renders in headless Chromium at 1280 and at 390 px wide (a phone) with no
/// horizontal overflow, and a screenshot has the asked-for size.
#[test]
fn the_report_renders_at_desktop_and_phone_widths() {
    let Some(chrome) = chromium() else {
        return skip("Chromium");
    };
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let cfg = super::common::quick(dir.path(), "quick.toml", |t| t);
    let o = super::common::tune(&cfg, &out);
    super::common::assert_ok(&o);
    let page = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(page.contains("name=\"viewport\""), "a viewport meta");
    // figures in frequency order, each with a caption that says what it shows
    let (five, ten) = (
        page.find("id=\"time_5Hz.svg\""),
        page.find("id=\"time_10Hz.svg\""),
    );
    assert!(five.is_some() && five < ten, "5 Hz before 10 Hz");
    assert!(
        page.contains("Time history at 5 Hz"),
        "a caption, not only a file name"
    );
    // `report` through a moving link writes the run's own folder into the page
    let link = dir.path().join("latest");
    std::os::unix::fs::symlink(&out, &link).unwrap();
    let o = run(&["report", link.to_str().unwrap()]);
    super::common::assert_ok(&o);
    let again = std::fs::read_to_string(out.join("report.html")).unwrap();
    let real = std::fs::canonicalize(&out).unwrap();
    assert!(
        again.contains(&real.join("best.json").display().to_string())
            && !again.contains("latest/best.json"),
        "the page names the run's folder"
    );
    for width in [1280, 390] {
        // the page in a frame of that width: Chromium's own window has a minimum width
        let wrap = dir.path().join(format!("wrap{width}.html"));
        std::fs::write(
            &wrap,
            format!(
                "<!DOCTYPE html><html><body style=\"margin:0\"><iframe id=\"f\" src=\"{}\" style=\"width:{width}px;height:900px;border:0\"></iframe><script>document.getElementById('f').addEventListener('load', function () {{ var d = this.contentDocument.documentElement; var p = document.createElement('pre'); p.id = 'layout'; p.textContent = 'layout ' + d.scrollWidth + ' ' + d.clientWidth + ' ' + this.contentDocument.querySelectorAll('svg').length; document.body.appendChild(p); }});</script></body></html>",
                out.join("report.html").display()
            ),
        )
        .unwrap();
        let dom = chromium_run(
            &chrome,
            &dir.path().join(format!("profile{width}")),
            &["--window-size=1400,1000", "--dump-dom"],
            &format!("file://{}", wrap.display()),
        );
        let line = dom
            .lines()
            .find_map(|l| l.split("<pre id=\"layout\">").nth(1))
            .unwrap_or_else(|| panic!("no layout line in the DOM at {width} px"));
        let v: Vec<usize> = line
            .split(|c: char| !c.is_ascii_digit())
            .filter(|s| !s.is_empty())
            .take(3)
            .map(|s| s.parse().unwrap())
            .collect();
        assert!(
            v[0] <= v[1],
            "at {width} px the page is {} px wide in a {} px viewport",
            v[0],
            v[1]
        );
        assert!(v[2] >= 3, "every inline SVG is in the DOM: {}", v[2]);
        eprintln!(
            "report at {width} px: content {} px in {} px, {} SVGs",
            v[0], v[1], v[2]
        );
    }
    let shot = dir.path().join("shot.png");
    chromium_run(
        &chrome,
        &dir.path().join("profile_shot"),
        &[
            "--window-size=1280,900",
            &format!("--screenshot={}", shot.display()),
        ],
        &format!("file://{}", out.join("report.html").display()),
    );
    let png = std::fs::read(&shot).unwrap();
    let be = |o: usize| u32::from_be_bytes([png[o], png[o + 1], png[o + 2], png[o + 3]]);
    assert_eq!(&png[1..4], b"PNG");
    assert_eq!((be(16), be(20)), (1280, 900), "the screenshot's size");
    assert!(
        png.len() > 20_000,
        "the screenshot shows something: {} bytes",
        png.len()
    );
}

/// `mrtune export results/golden/<name> --format <format> --out <out> --force`, which must
/// succeed.
fn export_golden(name: &str, format: &str, out: &Path) {
    let o = run(&[
        "export",
        golden_path(name).to_str().unwrap(),
        "--format",
        format,
        "--out",
        out.to_str().unwrap(),
        "--force",
    ]);
    super::common::assert_ok(&o);
}
