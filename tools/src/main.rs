//! `bevloc-host`: the host-side tools (demo, evaluation, rendering, datasets, towns, maps, the
//! oracle), `run` with the simulated source, and `record`. The ECU binary, `bevloc`, is in
//! board/ and links none of this.
//!
//! `main` only parses, logs and maps errors to exit codes (documented in [`cli::Cli`]: 0
//! success, 1 failure while working, 2 usage error or bad input); each subcommand lives in its
//! own module and returns `anyhow::Result`.

mod cli;
mod cmd_dataset;
mod cmd_demo;
mod cmd_eval;
mod cmd_map;
mod cmd_oracle;
mod cmd_record;
mod cmd_render;
mod cmd_town;
mod cmd_warp;
mod overlay;
mod sim;
mod topdown;

use std::process::ExitCode;

use bevloc_board::{exit, profile_bundle, run_loop};
use bevloc_core::ErrorKind;
use clap::Parser;

use crate::cli::{Cli, Command};

fn main() -> ExitCode {
    exit::init_logging();
    exit::finish_with(run(Cli::parse()), &sim_kind)
}

/// The kind of the simulator's errors, which the ECU binary's classifier does not know.
fn sim_kind(e: &(dyn std::error::Error + 'static)) -> Option<ErrorKind> {
    use bevloc_sim::{DatasetError, RenderError, SimFrameError, TownError, TrajectoryError};
    if let Some(e) = e.downcast_ref::<DatasetError>() {
        return Some(e.kind());
    }
    if let Some(e) = e.downcast_ref::<TownError>() {
        return Some(e.kind());
    }
    if let Some(e) = e.downcast_ref::<TrajectoryError>() {
        return Some(e.kind());
    }
    if let Some(e) = e.downcast_ref::<SimFrameError>() {
        return Some(e.kind());
    }
    e.downcast_ref::<RenderError>().map(RenderError::kind)
}

/// Runs one subcommand.
fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Map(args) => cmd_map::run(&args),
        Command::Render(args) => cmd_render::run(&args),
        Command::Dataset(args) => cmd_dataset::run(&args),
        Command::Demo(args) => cmd_demo::run(&args),
        Command::Eval(args) => cmd_eval::run(&args),
        Command::Run(args) => run_loop::run(&args, Some(&sim::Simulator)),
        Command::Record(args) => cmd_record::run(&args),
        Command::Profile(args) => profile_bundle::run(&args),
        Command::Warp(args) => cmd_warp::run(&args),
        Command::Town(args) => cmd_town::run(&args),
        Command::Oracle(args) => cmd_oracle::run(&args),
    }
}
