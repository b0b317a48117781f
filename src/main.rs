//! The `mrtune` binary: glue only. Everything it does lives in the library; this file and
//! `cli/` are the only places with clap, indicatif, anyhow, paths and the terminal.

mod cli;

fn main() -> std::process::ExitCode {
    cli::main()
}
