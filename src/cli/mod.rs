//! Command-line interface (clap). Subcommands only; each calls into the library.
use std::process::ExitCode;

/// Entry point of the binary.
pub fn main() -> ExitCode {
    ExitCode::SUCCESS
}
