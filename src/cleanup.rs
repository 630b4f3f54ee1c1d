//! What an interrupted process must not leave behind: the temporary folders it made and the SUMO
//! processes it started.
//!
//! Work folders and SUMO children are removed and killed by `Drop` on every normal exit path
//! (success, error, panic). A signal (SIGINT, SIGTERM, SIGHUP) ends the process without running
//! destructors, so each such folder and child is also registered here while it lives, and the
//! binary's signal thread (`cli::signals`) calls [`on_interrupt`] before it exits. SIGKILL
//! cannot be handled: on Linux every SUMO child is started with `PR_SET_PDEATHSIG`
//! ([`spawn_bound_to_process`], for TraCI's SUMO and the plain runs of calibration and
//! recording alike), so the kernel kills it with its parent, and a sweep's `OUT/.work` is
//! cleared at its next start.
//!
//! Other threads keep working while the interrupt is handled (a sweep worker whose SUMO was just
//! killed makes a fresh worker folder for its retry). So the interrupt closes the registry: a
//! temporary folder is created under its lock and never after the interrupt, and a folder or
//! child registered after it is removed or killed at once. Either way the thread asking then
//! parks until the process exits. Results are appended through [`unless_interrupted`], so no row
//! describes an episode the interrupt broke (its SUMO killed under it).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

enum Entry {
    /// A folder removed with everything in it.
    Dir(PathBuf),
    /// A child process killed (SIGKILL).
    Child(u32),
}

struct State {
    /// Set by the interrupt: nothing new is created or kept from then on.
    interrupted: bool,
    next: u64,
    live: BTreeMap<u64, Entry>,
}

/// The live folders and children of this process.
struct Registry(Mutex<State>);

/// Whether a registration was taken, or cleaned at once because the interrupt came first.
#[derive(Debug, PartialEq, Eq)]
enum Taken<T> {
    Live(T),
    Interrupted,
}

impl Registry {
    const fn new() -> Self {
        Self(Mutex::new(State { interrupted: false, next: 0, live: BTreeMap::new() }))
    }

    fn state(&self) -> MutexGuard<'_, State> {
        self.0.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn insert(state: &mut State, entry: Entry) -> u64 {
        let id = state.next;
        state.next += 1;
        state.live.insert(id, entry);
        id
    }

    /// Registers an existing folder or child; after the interrupt, removes or kills it at once.
    fn register(&self, entry: Entry) -> Taken<u64> {
        let mut state = self.state();
        if state.interrupted {
            clean(std::slice::from_ref(&entry));
            return Taken::Interrupted;
        }
        Taken::Live(Self::insert(&mut state, entry))
    }

    /// Creates a folder with `make` and registers it, both under the lock; never after the interrupt.
    fn create_dir(&self, make: impl FnOnce() -> std::io::Result<tempfile::TempDir>) -> Taken<std::io::Result<(u64, tempfile::TempDir)>> {
        let mut state = self.state();
        if state.interrupted {
            return Taken::Interrupted;
        }
        Taken::Live(make().map(|dir| (Self::insert(&mut state, Entry::Dir(dir.path().to_path_buf())), dir)))
    }

    /// Runs `write` under the lock unless the interrupt has begun.
    fn unless_interrupted<T>(&self, write: impl FnOnce() -> T) -> Taken<T> {
        let state = self.state();
        if state.interrupted {
            return Taken::Interrupted;
        }
        Taken::Live(write())
    }

    fn unregister(&self, id: u64) {
        self.state().live.remove(&id);
    }

    /// Closes the registry and cleans everything registered, holding the lock throughout so a
    /// thread registering meanwhile waits and then finds the registry closed.
    fn interrupt(&self) -> Cleaned {
        let mut state = self.state();
        state.interrupted = true;
        let live: Vec<Entry> = std::mem::take(&mut state.live).into_values().collect();
        clean(&live)
    }
}

static REGISTRY: Registry = Registry::new();

/// Parks the calling thread for good: the process is exiting after an interrupt.
fn park_until_exit() -> ! {
    loop {
        std::thread::park();
    }
}

/// How long a killed child may take to die before its folders are removed anyway.
const CHILD_DEATH_WAIT: Duration = Duration::from_secs(2);
/// How often removing a folder is tried (a dying writer may add a file during the first try).
const REMOVE_TRIES: usize = 5;

/// Kills the children, waits for them to die (they may be writing into the folders), then
/// removes the folders.
fn clean(entries: &[Entry]) -> Cleaned {
    let mut cleaned = Cleaned::default();
    let mut killed = Vec::new();
    for entry in entries {
        if let Entry::Child(pid) = entry {
            // SAFETY: kill(2) with a pid this process spawned and has not reaped (registrations
            // end when the child is reaped), so the pid cannot have been reused.
            if unsafe { libc::kill(*pid as libc::pid_t, libc::SIGKILL) } == 0 {
                cleaned.children_killed += 1;
                killed.push(*pid);
            }
        }
    }
    let t0 = Instant::now();
    while killed.iter().any(|&pid| alive(pid)) && t0.elapsed() < CHILD_DEATH_WAIT {
        std::thread::sleep(Duration::from_millis(10));
    }
    for entry in entries {
        if let Entry::Dir(path) = entry {
            for _ in 0..REMOVE_TRIES {
                if std::fs::remove_dir_all(path).is_ok() || !path.exists() {
                    cleaned.dirs_removed += 1;
                    break;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
        }
    }
    cleaned
}

/// Whether process `pid` still runs (not gone, not a zombie).
fn alive(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .is_ok_and(|s| s.rsplit_once(')').is_some_and(|(_, rest)| !rest.trim_start().starts_with('Z')))
}

/// A registration, undone when dropped (the owner has removed the folder or reaped the child).
#[derive(Debug)]
#[must_use = "the registration ends when this is dropped"]
pub(crate) struct Registered(u64);

impl Drop for Registered {
    fn drop(&mut self) {
        REGISTRY.unregister(self.0);
    }
}

fn register(entry: Entry) -> Registered {
    match REGISTRY.register(entry) {
        Taken::Live(id) => Registered(id),
        Taken::Interrupted => park_until_exit(),
    }
}

/// Registers a folder this process created, to be removed (recursively) on an interrupt.
pub(crate) fn register_dir(path: &Path) -> Registered {
    register(Entry::Dir(path.to_path_buf()))
}

/// Registers a child process, to be killed on an interrupt.
pub(crate) fn register_child(pid: u32) -> Registered {
    register(Entry::Child(pid))
}

/// Spawns `cmd` so that, on Linux, the child gets SIGKILL when this process dies, however it
/// dies (SIGKILL included): a SUMO started but not yet connected would otherwise wait for its
/// TraCI client forever. `PR_SET_PDEATHSIG` fires when the *thread* that forked exits, so every
/// spawn happens on one thread that lives as long as the process (`spawner`), never on a
/// worker thread that may end while its SUMO is meant to live on.
pub(crate) fn spawn_bound_to_process(cmd: std::process::Command) -> std::io::Result<std::process::Child> {
    #[cfg(target_os = "linux")]
    {
        use std::sync::mpsc;
        type Request = (std::process::Command, mpsc::Sender<std::io::Result<std::process::Child>>);
        // The spawner and the process it belongs to: a process forked from this one (Python's
        // multiprocessing, for one) inherits the sender but not the thread, so it starts its own.
        static SPAWNER: Mutex<Option<(u32, mpsc::Sender<Request>)>> = Mutex::new(None);
        let mut guard = SPAWNER.lock().unwrap_or_else(|p| p.into_inner());
        if guard.as_ref().is_none_or(|(pid, _)| *pid != std::process::id()) {
            let (tx, rx) = mpsc::channel::<Request>();
            std::thread::Builder::new().name("sumo-spawner".into()).spawn(move || {
                let parent = std::process::id();
                for (mut cmd, reply) in rx {
                    use std::os::unix::process::CommandExt;
                    // SAFETY: prctl and getppid are async-signal-safe; they only set and check
                    // this child's death signal.
                    unsafe {
                        cmd.pre_exec(move || {
                            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 {
                                return Err(std::io::Error::last_os_error());
                            }
                            // The parent died before the death signal was armed.
                            if libc::getppid() as u32 != parent {
                                return Err(std::io::Error::other("the parent process ended while SUMO was being started"));
                            }
                            Ok(())
                        });
                    }
                    let _ = reply.send(cmd.spawn());
                }
            })?;
            *guard = Some((std::process::id(), tx));
        }
        let (reply_tx, reply_rx) = mpsc::channel();
        let sent = guard.as_ref().map(|(_, tx)| tx.send((cmd, reply_tx)));
        drop(guard);
        match sent {
            Some(Ok(())) => reply_rx.recv().unwrap_or_else(|_| Err(std::io::Error::other("the SUMO spawner thread ended"))),
            _ => Err(std::io::Error::other("the SUMO spawner thread ended")),
        }
    }
    #[cfg(not(target_os = "linux"))]
    {
        let mut cmd = cmd;
        cmd.spawn()
    }
}

/// A temporary folder removed when dropped and on an interrupt.
#[derive(Debug)]
pub struct TempDir {
    // Field order: the registration ends before the folder goes.
    _registered: Registered,
    dir: tempfile::TempDir,
}

impl TempDir {
    /// The folder.
    pub fn path(&self) -> &Path {
        self.dir.path()
    }
}

/// A temporary folder in the system's temp directory.
pub fn tempdir() -> std::io::Result<TempDir> {
    create(tempfile::tempdir)
}

/// A temporary folder named `prefix` + random characters inside `parent`.
pub(crate) fn tempdir_in(parent: &Path, prefix: &str) -> std::io::Result<TempDir> {
    create(|| tempfile::Builder::new().prefix(prefix).tempdir_in(parent))
}

fn create(make: impl FnOnce() -> std::io::Result<tempfile::TempDir>) -> std::io::Result<TempDir> {
    match REGISTRY.create_dir(make) {
        Taken::Live(made) => made.map(|(id, dir)| TempDir { _registered: Registered(id), dir }),
        Taken::Interrupted => park_until_exit(),
    }
}

/// What [`on_interrupt`] did.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Cleaned {
    pub children_killed: usize,
    pub dirs_removed: usize,
}

/// Runs `write` unless the interrupt has begun, holding the registry's lock so the interrupt
/// cannot begin meanwhile; after the interrupt, parks until the process exits. For results: a row
/// written after the interrupt began could describe an episode the interrupt itself broke.
pub(crate) fn unless_interrupted<T>(write: impl FnOnce() -> T) -> T {
    match REGISTRY.unless_interrupted(write) {
        Taken::Live(value) => value,
        Taken::Interrupted => park_until_exit(),
    }
}

/// Parks the calling thread for good if the interrupt has begun (what it would report next may be
/// the interrupt's doing).
pub(crate) fn park_if_interrupted() {
    unless_interrupted(|| ());
}

/// Closes the registry, kills every registered child and then removes every registered folder
/// (children first: SUMO may be writing into its folder). Called once, by the signal thread,
/// right before exit.
pub(crate) fn on_interrupt() -> Cleaned {
    REGISTRY.interrupt()
}

/// For a host that handles the signal itself (the Python extension's SIGTERM handler): what the
/// binary's signal thread does before it exits, [`on_interrupt`] then [`settle`]; returns (SUMO
/// processes killed, folders removed). The process must exit right after: nothing new can be
/// created from then on.
pub fn clean_up_before_exit() -> (usize, usize) {
    let cleaned = on_interrupt();
    settle();
    (cleaned.children_killed, cleaned.dirs_removed)
}

/// Waits until no other thread is inside the registry (one may be removing what it registered
/// after the interrupt). Called by the signal thread after [`on_interrupt`], right before exit.
pub(crate) fn settle() {
    drop(REGISTRY.state());
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn registrations_end_with_their_owner() {
        let kept = tempdir().unwrap();
        let path = kept.path().to_path_buf();
        let inner = path.join("work");
        std::fs::create_dir(&inner).unwrap();
        let reg = register_dir(&inner);
        drop(reg);
        let holds = |p: &Path| REGISTRY.state().live.values().any(|e| matches!(e, Entry::Dir(d) if d == p));
        assert!(!holds(&inner));
        assert!(holds(&path));
        drop(kept);
        assert!(!path.exists());
        assert!(!holds(&path));
    }

    /// The race a sweep worker runs: its SUMO killed by the interrupt, it makes a fresh folder for
    /// the retry. After the interrupt nothing is created, and what is registered is removed at once.
    #[test]
    fn after_the_interrupt_nothing_new_is_created_or_kept() {
        let registry = Registry::new();
        let base = tempfile::tempdir().unwrap();
        let before = match registry.create_dir(|| tempfile::Builder::new().prefix("w-").tempdir_in(base.path())) {
            Taken::Live(made) => made.unwrap(),
            Taken::Interrupted => panic!("not interrupted yet"),
        };
        assert_eq!(registry.unless_interrupted(|| 7), Taken::Live(7), "before the interrupt results are written");
        let before_path = before.1.path().to_path_buf();
        let kept = before.1.keep();
        assert_eq!(kept, before_path);
        let cleaned = registry.interrupt();
        assert_eq!(cleaned, Cleaned { children_killed: 0, dirs_removed: 1 });
        assert!(!before_path.exists());
        let mut made = false;
        let late = registry.create_dir(|| {
            made = true;
            tempfile::tempdir_in(base.path())
        });
        assert!(matches!(late, Taken::Interrupted));
        assert!(!made, "a folder was created after the interrupt");
        let existing = base.path().join("made-before-registering");
        std::fs::create_dir(&existing).unwrap();
        std::fs::write(existing.join("file"), "x").unwrap();
        assert_eq!(registry.register(Entry::Dir(existing.clone())), Taken::Interrupted);
        assert!(!existing.exists(), "a folder registered after the interrupt is removed at once");
        assert!(registry.state().live.is_empty());
        let mut written = false;
        assert_eq!(registry.unless_interrupted(|| written = true), Taken::Interrupted);
        assert!(!written, "a result was written after the interrupt");
    }

    #[test]
    fn a_child_registered_after_the_interrupt_is_killed_at_once() {
        let registry = Registry::new();
        let _ = registry.interrupt();
        let mut child = std::process::Command::new("sleep").arg("30").spawn().unwrap();
        assert_eq!(registry.register(Entry::Child(child.id())), Taken::Interrupted);
        let status = child.wait().unwrap();
        use std::os::unix::process::ExitStatusExt;
        assert_eq!(status.signal(), Some(libc::SIGKILL));
    }
}
