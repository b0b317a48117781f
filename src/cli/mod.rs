//! Command-line layer: argument parsing, files, terminal output and exit codes.
//!
//! Exit codes (documented in the README and docs/guide.md):
//! - 0: success
//! - 1: `verify` found a regression
//! - 2: bad input: usage, unreadable or invalid config/data/checkpoint, refusing to overwrite
//! - 3: I/O failure while writing results
//! - 130 / 143: interrupted by SIGINT / SIGTERM (state saved)

mod c_export;
mod car;
mod characterize;
mod cluster;
mod controller_export;
mod eval;
mod export;
mod external;
mod fit;
mod fit_args;
mod fit_plots;
mod folder;
mod html_report;
mod mat;
#[cfg(feature = "mpi")]
mod mpi;
mod pareto;
mod plots;
mod report;
mod report_cmd;
mod score;
mod simulate;
mod status;
mod study;
mod sweep;
mod tune;
mod util;
mod verify;
mod zn;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Classified failure of a command.
#[derive(Debug)]
pub enum Failure {
    /// Bad input: exit 2.
    Input(anyhow::Error),
    /// Writing results failed: exit 3.
    Io(anyhow::Error),
}

impl Failure {
    fn code(&self) -> u8 {
        match self {
            Failure::Input(_) => 2,
            Failure::Io(_) => 3,
        }
    }
    fn error(&self) -> &anyhow::Error {
        match self {
            Failure::Input(e) | Failure::Io(e) => e,
        }
    }
}

/// Shorthand constructors.
pub fn input<E: Into<anyhow::Error>>(e: E) -> Failure {
    Failure::Input(e.into())
}
pub fn io<E: Into<anyhow::Error>>(e: E) -> Failure {
    Failure::Io(e.into())
}

pub type CliResult = Result<ExitCode, Failure>;

#[derive(Parser, Debug)]
#[command(
    name = "mrtune",
    version,
    about = "Simulate and GA-tune the controllers of a semi-active MR-damper engine-mount rig"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Simulate the rig (passive baseline and one controller) at each excitation frequency.
    #[command(
        allow_negative_numbers = true,
        after_long_help = "Examples:\n  mrtune simulate --controller passive-on --freq 5 --freq 10\n  mrtune simulate --gains results/latest/best.json --trace trace.csv --plot signals.png\n  mrtune simulate --gains results/golden/isolation_scheduled.json --run-up-from 5 --ramp 3 --freq 20"
    )]
    Simulate(simulate::Args),
    /// Tune a controller with the GA; writes a results folder.
    #[command(
        allow_negative_numbers = true,
        after_long_help = "Examples:\n  mrtune tune                                   # the built-in quick config\n  mrtune tune configs/fuzzy_pid.toml --seed 2\n  mrtune tune configs/pid.toml --max-time 8h --out results/night\n  mrtune tune --resume results/night            # after a kill, ends where it would have"
    )]
    Tune(tune::Args),
    /// Re-simulate gain sets and compare every metric (exit 1 on a regression).
    #[command(
        allow_negative_numbers = true,
        after_long_help = "Examples:\n  mrtune verify results/golden/*.json\n  mrtune verify results/latest/best.json"
    )]
    Verify(verify::Args),
    /// Export a gain set for MATLAB, C or other tools.
    #[command(
        allow_negative_numbers = true,
        after_long_help = "Examples:\n  mrtune export results/latest/best.json --format matlab --out gains.m\n  mrtune export results/latest/best.json --format c --out mrtune_gains.h"
    )]
    Export(export::Args),
    /// The thesis comparison table: baselines, untuned and GA-tuned controllers vs passive.
    #[command(
        allow_negative_numbers = true,
        after_long_help = "Examples:\n  mrtune study results/latest/best.json\n  mrtune study --objective objectives/isolation_band.toml results/golden/isolation_scheduled.json"
    )]
    Study(study::Args),
    /// Run the virtual damper test rig and write a dataset (CSV + metadata).
    #[command(
        allow_negative_numbers = true,
        after_long_help = "Examples:\n  mrtune characterize --out data"
    )]
    Characterize(characterize::CharacterizeArgs),
    /// Fit a damper model (polynomial, hard-point, Bouc–Wen) to test data.
    #[command(
        allow_negative_numbers = true,
        after_long_help = "Examples:\n  mrtune fit --config configs/fit_sd1000.toml --out fit-sd1000\n  mrtune fit data/dataset.csv --model polynomial --method ls --out fit\n  mrtune fit data/dataset.csv --model bouc-wen --holdout 0.2 --out fit-bw"
    )]
    Fit(fit_args::FitArgs),
    /// Score a damper file on a test record: RMS error, R², Spencer's E_t, E_x, E_v.
    #[command(
        allow_negative_numbers = true,
        after_long_help = "Examples:\n  mrtune score fit-sd1000/damper.toml ../shared/data/sd1000/ranran_50_train.csv\n  mrtune score damper.toml record.csv --format json"
    )]
    Score(score::Args),
    /// Where a run stands (generation, best J and genes, running or not, ETA), from its files.
    #[command(after_long_help = "Examples:\n  mrtune status results/latest")]
    Status(status::Args),
    /// Frequency sweep: acceleration and transmitted-force ratios to passive, with a plot.
    #[command(
        allow_negative_numbers = true,
        after_long_help = "Examples:\n  mrtune sweep results/golden/isolation_scheduled.json --from 2 --to 40 --points 30"
    )]
    Sweep(sweep::Args),
    /// Ziegler–Nichols second method on the ideal-actuator model, with the spec's caveat.
    #[command(
        allow_negative_numbers = true,
        after_long_help = "Examples:\n  mrtune zn"
    )]
    Zn(zn::Args),
    /// Rewrite a finished run's report.html: baselines, sensitivity and every plot, from its files.
    #[command(after_long_help = "Examples:\n  mrtune report results/latest")]
    Report(report_cmd::ReportArgs),
    /// Print a shell completion script (bash, zsh, fish, elvish, powershell) to stdout.
    #[command(
        after_long_help = "Examples:\n  mrtune completions bash > ~/.local/share/bash-completion/completions/mrtune\n  mrtune completions zsh > ~/.zfunc/_mrtune"
    )]
    Completions {
        /// The shell to complete for.
        shell: clap_complete::Shell,
    },
    /// Print a man page (roff) to stdout, or write every page into a folder.
    #[command(
        after_long_help = "Examples:\n  mrtune man > ~/.local/share/man/man1/mrtune.1 && man mrtune\n  mrtune man tune | man -l -\n  mrtune man --out ~/.local/share/man/man1 && man mrtune-tune"
    )]
    Man {
        /// The subcommand whose page to print (mrtune-SUBCOMMAND(1)); default: mrtune(1).
        subcommand: Option<String>,
        /// Write every page (mrtune.1 and mrtune-SUBCOMMAND.1 for each subcommand) into this
        /// folder instead.
        #[arg(long, conflicts_with = "subcommand")]
        out: Option<std::path::PathBuf>,
        /// Replace pages that already exist in --out.
        #[arg(long, requires = "out")]
        force: bool,
    },
    /// Evaluate a run config's objective over JSON lines on stdin (for external optimisers).
    #[command(
        allow_negative_numbers = true,
        after_long_help = "Examples:\n  mrtune eval configs/pid.toml --describe\n  echo '{\"id\": 1, \"genome\": [10.0, 500.0, 0.01]}' | mrtune eval configs/pid.toml"
    )]
    Eval(eval::Args),
}

/// Lets a closed standard output end the process quietly, as it does for `head`'s other
/// inputs, instead of a panic. Rust ignores SIGPIPE by default, so `println!` panics on EPIPE.
/// `tune` keeps ignoring it: a vanished terminal must not cost a run its checkpoint.
#[cfg(unix)]
#[allow(unsafe_code)]
fn default_sigpipe() {
    // SAFETY: called once at start-up, before any thread exists; restoring a signal's default
    // disposition has no other effect on the process.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

#[cfg(not(unix))]
fn default_sigpipe() {}

/// `tune`, as rank 0 or a worker rank when an MPI launcher started this process (feature
/// `mpi`), or in one process.
#[cfg(feature = "mpi")]
fn run_tune(a: tune::Args) -> CliResult {
    match mpi::launch()? {
        mpi::Launch::Single => tune::run(a, None),
        mpi::Launch::Worker(u, threads) => mpi::serve(u, threads),
        mpi::Launch::Leader(l) => {
            // every way out of `tune` (done, interrupted, refused) releases the other ranks
            let r = tune::run(a, Some(&l));
            l.stop();
            r
        }
    }
}

#[cfg(not(feature = "mpi"))]
fn run_tune(a: tune::Args) -> CliResult {
    // one of several ranks of an MPI launcher: N copies of the same job would race for one
    // results folder (the lock stops all but one) and waste N - 1 allocations
    for var in ["OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "MV2_COMM_WORLD_SIZE"] {
        let ranks = std::env::var(var).ok().and_then(|v| v.parse::<u64>().ok());
        if let Some(n) = ranks.filter(|&n| n > 1) {
            return Err(input(anyhow::anyhow!(
                "started as one of {n} MPI ranks ({var} = {n}), but this mrtune was built without MPI; rebuild it with `cargo build --release --features mpi`, or run a single process"
            )));
        }
    }
    tune::run(a, None)
}

/// `mrtune man`: the top-level page, one subcommand's, or every page into a folder.
fn man(sub: Option<&str>, out: Option<&std::path::Path>, force: bool) -> CliResult {
    use clap::CommandFactory;
    // built, so that each subcommand is named `mrtune-<name>` as its page is
    let mut cmd = Cli::command().disable_help_subcommand(true);
    cmd.build();
    let render = |c: &clap::Command| -> Result<Vec<u8>, Failure> {
        let mut buf = Vec::new();
        clap_mangen::Man::new(c.clone())
            .render(&mut buf)
            .map_err(io)?;
        Ok(buf)
    };
    let subs: Vec<&clap::Command> = cmd.get_subcommands().filter(|c| !c.is_hide_set()).collect();
    if let Some(dir) = out {
        std::fs::create_dir_all(dir)
            .map_err(|e| io(anyhow::anyhow!("cannot create {}: {e}", dir.display())))?;
        let mut pages = vec![(dir.join("mrtune.1"), &cmd)];
        for c in &subs {
            pages.push((
                dir.join(format!(
                    "{}.1",
                    c.get_display_name().unwrap_or(c.get_name())
                )),
                c,
            ));
        }
        for (path, _) in &pages {
            util::ensure_new(path, force)?;
        }
        for (path, c) in &pages {
            util::write_atomic(path, &render(c)?)?;
        }
        eprintln!("wrote {} man pages into {}", pages.len(), dir.display());
        return Ok(ExitCode::SUCCESS);
    }
    let page = match sub {
        None => render(&cmd)?,
        Some(name) => {
            let c = subs.iter().find(|c| c.get_name() == name).ok_or_else(|| {
                input(anyhow::anyhow!(
                    "no subcommand `{name}`; the pages are: {}",
                    subs.iter()
                        .map(|c| c.get_name())
                        .collect::<Vec<_>>()
                        .join(", ")
                ))
            })?;
            render(c)?
        }
    };
    use std::io::Write;
    std::io::stdout().write_all(&page).map_err(io)?;
    Ok(ExitCode::SUCCESS)
}

/// Entry point of the binary.
pub fn main() -> ExitCode {
    if std::env::args().nth(1).is_none_or(|a| a != "tune") {
        default_sigpipe();
    }
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    let result = match cli.command {
        Command::Simulate(a) => simulate::run(a),
        Command::Tune(a) => run_tune(a),
        Command::Verify(a) => verify::run(a),
        Command::Export(a) => export::run(a),
        Command::Study(a) => study::run(a),
        Command::Characterize(a) => characterize::characterize_cmd(a),
        Command::Fit(a) => fit::fit_cmd(a),
        Command::Score(a) => score::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Zn(a) => zn::run(a),
        Command::Sweep(a) => sweep::run(a),
        Command::Status(a) => status::run(a),
        Command::Report(a) => report_cmd::report_cmd(a),
        Command::Completions { shell } => {
            use clap::CommandFactory;
            let mut cmd = Cli::command();
            clap_complete::generate(shell, &mut cmd, "mrtune", &mut std::io::stdout());
            Ok(ExitCode::SUCCESS)
        }
        Command::Man {
            subcommand,
            out,
            force,
        } => man(subcommand.as_deref(), out.as_deref(), force),
    };
    match result {
        Ok(code) => code,
        Err(f) => {
            eprintln!("error: {:#}", f.error());
            ExitCode::from(f.code())
        }
    }
}
