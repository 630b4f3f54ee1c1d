//! Errors of the TraCI client.

use std::fmt;

/// A message that could not be decoded: where and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DecodeError {
    /// Byte offset in the message (0 = first byte after the 4-byte message length).
    pub offset: usize,
    pub what: String,
}

impl fmt::Display for DecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "malformed TraCI message at byte {}: {}", self.offset, self.what)
    }
}

impl std::error::Error for DecodeError {}

/// Everything that can go wrong talking to SUMO.
#[derive(Debug, thiserror::Error)]
pub enum TraciError {
    #[error("TraCI I/O error ({context}): {source}")]
    Io {
        context: String,
        #[source]
        source: std::io::Error,
    },
    #[error(transparent)]
    Malformed(#[from] DecodeError),
    /// SUMO answered a command with an error status; the connection stays usable.
    #[error("SUMO rejected command 0x{command:02x}{}: {message}", object.as_ref().map(|o| format!(" for '{o}'")).unwrap_or_default())]
    Sumo { command: u8, object: Option<String>, message: String },
    #[error("SUMO answered command 0x{sent:02x} with a response to 0x{received:02x}")]
    UnexpectedResponse { sent: u8, received: u8 },
    #[error("SUMO closed the connection{}", exit_info(.exit_code, .stderr_tail))]
    SumoExited { exit_code: Option<i32>, stderr_tail: Vec<String> },
    #[error("no answer from SUMO within {seconds:.1} s ({context})")]
    Timeout { seconds: f64, context: String },
    #[error("could not start SUMO ({binary}): {reason}{}", exit_info(&None, .stderr_tail))]
    Launch { binary: String, reason: String, stderr_tail: Vec<String> },
    #[error("value of {what} has type {found}, expected {expected}")]
    WrongType { what: String, expected: &'static str, found: &'static str },
}

fn exit_info(code: &Option<i32>, tail: &[String]) -> String {
    let mut s = String::new();
    if let Some(c) = code {
        s.push_str(&format!(" (SUMO exited with code {c})"));
    }
    if !tail.is_empty() {
        s.push_str("; last SUMO output:\n  ");
        s.push_str(&tail.join("\n  "));
    }
    s
}

impl TraciError {
    pub(crate) fn io(context: impl Into<String>, source: std::io::Error) -> Self {
        TraciError::Io { context: context.into(), source }
    }
}

pub type Result<T> = std::result::Result<T, TraciError>;
