//! The closed set of error kinds: what a binary needs to know about a failure to act on it
//! (its exit code, whether to retry, whether to report a degraded state) without reading the
//! error's text.

/// What kind of failure an error is. Every library error of bevloc says its kind with a
/// `kind()` method; wrapping errors delegate to the error they wrap.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ErrorKind {
    /// The caller's input is at fault: a file, field, flag, rig, map, model bundle, frame or
    /// pose. Fixing the input fixes it.
    Input,
    /// The operating system or a device failed on valid input: a camera that stopped, a
    /// socket, a thread, a file that cannot be written.
    System,
    /// The runtime or the network failed on valid input (a graph that does not run, a
    /// non-finite output, a worker that panicked): a defect to report, not the caller's.
    Internal,
}

impl ErrorKind {
    /// The name logs and records use.
    pub const fn as_str(self) -> &'static str {
        match self {
            ErrorKind::Input => "input",
            ErrorKind::System => "system",
            ErrorKind::Internal => "internal",
        }
    }
}

impl core::fmt::Display for ErrorKind {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.as_str())
    }
}
