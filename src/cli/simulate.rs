//! `mrtune simulate`: one controller against the passive rig at each excitation frequency.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use clap::ValueEnum;
use plotters::style::RGBColor;

use super::util::{ensure_new, load_damper, load_rig};
use super::{input, io, CliResult, Failure};
use mrtune::config::{ControllerConfig, FuzzyPidConfig, PidConfig, RigConfig, SkyhookConfig};
use mrtune::sim::report::{compare, ScenarioReport};
use mrtune::sim::{MemoryTrace, Scenario, Simulator, TraceSink, TraceStep};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ControllerKind {
    Passive,
    PassiveOff,
    PassiveOn,
    Pid,
    FuzzyPid,
    Skyhook,
    /// Balance logic (on-off unless the config's controller says otherwise).
    Balance,
    /// The envelope-scheduled controller (default: the causal scheduler of spec §4.6).
    Scheduled,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Format {
    Table,
    Json,
}

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Rig config (TOML); default: the embedded configs/rig.toml.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Outer controller (default: the config's).
    #[arg(long, value_enum)]
    controller: Option<ControllerKind>,
    /// PID proportional gain [kg].
    #[arg(long)]
    kp: Option<f64>,
    /// PID integral gain [N·s/m].
    #[arg(long)]
    ki: Option<f64>,
    /// PID derivative gain [kg·s].
    #[arg(long)]
    kd: Option<f64>,
    /// Constant coil current [A] (selects the constant-current controller).
    #[arg(long, conflicts_with = "controller")]
    current: Option<f64>,
    /// Damper model file (TOML) replacing the configured damper.
    #[arg(long)]
    damper: Option<PathBuf>,
    /// Excitation frequency [Hz]; repeat for several (default: the config's, 5 and 10 Hz).
    #[arg(long = "freq")]
    freq: Vec<f64>,
    /// Simulated time [s]; the metric window ends here.
    #[arg(long)]
    duration: Option<f64>,
    /// Integrator step [s].
    #[arg(long)]
    dt: Option<f64>,
    /// Simulate the gains of this gain set (best.json): its controller and force loop, on its
    /// rig and with its objective's frequencies and simulation settings unless overridden.
    #[arg(long, conflicts_with_all = ["controller", "current", "kp", "ki", "kd"])]
    gains: Option<PathBuf>,
    /// Engine run-up: the speed ramps linearly from this frequency [Hz] to each scenario's
    /// over `--ramp` seconds (needs --ramp).
    #[arg(long, requires = "ramp")]
    run_up_from: Option<f64>,
    /// Duration of the run-up ramp [s].
    #[arg(long, requires = "run_up_from")]
    ramp: Option<f64>,
    /// Write the time series of every scenario to this CSV file (and its geometry to the
    /// same name with `.json`).
    #[arg(long)]
    trace: Option<PathBuf>,
    /// Keep every N-th integration step in the trace (a smaller file for plotting; a replay
    /// of the control law needs every step).
    #[arg(long, default_value_t = 1, requires = "trace", value_parser = clap::value_parser!(u64).range(1..))]
    trace_every: u64,
    /// Plot bounce acceleration, coil current and transmitted force against time (passive
    /// against the controller), one PNG per scenario: FILE.png, or FILE_<f>Hz.png for several.
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Write a MATLAB MAT-file (v7, compressed; MATLAB and scipy.io.loadmat read it) with every
    /// scenario's time series and metrics, for the controller and the passive mount.
    #[arg(long)]
    mat: Option<PathBuf>,
    /// Overwrite an existing trace file.
    #[arg(long)]
    force: bool,
    /// Output format.
    #[arg(long, value_enum, default_value = "table")]
    format: Format,
}

/// Applies the command-line overrides to the rig config and validates the result.
fn resolve(a: &Args) -> Result<RigConfig, super::Failure> {
    let gains = a.gains.as_deref().map(super::verify::load).transpose()?;
    let mut cfg = match (&a.config, &gains) {
        (Some(p), _) => load_rig(p)?,
        // the gain set's own rig and objective settings, as `verify` simulates them
        (None, Some(g)) => g.tuned_rig(),
        (None, None) => RigConfig::default(),
    };
    if let Some(g) = &gains {
        cfg.controller = g.controller_config.clone();
        cfg.force_tracking = g.force_tracking;
    }
    if let (Some(from), Some(ramp)) = (a.run_up_from, a.ramp) {
        cfg.excitation.run_up = Some(mrtune::config::RunUpConfig {
            from_hz: from,
            ramp_s: ramp,
        });
    }
    if let Some(p) = &a.damper {
        cfg.damper = load_damper(p)?;
    }
    if let Some(k) = a.controller {
        let same = |c: &ControllerConfig, name: &str| c.name() == name;
        cfg.controller = match k {
            ControllerKind::Passive => ControllerConfig::Passive,
            ControllerKind::PassiveOff => ControllerConfig::PassiveOff,
            ControllerKind::PassiveOn => ControllerConfig::PassiveOn,
            ControllerKind::Pid if same(&cfg.controller, "pid") => cfg.controller.clone(),
            ControllerKind::Pid => ControllerConfig::Pid(PidConfig::default()),
            ControllerKind::FuzzyPid if same(&cfg.controller, "fuzzy-pid") => {
                cfg.controller.clone()
            }
            ControllerKind::FuzzyPid => ControllerConfig::FuzzyPid(FuzzyPidConfig::default()),
            ControllerKind::Skyhook if same(&cfg.controller, "skyhook") => cfg.controller.clone(),
            ControllerKind::Skyhook => ControllerConfig::Skyhook(SkyhookConfig::default()),
            ControllerKind::Balance if same(&cfg.controller, "balance") => cfg.controller.clone(),
            ControllerKind::Balance => ControllerConfig::Balance(Default::default()),
            ControllerKind::Scheduled if same(&cfg.controller, "scheduled") => {
                cfg.controller.clone()
            }
            ControllerKind::Scheduled => ControllerConfig::Scheduled(Default::default()),
        };
    }
    if let Some(i) = a.current {
        cfg.controller = ControllerConfig::Constant { current_a: i };
    }
    if a.kp.is_some() || a.ki.is_some() || a.kd.is_some() {
        match &mut cfg.controller {
            ControllerConfig::Pid(p) => {
                p.kp = a.kp.unwrap_or(p.kp);
                p.ki = a.ki.unwrap_or(p.ki);
                p.kd = a.kd.unwrap_or(p.kd);
            }
            ControllerConfig::FuzzyPid(f) if a.kp.is_none() && a.ki.is_none() => {
                f.kd = a.kd.unwrap_or(f.kd);
            }
            c => {
                return Err(input(anyhow::anyhow!(
                    "--kp/--ki/--kd need the pid controller (fuzzy-pid takes --kd only), not {}",
                    c.name()
                )))
            }
        }
    }
    if !a.freq.is_empty() {
        cfg.excitation.frequencies_hz = a.freq.clone();
        cfg.excitation.sweep = None;
    }
    if let Some(i) = a.current {
        let i_max = cfg.damper.i_max_a;
        if !(0.0..=i_max).contains(&i) {
            return Err(input(anyhow::anyhow!(
                "--current {i} A is outside the coil's range [0, {i_max}] A (damper.i_max_a); \
                 the drive would clamp it to {} A",
                i.clamp(0.0, i_max)
            )));
        }
    }
    if let Some(d) = a.duration {
        let t0 = cfg.simulation.window_s[0];
        if d.is_finite() && d > 0.0 && d <= t0 {
            return Err(input(anyhow::anyhow!(
                "--duration {d} s ends before the metric window begins: RMS and peak are taken \
                 from t = {t0} s (simulation.window_s, after the start-up transient) to the end; \
                 give --duration > {t0}, or move simulation.window_s in the rig config"
            )));
        }
        cfg.simulation.duration_s = d;
        cfg.simulation.window_s[1] = d;
    }
    if let Some(dt) = a.dt {
        let configured = cfg.simulation.dt_s;
        if dt > configured {
            eprintln!(
                "warning: --dt {dt} s is coarser than the configured step ({configured} s). \
                 The fixed-step RK4 result depends on the step; compare with a run at \
                 --dt {configured} before trusting these figures (spec §6.1)."
            );
        }
        cfg.simulation.dt_s = dt;
    }
    cfg.validate()
        .context("invalid settings after command-line overrides (--freq sets excitation.frequencies_hz, --duration simulation.duration_s and the window's end, --dt simulation.dt_s, --current controller.current_a)")
        .map_err(input)?;
    Ok(cfg)
}

/// CSV trace writer: one row per step and scenario.
struct CsvTrace<W: Write> {
    w: csv::Writer<W>,
    freq: f64,
    excitation: Option<mrtune::model::Excitation>,
    row: Vec<String>,
    err: Option<csv::Error>,
    bar: Option<indicatif::ProgressBar>,
    /// Keep every `every`-th step; `step` counts them within the scenario.
    every: u64,
    step: u64,
}

/// A trace cell: shortest round-trip text, so a reader gets mrtune's bits back.
fn cell(x: f64) -> String {
    format!("{x:e}")
}

impl<W: Write> TraceSink for CsvTrace<W> {
    fn record(&mut self, s: &TraceStep<'_>) {
        if let Some(b) = &self.bar {
            b.inc(1);
        }
        self.step += 1;
        if self.err.is_some() || !(self.step - 1).is_multiple_of(self.every) {
            return;
        }
        let nd = s.v.len();
        self.row.clear();
        self.row.push(self.freq.to_string());
        self.row.push(format!("{:.6}", s.t));
        let speed = self.excitation.map_or(f64::NAN, |e| {
            e.kinematics(s.t).1 / (2.0 * std::f64::consts::PI)
        });
        self.row.push(cell(speed));
        for val in s.x[..3].iter().chain(s.acc.iter()) {
            self.row.push(cell(*val));
        }
        for d in 0..nd {
            self.row.push(cell(s.v[d]));
            self.row.push(cell(s.f[d]));
            self.row.push(cell(s.i[d]));
            self.row.push(cell(s.i_cmd[d]));
            self.row.push(cell(s.f_des[d]));
        }
        for val in s.ft {
            self.row.push(cell(*val));
        }
        self.row.push(cell(s.ft_total));
        // the law's inputs, on the steps that began with a control sample
        for d in 0..nd {
            for x in [
                s.read.map(|r| r.acc[d]),
                s.read.map(|r| r.vel[d]),
                s.read.map(|r| r.disp[d]),
                s.read.map(|r| r.force[d]),
            ] {
                self.row.push(x.map_or(String::new(), cell));
            }
        }
        self.row
            .push(s.read.map_or(String::new(), |r| cell(r.speed_hz)));
        if let Err(e) = self.w.write_record(&self.row) {
            self.err = Some(e);
        }
    }
}

/// The trace's column names (docs/formats.md#simulate---trace): per damper named by its
/// mount, per mount the transmitted force, then what the law read at each control sample.
fn trace_header(sim: &Simulator) -> Vec<String> {
    let mut header: Vec<String> = [
        "frequency_hz",
        "time_s",
        "speed_hz",
        "z_m",
        "theta_rad",
        "phi_rad",
        "z_acc_m_s2",
        "theta_acc_rad_s2",
        "phi_acc_rad_s2",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let names = damper_names(sim);
    for n in &names {
        for col in ["v_{}_m_s", "f_{}_n", "i_{}_a", "icmd_{}_a", "fdes_{}_n"] {
            header.push(col.replace("{}", n));
        }
    }
    for m in &sim.plant.mounts {
        header.push(format!("ft_{}_n", m.name));
    }
    header.push("ft_total_n".into());
    for n in &names {
        for col in [
            "read_acc_{}_m_s2",
            "read_vel_{}_m_s",
            "read_disp_{}_m",
            "read_force_{}_n",
        ] {
            header.push(col.replace("{}", n));
        }
    }
    header.push("read_speed_hz".into());
    header
}

/// `trace.csv` → `trace.json`: the trace's geometry and timing beside it.
fn trace_meta_path(trace: &std::path::Path) -> PathBuf {
    trace.with_extension("json")
}

/// The dampers' names: their mounts' where there is one damper per mount.
pub fn damper_names(sim: &Simulator) -> Vec<String> {
    if sim.dampers() == sim.plant.mounts.len() {
        sim.plant.mounts.iter().map(|m| m.name.clone()).collect()
    } else {
        (0..sim.dampers()).map(|d| format!("damper{d}")).collect()
    }
}

/// The geometry and timing a reader of a trace needs (written beside it as `<trace>.json`
/// and into a MAT-file's `meta`): mounts, dampers and the steps.
pub fn trace_meta(sim: &Simulator, cfg: &RigConfig) -> serde_json::Value {
    let mounts: Vec<_> = cfg
        .plant
        .mounts
        .iter()
        .map(|m| {
            serde_json::json!({
                "name": m.name,
                "position_m": m.position_m,
                "stiffness_n_per_m": m.stiffness_n_per_m,
                "damping_n_s_per_m": m.damping_n_s_per_m,
            })
        })
        .collect();
    let dampers: Vec<_> = damper_names(sim)
        .iter()
        .zip(&sim.sites)
        .map(|(n, s)| {
            serde_json::json!({
                "name": n,
                "position_m": [s.x, s.y],
                "stiffness_n_per_m": s.stiffness,
                "reads_body_signals": s.body_feedback,
            })
        })
        .collect();
    serde_json::json!({
        "controller": cfg.controller.name(),
        "integration_step_s": cfg.simulation.dt_s,
        "control_period_s": mrtune::sim::sensing::ControlClock::new(&cfg.simulation).period(),
        "i_max_a": cfg.damper.i_max_a,
        "mounts": mounts,
        "dampers": dampers,
        "mount_signal": "at a point (x, y) of the body: z + x·θ + y·φ, likewise for velocities and accelerations",
    })
}

pub fn run(a: Args) -> CliResult {
    let cfg = resolve(&a)?;
    let sim = Simulator::from(&cfg);
    let name = cfg.controller.name();
    let scenarios = sim.scenarios();
    let reports: Vec<ScenarioReport> = scenarios.iter().map(|sc| compare(&sim, name, sc)).collect();

    if let Some(path) = &a.trace {
        write_trace(path, &a, &cfg, &sim, &scenarios)?;
    }
    if let Some(path) = &a.mat {
        write_mat(path, a.force, &cfg, &sim, &scenarios, &reports)?;
    }
    if let Some(p) = &a.plot {
        write_plots(p, a.force, &cfg, &sim, &scenarios)?;
    }
    match a.format {
        Format::Json => {
            let out = serde_json::json!({ "scenarios": reports });
            println!("{}", serde_json::to_string_pretty(&out).map_err(io)?);
        }
        Format::Table => print_table(&reports),
    }
    Ok(ExitCode::SUCCESS)
}

/// `--trace FILE`: every step of every scenario as CSV, with its metadata beside it.
fn write_trace(
    path: &Path,
    a: &Args,
    cfg: &RigConfig,
    sim: &Simulator,
    scenarios: &[Scenario],
) -> Result<(), Failure> {
    ensure_new(path, a.force)?;
    let meta_path = trace_meta_path(path);
    ensure_new(&meta_path, a.force)?;
    let file = std::fs::File::create(path)
        .with_context(|| format!("cannot create {}", path.display()))
        .map_err(io)?;
    let header = trace_header(sim);
    let steps = cfg.simulation.steps() as u64 * scenarios.len() as u64;
    let mut sink = CsvTrace {
        w: csv::Writer::from_writer(std::io::BufWriter::new(file)),
        freq: 0.0,
        excitation: None,
        row: Vec::new(),
        err: None,
        bar: super::util::progress(steps, "steps traced"),
        every: a.trace_every,
        step: 0,
    };
    sink.w.write_record(&header).map_err(io)?;
    for sc in scenarios {
        sink.freq = sc.frequency_hz;
        sink.excitation = Some(sc.excitation);
        sink.step = 0;
        // a diverged run still leaves its trace up to the divergence
        let _ = sim.run_traced(sc, &mut sim.workspace(), &mut sink);
    }
    if let Some(e) = sink.err.take() {
        return Err(io(
            anyhow::Error::new(e).context(format!("writing {}", path.display()))
        ));
    }
    sink.w
        .flush()
        .with_context(|| format!("writing {}", path.display()))
        .map_err(io)?;
    if let Some(b) = sink.bar.take() {
        b.finish_and_clear();
    }
    let mut meta = trace_meta(sim, cfg);
    meta["trace_every_steps"] = serde_json::json!(a.trace_every);
    meta["columns"] = serde_json::json!(trace_header(sim));
    let text = serde_json::to_string_pretty(&meta).map_err(io)?;
    super::util::write_atomic(&meta_path, text.as_bytes())?;
    eprintln!("wrote {} and {}", path.display(), meta_path.display());
    Ok(())
}

/// `--mat FILE`: the traces of the controller and the passive mount as a MATLAB file.
fn write_mat(
    path: &Path,
    force: bool,
    cfg: &RigConfig,
    sim: &Simulator,
    scenarios: &[Scenario],
    reports: &[ScenarioReport],
) -> Result<(), Failure> {
    let name = cfg.controller.name();
    ensure_new(path, force)?;
    let mut traces = Vec::new();
    for sc in scenarios {
        let pas = sim.passive();
        let mut tp = MemoryTrace::default();
        let _ = pas.run_traced(sc, &mut pas.workspace(), &mut tp);
        let mut tc = MemoryTrace::default();
        let _ = sim.run_traced(sc, &mut sim.workspace(), &mut tc);
        traces.push((tc, tp));
    }
    let meta = super::mat::Meta {
        dampers: damper_names(sim)
            .into_iter()
            .zip(&sim.sites)
            .map(|(n, s)| (n, s.x, s.y, s.stiffness))
            .collect(),
        mounts: cfg
            .plant
            .mounts
            .iter()
            .map(|m| {
                (
                    m.name.clone(),
                    m.position_m[0],
                    m.position_m[1],
                    m.stiffness_n_per_m,
                    m.damping_n_s_per_m,
                )
            })
            .collect(),
        integration_step_s: cfg.simulation.dt_s,
        control_period_s: mrtune::sim::sensing::ControlClock::new(&cfg.simulation).period(),
    };
    super::mat::write(path, name, &meta, reports, &traces)
        .map_err(|e| io(e.context(format!("writing {}", path.display()))))?;
    eprintln!("wrote {}", path.display());
    Ok(())
}

/// `--plot FILE`: the signals of each scenario against the passive mount and both constant
/// currents, one PNG per scenario.
fn write_plots(
    p: &Path,
    force: bool,
    cfg: &RigConfig,
    sim: &Simulator,
    scenarios: &[Scenario],
) -> Result<(), Failure> {
    let name = cfg.controller.name();
    let many = scenarios.len() > 1;
    for sc in scenarios {
        let path = if many {
            let stem = p
                .file_stem()
                .map_or("plot".into(), |s| s.to_string_lossy().into_owned());
            p.with_file_name(format!("{stem}_{}Hz.png", sc.frequency_hz))
        } else {
            p.to_path_buf()
        };
        ensure_new(&path, force)?;
        let base = |c: &ControllerConfig| {
            let b = sim.with_outer(c.outer(sim.i_max));
            let mut t = MemoryTrace::default();
            let _ = b.run_traced(sc, &mut b.workspace(), &mut t);
            t
        };
        let tp = base(&ControllerConfig::Passive);
        let t_off = base(&ControllerConfig::PassiveOff);
        let t_on = base(&ControllerConfig::PassiveOn);
        let mut tc = MemoryTrace::default();
        let _ = sim.run_traced(sc, &mut sim.workspace(), &mut tc);
        let full = format!("dampers at {} A", cfg.damper.i_max_a);
        super::plots::signals(
            &path,
            &format!(
                "{} at {} Hz{}",
                name,
                sc.frequency_hz,
                cfg.excitation.run_up.map_or(String::new(), |r| format!(
                    ", run-up from {} Hz over {} s",
                    r.from_hz, r.ramp_s
                ))
            ),
            &[
                ("passive mount", RGBColor(150, 150, 150), &tp),
                ("dampers at 0 A", RGBColor(230, 140, 0), &t_off),
                (&full, RGBColor(200, 30, 30), &t_on),
            ],
            &tc,
        )
        .map_err(|e| io(e.context(format!("writing {}", path.display()))))?;
        eprintln!("wrote {}", path.display());
    }
    Ok(())
}

fn print_table(reports: &[ScenarioReport]) {
    println!(
        "{:>7}  {:<11}  {:>26}  {:>26}  {:>8}  {:>16}",
        "f [Hz]",
        "controller",
        "RMS reduction % (z/θ/φ)",
        "peak reduction % (z/θ/φ)",
        "mean I",
        "F_T RMS [N] (↓%)"
    );
    for r in reports {
        if r.feasible {
            let a = r.rms_reduction_pct;
            let p = r.peak_reduction_pct;
            println!(
                "{:>7.2}  {:<11}  {:>8.1} {:>8.1} {:>8.1}  {:>8.1} {:>8.1} {:>8.1}  {:>6.3} A  {:>8.2} ({:>5.1})",
                r.frequency_hz,
                r.controller,
                a.bounce,
                a.pitch,
                a.roll,
                p.bounce,
                p.pitch,
                p.roll,
                r.mean_current_a,
                r.transmitted_force_rms_n,
                r.transmitted_force_rms_reduction_pct
            );
        } else {
            println!(
                "{:>7.2}  {:<11}  infeasible: {}",
                r.frequency_hz,
                r.controller,
                r.failure.as_deref().unwrap_or("")
            );
        }
    }
    println!();
    println!(
        "{:>7}  {:<29}  {:<29}  {:>12}",
        "f [Hz]", "passive RMS z̈, θ̈, φ̈", "controlled RMS z̈, θ̈, φ̈", "passive F_T"
    );
    for r in reports {
        println!(
            "{:>7.2}  {:>9.4} {:>9.4} {:>9.4}  {:>9.4} {:>9.4} {:>9.4}  {:>10.2} N",
            r.frequency_hz,
            r.passive_rms.bounce,
            r.passive_rms.pitch,
            r.passive_rms.roll,
            r.rms.bounce,
            r.rms.pitch,
            r.rms.roll,
            r.passive_transmitted_force_rms_n
        );
    }
}
