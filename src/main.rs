//! The `mrtune` binary: glue only. Everything it does lives in the library; this file and
//! `cli/` are the only places with clap, indicatif, anyhow, paths and the terminal.

// The CLI's job enums exist once per process; boxing their large variants buys nothing.
#![allow(clippy::large_enum_variant)]

mod cli;

fn main() -> std::process::ExitCode {
    cli::main()
}
