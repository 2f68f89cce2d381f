//! `bevloc`: the host-side tools (map statistics, rendering, dataset writing).
//!
//! `main` only parses, logs and maps errors to exit codes; each subcommand lives in its own
//! module and returns `anyhow::Result`. Exit codes are documented in [`cli::Cli`]: 0 success,
//! 1 failure while working, 2 usage error or bad input.

mod affinity;
mod cli;
mod cmd_dataset;
mod cmd_demo;
mod cmd_eval;
mod cmd_map;
mod cmd_oracle;
mod cmd_profile;
mod cmd_render;
mod cmd_run;
mod cmd_town;
mod inputs;
mod machine;
mod overlay;
mod pose_in;
mod pose_out;
mod profile;
mod session;
mod topdown;

use std::process::ExitCode;

use clap::Parser;

use crate::cli::{Cli, Command};
use crate::inputs::is_bad_input;

/// Exit code for a failure while working.
const EXIT_FAILURE: u8 = 1;
/// Exit code for a usage error or bad input (the same code clap uses for usage errors).
const EXIT_BAD_INPUT: u8 = 2;

fn main() -> ExitCode {
    // env_logger: `log` needs a backend, and env_logger is the small standard one that honours
    // RUST_LOG; it writes to stderr so stdout stays clean for JSON.
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("info"))
        .format_timestamp(None)
        .init();
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {}", message(&err));
            ExitCode::from(if is_bad_input(&err) {
                EXIT_BAD_INPUT
            } else {
                EXIT_FAILURE
            })
        }
    }
}

/// The error and its causes on one line. Library errors often repeat their source in their
/// own message (thiserror's `{source}`); a cause already in the text is not printed twice.
fn message(err: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in err.chain() {
        let part = cause.to_string();
        if text.contains(&part) {
            continue;
        }
        if !text.is_empty() {
            text.push_str(": ");
        }
        text.push_str(&part);
    }
    text
}

/// Runs one subcommand.
fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Map(args) => cmd_map::run(&args),
        Command::Render(args) => cmd_render::run(&args),
        Command::Dataset(args) => cmd_dataset::run(&args),
        Command::Demo(args) => cmd_demo::run(&args),
        Command::Eval(args) => cmd_eval::run(&args),
        Command::Run(args) => cmd_run::run(&args),
        Command::Profile(args) => cmd_profile::run(&args),
        Command::Town(args) => cmd_town::run(&args),
        Command::Oracle(args) => cmd_oracle::run(&args),
    }
}
