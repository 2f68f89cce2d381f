//! `bevloc`: the firmware-style binary for the ECU. It links the runtime and its sources
//! (V4L2 cameras, replay folders) but no simulator or host tool; those are `bevloc-host`
//! (tools/). `main` only parses, logs and maps errors to exit codes.

use std::process::ExitCode;

use bevloc_board::alloc_count::CountingAllocator;
use bevloc_board::args::{ProfileArgs, RunArgs};
use bevloc_board::{exit, profile_bundle, run_loop};
use clap::{Parser, Subcommand};

/// Every record carries the allocations the loop made for its set (`bevloc.allocations`).
#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

/// bevloc: visual semantic localisation on the ECU.
///
/// Exit codes: 0 success; 1 failure while working (an output that cannot be written); 2 usage
/// error or bad input (bad arguments, a malformed profile, map, rig or model, a camera that
/// cannot be opened). Logging goes to stderr; set RUST_LOG (error, warn, info, debug, trace)
/// to change how much. Demo, evaluation, rendering, datasets and the simulated source are in
/// the host tool, `bevloc-host`.
#[derive(Debug, Parser)]
#[command(name = "bevloc", version, about, long_about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// The live loop from a board profile (TOML): frames from the profile's source (V4L2
    /// cameras or a replay folder), one record per set to the profile's sink.
    Run(RunArgs),
    /// Where a model bundle spends its time: tract's time per operator for the trunk (one
    /// camera) and the head, on the bundle's golden sample, as a markdown table per graph.
    Profile(ProfileArgs),
}

fn main() -> ExitCode {
    exit::init_logging();
    let cli = Cli::parse();
    exit::finish(match cli.command {
        Command::Run(args) => run_loop::run(&args, None),
        Command::Profile(args) => profile_bundle::run(&args),
    })
}
