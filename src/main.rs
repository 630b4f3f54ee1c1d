//! The `mpcformer` command line: parses arguments and calls the library; no logic here.
fn main() -> std::process::ExitCode {
    mpcformer::cli::main()
}
