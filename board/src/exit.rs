//! How both binaries end: the error on one line and an exit code chosen from the error's kind
//! (0 success, 1 failure while working, 2 usage error or bad input, the code clap uses for
//! usage errors). The code comes from [`ErrorKind`], never from the error's text.

use std::error::Error;
use std::process::ExitCode;

use bevloc_core::ErrorKind;

use crate::inputs::BadInput;

/// Exit code for a failure while working (the system or the runtime).
pub const EXIT_FAILURE: u8 = 1;
/// Exit code for a usage error or bad input (the same code clap uses for usage errors).
pub const EXIT_BAD_INPUT: u8 = 2;

/// Says the kind of an error type the caller knows and this crate does not (the host tools
/// pass one for the simulator's errors).
pub type KindOf = dyn Fn(&(dyn Error + 'static)) -> Option<ErrorKind>;

/// env_logger: `log` needs a backend, and env_logger is the small standard one that honours
/// RUST_LOG; it writes to stderr so stdout stays clean for JSON.
pub fn init_logging() {
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("info"))
        .format_timestamp(None)
        .init();
}

/// The kind of one error if it is one of the product's library errors or [`BadInput`].
pub fn library_kind(e: &(dyn Error + 'static)) -> Option<ErrorKind> {
    use bevloc_runtime::{SetupError, StepError};
    if e.is::<BadInput>() {
        return Some(ErrorKind::Input);
    }
    // Outermost first: a wrapping error (SetupError, StepError) says the kind of what it wraps.
    if let Some(e) = e.downcast_ref::<SetupError>() {
        return Some(e.kind());
    }
    if let Some(e) = e.downcast_ref::<StepError>() {
        return Some(e.kind());
    }
    if let Some(e) = e.downcast_ref::<bevloc_calib::CalibError>() {
        return Some(e.kind());
    }
    if let Some(e) = e.downcast_ref::<bevloc_map::MapError>() {
        return Some(e.kind());
    }
    if let Some(e) = e.downcast_ref::<bevloc_map::QueryError>() {
        return Some(e.kind());
    }
    if let Some(e) = e.downcast_ref::<bevloc_map::CompileError>() {
        return Some(e.kind());
    }
    if let Some(e) = e.downcast_ref::<bevloc_map::BlobError>() {
        return Some(e.kind());
    }
    if let Some(e) = e.downcast_ref::<bevloc_map::RaggedError>() {
        return Some(e.kind());
    }
    if let Some(e) = e.downcast_ref::<bevloc_infer::BundleError>() {
        return Some(e.kind());
    }
    if let Some(e) = e.downcast_ref::<bevloc_infer::InferError>() {
        return Some(e.kind());
    }
    if let Some(e) = e.downcast_ref::<bevloc_infer::WorkerPanicked>() {
        return Some(e.kind());
    }
    if let Some(e) = e.downcast_ref::<bevloc_capture::CaptureError>() {
        return Some(e.kind());
    }
    if let Some(e) = e.downcast_ref::<bevloc_preprocess::PreprocessError>() {
        return Some(e.kind());
    }
    None
}

/// The kind of the outermost error in the chain that says one; the context strings anyhow
/// adds say none. `None`: no typed error in the chain (a plain I/O error, say).
pub fn kind_of(err: &anyhow::Error, extra: &KindOf) -> Option<ErrorKind> {
    err.chain()
        .find_map(|e| library_kind(e).or_else(|| extra(e)))
}

/// The exit code for an error of this kind.
pub fn exit_code(kind: Option<ErrorKind>) -> u8 {
    match kind {
        Some(ErrorKind::Input) => EXIT_BAD_INPUT,
        Some(ErrorKind::System | ErrorKind::Internal) | None => EXIT_FAILURE,
    }
}

/// Prints the error (if any) and gives the exit code; errors of the product's libraries only.
pub fn finish(result: anyhow::Result<()>) -> ExitCode {
    finish_with(result, &|_| None)
}

/// [`finish`], with `extra` saying the kind of error types beyond the product's libraries.
pub fn finish_with(result: anyhow::Result<()>, extra: &KindOf) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            let kind = kind_of(&err, extra);
            eprintln!("error: {}", message(&err));
            log::debug!("error kind: {}", kind.map_or("untyped", ErrorKind::as_str));
            ExitCode::from(exit_code(kind))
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

#[cfg(test)]
mod tests {
    use super::*;
    use bevloc_map::QueryError;

    fn kind(err: &anyhow::Error) -> Option<ErrorKind> {
        kind_of(err, &|_| None)
    }

    #[test]
    fn the_kind_is_found_through_context_and_maps_to_the_exit_code() {
        let err = anyhow::Error::from(BadInput("x".into())).context("outer");
        assert_eq!(kind(&err), Some(ErrorKind::Input));
        assert_eq!(exit_code(kind(&err)), EXIT_BAD_INPUT);
        let err = anyhow::Error::from(QueryError::OffMap { x: 1e4, y: 0.0 }).context("render");
        assert_eq!(kind(&err), Some(ErrorKind::Input));
        let plain = anyhow::anyhow!("disk full");
        assert_eq!(kind(&plain), None);
        assert_eq!(exit_code(kind(&plain)), EXIT_FAILURE);
    }

    #[test]
    fn a_wrapping_error_says_the_kind_of_what_it_wraps() {
        use bevloc_runtime::{SetupError, StepError};
        let thread = SetupError::Thread(std::io::Error::other("no threads"));
        assert_eq!(kind(&anyhow::Error::from(thread)), Some(ErrorKind::System));
        let pose = StepError::InitialPose(QueryError::NonFinitePose {
            x: f64::NAN,
            y: 0.0,
            yaw_rad: 0.0,
        });
        assert_eq!(kind(&anyhow::Error::from(pose)), Some(ErrorKind::Input));
        let infer = StepError::Infer(bevloc_infer::InferError::NonFinite {
            delta: [f32::NAN, 0.0, 0.0],
        });
        let err = anyhow::Error::from(infer).context("step 3");
        assert_eq!(kind(&err), Some(ErrorKind::Internal));
        assert_eq!(exit_code(kind(&err)), EXIT_FAILURE);
    }

    #[test]
    fn the_callers_classifier_names_types_the_libraries_do_not() {
        #[derive(Debug, thiserror::Error)]
        #[error("a tool's own error")]
        struct ToolError;
        let err = anyhow::Error::from(ToolError).context("tool");
        assert_eq!(kind(&err), None);
        let extra = |e: &(dyn Error + 'static)| e.is::<ToolError>().then_some(ErrorKind::Input);
        assert_eq!(kind_of(&err, &extra), Some(ErrorKind::Input));
    }
}
