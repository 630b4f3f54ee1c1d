//! Where the external programs and libraries live: the real SUMO binaries, SUMO_HOME, the
//! ONNX Runtime shared library, the project's Python and the plots' font; and the small
//! utilities every layer shares (content hashes).
//!
//! Everything is found by itself inside the project-local Python environment that
//! `scripts/setup` creates (`.venv`), with environment variables to override each piece:
//!
//! | what | override | default |
//! |---|---|---|
//! | the environment | `MPCFORMER_VENV` | `.venv` in the working directory or any parent, else in the project root |
//! | `sumo` | `MPCFORMER_SUMO` | `<site-packages>/sumo/bin/sumo` (the real binary, not the pip wrapper) |
//! | `netconvert` | `MPCFORMER_NETCONVERT` | `<site-packages>/sumo/bin/netconvert` |
//! | SUMO_HOME | `SUMO_HOME` | `<site-packages>/sumo` |
//! | libonnxruntime | `ORT_DYLIB_PATH` | `<site-packages>/onnxruntime/capi/libonnxruntime.so*` |
//! | Python | `MPCFORMER_PYTHON` | `<venv>/bin/python` |
//! | the project root (shipped files: models, scenarios, networks, scripts) | `MPCFORMER_ROOT` | the first directory holding `scenarios/offramp.toml`, from the working directory upwards, then from the executable's directory upwards |
//! | the shared NGSIM folder | `MPCFORMER_SHARED` (its `ngsim/`) | `<project root>/../shared/ngsim` |
//!
//! Nothing is found through the build-time crate path: a relocated binary finds the project from
//! where it runs or from `MPCFORMER_ROOT`.
//!
//! Also the small utilities every layer may use: [`fnv1a64`] (the one hash), [`write_atomic`]
//! (the one write-temporary-then-rename) and [`Progress`] (what a pipeline reports to its caller's
//! progress display).

use std::path::{Path, PathBuf};

/// A required tool could not be located.
#[derive(Debug, thiserror::Error)]
pub enum ToolError {
    #[error("no project Python environment found (looked for .venv from {searched_from} upwards and in the project root); run scripts/setup or set MPCFORMER_VENV")]
    NoVenv { searched_from: String },
    #[error("no project root found (looked for {ROOT_MARKER} from {searched_from} and from the executable's directory {exe_dir} upwards); run from inside the project or set MPCFORMER_ROOT")]
    NoProjectRoot { searched_from: String, exe_dir: String },
    #[error("{what} not found at {path} (set {override_var} to override; scripts/setup installs it)")]
    Missing { what: &'static str, path: PathBuf, override_var: &'static str },
    #[error("no site-packages directory under {0}")]
    NoSitePackages(PathBuf),
}

/// The project-local Python environment.
pub fn venv() -> Result<PathBuf, ToolError> {
    if let Some(v) = std::env::var_os("MPCFORMER_VENV") {
        return Ok(PathBuf::from(v));
    }
    let cwd = std::env::current_dir().unwrap_or_else(|_| PathBuf::from("."));
    for dir in cwd.ancestors() {
        let candidate = dir.join(".venv");
        if candidate.join("bin").is_dir() {
            return Ok(candidate);
        }
    }
    if let Ok(root) = project_root() {
        let candidate = root.join(".venv");
        if candidate.join("bin").is_dir() {
            return Ok(candidate);
        }
    }
    Err(ToolError::NoVenv { searched_from: cwd.display().to_string() })
}

/// A file only this project has, relative to its root.
const ROOT_MARKER: &str = "scenarios/offramp.toml";

/// The project root (see the module docs): `MPCFORMER_ROOT`, else the first directory holding
/// [`ROOT_MARKER`] from the working directory upwards, then from the executable's directory
/// upwards.
pub(crate) fn project_root() -> Result<PathBuf, ToolError> {
    if let Some(r) = std::env::var_os("MPCFORMER_ROOT") {
        let root = PathBuf::from(r);
        return existing("the project root's marker file", root.join(ROOT_MARKER), "MPCFORMER_ROOT").map(|_| root);
    }
    let cwd = std::env::current_dir().unwrap_or_else(|_| PathBuf::from("."));
    let exe_dir = std::env::current_exe().ok().and_then(|e| e.parent().map(Path::to_path_buf));
    for start in std::iter::once(cwd.clone()).chain(exe_dir.clone()) {
        if let Some(dir) = start.ancestors().find(|d| d.join(ROOT_MARKER).is_file()) {
            return Ok(dir.to_path_buf());
        }
    }
    Err(ToolError::NoProjectRoot {
        searched_from: cwd.display().to_string(),
        exe_dir: exe_dir.map_or_else(|| "(unknown)".into(), |d| d.display().to_string()),
    })
}

/// A file shipped with the project, `<project root>/<relative>`. Without a project root,
/// `relative` itself (against the working directory), so that loading it fails naming that
/// path; [`project_root`]'s error says how to point at the root.
pub(crate) fn project_file(relative: &str) -> PathBuf {
    project_root().map_or_else(|_| PathBuf::from(relative), |root| root.join(relative))
}

/// A command-line path to a shipped file (scenario, world, model): as given where it exists, else,
/// for a relative path, the same path under the project root (so the defaults work from any
/// directory inside or below the project, or with `MPCFORMER_ROOT`); else as given, so the
/// load error names it. A clap `value_parser`.
pub fn shipped_path(arg: &str) -> Result<PathBuf, String> {
    let given = PathBuf::from(arg);
    if given.exists() || given.is_absolute() {
        return Ok(given);
    }
    Ok(project_root().map(|root| root.join(&given)).ok().filter(|p| p.exists()).unwrap_or(given))
}

/// The shared NGSIM folder: `$MPCFORMER_SHARED/ngsim`, else `<project root>/../shared/ngsim`.
pub fn shared_ngsim_dir() -> PathBuf {
    match std::env::var_os("MPCFORMER_SHARED") {
        Some(d) => PathBuf::from(d).join("ngsim"),
        None => project_file("../shared/ngsim"),
    }
}

/// `<venv>/lib/pythonX.Y/site-packages`.
pub(crate) fn site_packages() -> Result<PathBuf, ToolError> {
    let venv = venv()?;
    let lib = venv.join("lib");
    let entries = std::fs::read_dir(&lib).map_err(|_| ToolError::NoSitePackages(venv.clone()))?;
    let mut found: Vec<PathBuf> = entries.filter_map(|e| e.ok()).map(|e| e.path().join("site-packages")).filter(|p| p.is_dir()).collect();
    found.sort();
    found.pop().ok_or(ToolError::NoSitePackages(venv))
}

fn existing(what: &'static str, path: PathBuf, override_var: &'static str) -> Result<PathBuf, ToolError> {
    if path.exists() {
        Ok(path)
    } else {
        Err(ToolError::Missing { what, path, override_var })
    }
}

fn tool_from_env_or(var: &'static str, what: &'static str, default: impl FnOnce() -> Result<PathBuf, ToolError>) -> Result<PathBuf, ToolError> {
    match std::env::var_os(var) {
        Some(p) => existing(what, PathBuf::from(p), var),
        None => existing(what, default()?, var),
    }
}

/// SUMO_HOME: the `sumo` package folder of the environment unless `SUMO_HOME` is set.
pub fn sumo_home() -> Result<PathBuf, ToolError> {
    tool_from_env_or("SUMO_HOME", "SUMO_HOME", || Ok(site_packages()?.join("sumo")))
}

/// The real `sumo` binary (never the pip wrapper script, which would outlive a kill).
pub fn sumo_binary() -> Result<PathBuf, ToolError> {
    tool_from_env_or("MPCFORMER_SUMO", "the sumo binary", || Ok(site_packages()?.join("sumo/bin/sumo")))
}

/// The real `netconvert` binary.
pub(crate) fn netconvert_binary() -> Result<PathBuf, ToolError> {
    tool_from_env_or("MPCFORMER_NETCONVERT", "the netconvert binary", || Ok(site_packages()?.join("sumo/bin/netconvert")))
}

/// The project's Python interpreter (the one with traci, libsumo and onnxruntime).
pub fn python() -> Result<PathBuf, ToolError> {
    tool_from_env_or("MPCFORMER_PYTHON", "the project Python", || Ok(venv()?.join("bin/python")))
}

/// `s` as the value of a double-quoted XML attribute (or element text): `&`, `<`, `>`, `"`
/// and `'` escaped, so a name from a file (a car-following model, an id) is one value, never
/// markup.
pub fn xml_escape(s: &str) -> std::borrow::Cow<'_, str> {
    if !s.contains(['&', '<', '>', '"', '\'']) {
        return std::borrow::Cow::Borrowed(s);
    }
    let mut out = String::with_capacity(s.len() + 8);
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            c => out.push(c),
        }
    }
    std::borrow::Cow::Owned(out)
}

/// `s` inside an XML comment: `--` (which would end or break it) spaced out.
pub fn xml_comment(s: &str) -> String {
    s.replace("--", "- -")
}

/// The environment variable that turns ONNX Runtime's telemetry off before it starts.
pub const ORT_TELEMETRY_OFF: &str = "ORT_DISABLE_TELEMETRY";

/// Turns ONNX Runtime's telemetry off for this process unless the user set
/// [`ORT_TELEMETRY_OFF`] themselves. ONNX Runtime 1.31's Linux builds record one event per
/// process (executable, CPU, memory, VM, a device id) into
/// `~/.cache/Microsoft/DeveloperTools/.onnxruntime/` when their environment is created, before
/// the API's `DisableTelemetryEvents` (`ort`'s `with_telemetry(false)`) can act; only
/// `ORT_DISABLE_TELEMETRY=1` set before then stops it (no event, no device id, no file). (ONNX
/// Runtime also skips it where a CI service's variable such as `CI` is set.) Call
/// before other threads run (the binary: first thing in `main`): it sets a process variable.
pub fn turn_onnxruntime_telemetry_off() {
    if std::env::var_os(ORT_TELEMETRY_OFF).is_none() {
        std::env::set_var(ORT_TELEMETRY_OFF, "1");
    }
}

/// The ONNX Runtime shared library from the `onnxruntime` wheel, for `ort`'s load-dynamic.
/// Asked for right before ONNX Runtime starts, so it also turns the runtime's telemetry off
/// ([`turn_onnxruntime_telemetry_off`]: the binary has done so in `main`, a library user such as
/// the tests or the Python extension may not have).
pub(crate) fn onnxruntime_library() -> Result<PathBuf, ToolError> {
    turn_onnxruntime_telemetry_off();
    tool_from_env_or("ORT_DYLIB_PATH", "libonnxruntime", || {
        let capi = site_packages()?.join("onnxruntime/capi");
        let mut libs: Vec<PathBuf> = std::fs::read_dir(&capi)
            .map(|rd| {
                rd.filter_map(|e| e.ok())
                    .map(|e| e.path())
                    .filter(|p| p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with("libonnxruntime.so")))
                    .collect()
            })
            .unwrap_or_default();
        libs.sort();
        Ok(libs.pop().unwrap_or_else(|| capi.join("libonnxruntime.so")))
    })
}

/// A command for a SUMO tool with SUMO_HOME set, so its data files are found.
pub fn sumo_command(binary: &Path) -> Result<std::process::Command, ToolError> {
    let mut cmd = std::process::Command::new(binary);
    cmd.env("SUMO_HOME", sumo_home()?);
    Ok(cmd)
}

/// What a long pipeline (a recording, an evaluation, a calibration) tells whoever shows its
/// progress, such as the binary's progress bars: the library only reports, the binary draws.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Progress {
    /// A stage of `steps` steps begins.
    Start { steps: u64 },
    /// One step of the stage is done (from any thread).
    Step,
    /// The stage is over.
    Done,
}

/// 64-bit FNV-1a (offset basis 0xcbf29ce484222325, prime 0x100000001b3) of `bytes`: the one
/// hash of the crate's content fingerprints, cache file names and RNG stream labels. An identity
/// check, not a defence against forged inputs.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// Writes `bytes` to `file` so that a reader sees the old file or the whole new one, never a
/// half-written file: through a temporary file in the same folder (see [`write_atomic_with`]).
pub fn write_atomic(file: &Path, bytes: &[u8]) -> std::io::Result<()> {
    write_atomic_with(file, |tmp| std::fs::write(tmp, bytes), |e| e)
}

/// Makes `file` with `write`, which is given a fresh temporary path in the same folder (a unique
/// name ending in `file`'s own name, so a writer that picks its format from the extension, such
/// as a PNG backend, sees the same one), then renames it onto `file` (atomic on one file
/// system). When `write` or the rename fails, the temporary file is removed and `file` is left
/// as it was; `io_error` turns a failed rename into the caller's error type.
pub fn write_atomic_with<E>(file: &Path, write: impl FnOnce(&Path) -> Result<(), E>, io_error: impl FnOnce(std::io::Error) -> E) -> Result<(), E> {
    use std::sync::atomic::{AtomicU64, Ordering};
    /// Tells apart the temporary files of one process (threads may write into one folder).
    static NEXT: AtomicU64 = AtomicU64::new(0);
    let name = file.file_name().map_or_else(|| "file".into(), |n| n.to_string_lossy().into_owned());
    let unique = format!(".{}-{}.partial.{name}", std::process::id(), NEXT.fetch_add(1, Ordering::Relaxed));
    let tmp = file.with_file_name(unique);
    let result = write(&tmp).and_then(|()| std::fs::rename(&tmp, file).map_err(io_error));
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// An error and its causes on one line, each cause once: most errors here already write their
/// source into their own message, so a cause whose text is already there is not repeated.
pub(crate) fn error_chain(e: &(dyn std::error::Error + 'static)) -> String {
    let mut out = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        let text = c.to_string();
        if !out.contains(&text) {
            out.push_str(": ");
            out.push_str(&text);
        }
        cause = c.source();
    }
    out
}

/// [`fnv1a64`] of a file's bytes as 16 hex digits.
pub fn file_fnv1a_hex(path: &Path) -> std::io::Result<String> {
    Ok(format!("{:016x}", fnv1a64(&std::fs::read(path)?)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv1a64_gives_the_published_test_vectors() {
        // The FNV authors' reference values for 64-bit FNV-1a.
        assert_eq!(fnv1a64(b""), 0xcbf2_9ce4_8422_2325, "the offset basis");
        assert_eq!(fnv1a64(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a64(b"foobar"), 0x8594_4171_f739_67e8);
    }

    #[test]
    fn write_atomic_replaces_the_file_and_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("table.md");
        write_atomic(&file, b"old").unwrap();
        write_atomic(&file, b"new").unwrap();
        assert_eq!(std::fs::read(&file).unwrap(), b"new");
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names, ["table.md"]);
    }

    #[test]
    fn a_failed_write_removes_its_temporary_and_keeps_the_old_file() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("plot.png");
        std::fs::write(&file, b"old").unwrap();
        let mut seen = None;
        let r = write_atomic_with(
            &file,
            |tmp| {
                seen = Some(tmp.to_path_buf());
                std::fs::write(tmp, b"half")?;
                Err(std::io::Error::other("drawing failed"))
            },
            |e| e,
        );
        assert_eq!(r.unwrap_err().to_string(), "drawing failed");
        let tmp = seen.unwrap();
        assert_eq!(tmp.parent(), Some(dir.path()), "the temporary file is in the same folder");
        assert!(tmp.to_string_lossy().ends_with(".png"), "and keeps the extension: {}", tmp.display());
        assert!(!tmp.exists());
        assert_eq!(std::fs::read(&file).unwrap(), b"old");
        // A folder that does not exist: an error, nothing left behind.
        assert!(write_atomic(&dir.path().join("missing/x.csv"), b"x").is_err());
    }

    #[test]
    fn finds_the_real_sumo_binary_not_the_wrapper() {
        let sumo = sumo_binary().expect("scripts/setup must have installed SUMO");
        // The pip wrapper is a Python script; the real binary is an ELF executable.
        let head = std::fs::read(&sumo).unwrap();
        assert_eq!(&head[..4], b"\x7fELF", "{} is not the real binary", sumo.display());
    }

    #[test]
    fn finds_the_project_root_from_the_working_directory() {
        // cargo runs tests in the crate root, which is the project root.
        let root = project_root().unwrap();
        assert!(root.join("Cargo.toml").is_file() && root.join(ROOT_MARKER).is_file(), "{}", root.display());
        assert_eq!(project_file("models/README.md"), root.join("models/README.md"));
    }

    #[test]
    fn finds_onnxruntime() {
        let lib = onnxruntime_library().expect("scripts/setup must have installed onnxruntime");
        assert!(lib.file_name().unwrap().to_str().unwrap().starts_with("libonnxruntime.so"));
    }
}
