//! How both binaries end: the error on one line and an exit code (0 success, 1 failure while
//! working, 2 usage error or bad input, the code clap uses for usage errors).

use std::process::ExitCode;

use crate::inputs::is_bad_input;

/// Exit code for a failure while working.
pub const EXIT_FAILURE: u8 = 1;
/// Exit code for a usage error or bad input (the same code clap uses for usage errors).
pub const EXIT_BAD_INPUT: u8 = 2;

/// env_logger: `log` needs a backend, and env_logger is the small standard one that honours
/// RUST_LOG; it writes to stderr so stdout stays clean for JSON.
pub fn init_logging() {
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("info"))
        .format_timestamp(None)
        .init();
}

/// Prints the error (if any) and gives the exit code.
pub fn finish(result: anyhow::Result<()>) -> ExitCode {
    match result {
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
pub fn message(err: &anyhow::Error) -> String {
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
