//! Starts the real SUMO binary on a free port, connects with short bounded retries, captures
//! its stderr, and kills it when dropped.
//!
//! Port choice is racy (another process may take the port between our probe and SUMO's bind).
//! Launches inside one process are serialised, and a SUMO that exits because its port was
//! taken is retried on a fresh port. A SUMO that runs but never accepts within
//! `connect_timeout` is an error at once (retrying it elsewhere only multiplies the wait).
//!
//! SUMO 1.28 listens on all interfaces and TraCI has no authentication, so the client connects
//! as soon as the port accepts and checks the peer twice: by its handshake (`client::launch`)
//! and, on Linux, by [`peer_owned_by`]: the server end of the established connection must be a
//! socket of the SUMO process started here (another process that grabbed the port first would
//! otherwise be driven as if it were our simulation). SUMO closes its listening socket after
//! the one accept, so the check looks at the connection, not the listener, and runs after the
//! handshake, when SUMO has certainly accepted. See the README's note on shared hosts.

use std::collections::VecDeque;
use std::ffi::OsString;
use std::io::{BufRead, BufReader};
use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4, TcpListener};
#[cfg(test)]
use std::path::Path;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use super::connection::Connection;
use super::error::{Result, TraciError};

/// Lines of SUMO's stderr kept for error messages.
const STDERR_LINES_KEPT: usize = 40;

/// How to start SUMO.
#[derive(Debug, Clone)]
pub struct LaunchOptions {
    /// The real `sumo` (or `sumo-gui`) binary. Default: [`crate::tools::sumo_binary`].
    pub binary: PathBuf,
    /// Arguments besides `--remote-port` (e.g. `-n net.xml -r routes.xml --step-length 0.1`).
    pub args: Vec<OsString>,
    /// Working directory of SUMO (default: inherit).
    pub working_dir: Option<PathBuf>,
    /// Give up connecting to one SUMO after this long (default 30 s: a SUMO on a loaded machine
    /// may take long to start; one that never accepts fails after this, not once per port).
    pub connect_timeout: Duration,
    /// Pause between connection attempts (default 20 ms).
    pub retry_interval: Duration,
    /// Fresh ports tried when a port turns out to be taken (default 5).
    pub port_attempts: u32,
    /// Read timeout for every answer (default 60 s).
    pub read_timeout: Duration,
    /// Largest message accepted from SUMO, bytes (default
    /// [`super::message::DEFAULT_MAX_MESSAGE_BYTES`]).
    pub max_message_bytes: usize,
}

impl LaunchOptions {
    /// Options for the project's SUMO binary with the given arguments.
    pub fn new(args: impl IntoIterator<Item = impl Into<OsString>>) -> std::result::Result<Self, crate::tools::ToolError> {
        Ok(Self::with_binary(crate::tools::sumo_binary()?, args))
    }
    pub fn with_binary(binary: PathBuf, args: impl IntoIterator<Item = impl Into<OsString>>) -> Self {
        Self {
            binary,
            args: args.into_iter().map(Into::into).collect(),
            working_dir: None,
            connect_timeout: Duration::from_secs(30),
            retry_interval: Duration::from_millis(20),
            port_attempts: 5,
            read_timeout: Duration::from_secs(60),
            max_message_bytes: super::message::DEFAULT_MAX_MESSAGE_BYTES,
        }
    }
}

/// A running SUMO child process. Killed (and reaped) on drop if still running.
#[derive(Debug)]
pub struct SumoProcess {
    child: Child,
    port: u16,
    stderr: Arc<Mutex<VecDeque<String>>>,
    exit_code: Option<Option<i32>>,
    /// Killed on an interrupt while running ([`crate::cleanup`]); dropped once reaped.
    registered: Option<crate::cleanup::Registered>,
}

impl SumoProcess {
    /// The TraCI port SUMO listens on.
    pub fn port(&self) -> u16 {
        self.port
    }
    /// The OS process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }
    /// The last lines SUMO wrote to stderr.
    pub fn stderr_tail(&self) -> Vec<String> {
        self.stderr.lock().map(|q| q.iter().cloned().collect()).unwrap_or_default()
    }
    /// Waits up to `limit` for SUMO to exit; its exit code (None if killed by a signal or still running).
    pub fn wait_exit(&mut self, limit: Duration) -> Option<i32> {
        if let Some(code) = self.exit_code {
            return code;
        }
        let start = Instant::now();
        loop {
            match self.child.try_wait() {
                Ok(Some(status)) => return self.record_exit(status),
                Ok(None) if start.elapsed() < limit => std::thread::sleep(Duration::from_millis(10)),
                _ => return None,
            }
        }
    }
    /// Whether SUMO has exited.
    pub fn has_exited(&mut self) -> bool {
        if self.exit_code.is_some() {
            return true;
        }
        match self.child.try_wait() {
            Ok(Some(status)) => {
                self.record_exit(status);
                true
            }
            _ => false,
        }
    }
    /// Keeps the exit status of the reaped child (after letting the stderr reader drain SUMO's
    /// final lines) and ends its interrupt registration.
    fn record_exit(&mut self, status: std::process::ExitStatus) -> Option<i32> {
        std::thread::sleep(Duration::from_millis(20));
        self.exit_code = Some(status.code());
        self.registered = None;
        status.code()
    }
    /// Kills SUMO (SIGKILL) and reaps it.
    pub fn kill(&mut self) {
        if self.exit_code.is_none() {
            let _ = self.child.kill();
            if let Ok(status) = self.child.wait() {
                self.exit_code = Some(status.code());
                self.registered = None;
            }
        }
    }
}

impl Drop for SumoProcess {
    fn drop(&mut self) {
        self.kill();
    }
}

/// Serialises port choice + spawn + connect within this process, so parallel workers never
/// pick the same port.
static LAUNCH_LOCK: Mutex<()> = Mutex::new(());

fn free_port() -> std::io::Result<u16> {
    let l = TcpListener::bind(SocketAddrV4::new(Ipv4Addr::LOCALHOST, 0))?;
    Ok(l.local_addr()?.port())
}

fn spawn(opts: &LaunchOptions, port: u16) -> Result<SumoProcess> {
    let mut cmd = Command::new(&opts.binary);
    if let Ok(home) = crate::tools::sumo_home() {
        cmd.env("SUMO_HOME", home);
    }
    cmd.args(&opts.args).arg("--remote-port").arg(port.to_string()).stdin(Stdio::null()).stdout(Stdio::null()).stderr(Stdio::piped());
    if let Some(dir) = &opts.working_dir {
        cmd.current_dir(dir);
    }
    let mut child = crate::cleanup::spawn_bound_to_process(cmd).map_err(|e| TraciError::Launch {
        binary: opts.binary.display().to_string(),
        reason: e.to_string(),
        stderr_tail: Vec::new(),
    })?;
    let stderr = Arc::new(Mutex::new(VecDeque::with_capacity(STDERR_LINES_KEPT)));
    if let Some(pipe) = child.stderr.take() {
        let sink = Arc::clone(&stderr);
        std::thread::spawn(move || {
            for line in BufReader::new(pipe).lines() {
                let Ok(line) = line else { break };
                if let Ok(mut q) = sink.lock() {
                    if q.len() == STDERR_LINES_KEPT {
                        q.pop_front();
                    }
                    q.push_back(line);
                }
            }
        });
    }
    let registered = Some(crate::cleanup::register_child(child.id()));
    Ok(SumoProcess { child, port, stderr, exit_code: None, registered })
}

enum Attempt {
    Connected(Connection, SumoProcess),
    /// The port was taken or SUMO never accepted: try another port.
    Retry(String),
}

fn try_port(opts: &LaunchOptions, port: u16) -> Result<Attempt> {
    let mut process = spawn(opts, port)?;
    let addr = SocketAddr::V4(SocketAddrV4::new(Ipv4Addr::LOCALHOST, port));
    let start = Instant::now();
    loop {
        if process.has_exited() {
            let code = process.wait_exit(Duration::from_millis(100));
            let tail = process.stderr_tail();
            let port_taken = tail.iter().any(|l| l.contains("Address already in use") || l.contains("bind"));
            if port_taken {
                return Ok(Attempt::Retry(format!("port {port} taken")));
            }
            return Err(TraciError::Launch {
                binary: opts.binary.display().to_string(),
                reason: format!("SUMO exited before accepting a connection (exit code {code:?})"),
                stderr_tail: tail,
            });
        }
        match Connection::connect(addr, opts.read_timeout) {
            Ok(mut conn) => {
                conn.set_max_message_bytes(opts.max_message_bytes);
                return Ok(Attempt::Connected(conn, process));
            }
            Err(_) if start.elapsed() < opts.connect_timeout => std::thread::sleep(opts.retry_interval),
            Err(e) => {
                process.kill();
                return Err(TraciError::Launch {
                    binary: opts.binary.display().to_string(),
                    reason: format!("SUMO ran but accepted no TraCI connection on port {port} within {:?} ({e})", opts.connect_timeout),
                    stderr_tail: process.stderr_tail(),
                });
            }
        }
    }
}

/// Whether the server end of the established TCP connection between local `client_port` and
/// `server_port` (IPv4 or IPv6, on this host) is a socket of process `pid` or of one of its
/// descendants (the binary may be a wrapper that starts the real SUMO): found through
/// /proc/net/tcp{,6} (socket inode) and /proc/<pid>/fd. `None` where /proc cannot tell (not
/// Linux, or no such connection listed).
pub(crate) fn peer_owned_by(pid: u32, client_port: u16, server_port: u16) -> Option<bool> {
    let mut inodes = Vec::new();
    for table in ["/proc/net/tcp", "/proc/net/tcp6"] {
        let Ok(text) = std::fs::read_to_string(table) else { continue };
        for line in text.lines().skip(1) {
            let f: Vec<&str> = line.split_whitespace().collect();
            // sl local_address rem_address st ... uid timeout inode
            let (Some(local), Some(remote), Some(state), Some(inode)) = (f.get(1), f.get(2), f.get(3), f.get(9)) else { continue };
            let port_of = |a: &str| a.rsplit(':').next().and_then(|p| u16::from_str_radix(p, 16).ok());
            // "01": ESTABLISHED; inode 0: not yet accepted by any process.
            if port_of(local) == Some(server_port) && port_of(remote) == Some(client_port) && *state == "01" && *inode != "0" {
                inodes.push(format!("socket:[{inode}]"));
            }
        }
    }
    if inodes.is_empty() {
        return None;
    }
    let mut family = vec![pid];
    let mut i = 0;
    while i < family.len() && family.len() < 64 {
        family.extend(children_of(family[i]));
        i += 1;
    }
    let owns = |p: u32| {
        std::fs::read_dir(format!("/proc/{p}/fd"))
            .map(|fds| fds.flatten().any(|e| std::fs::read_link(e.path()).is_ok_and(|t| inodes.iter().any(|i| t.as_os_str() == i.as_str()))))
            .ok()
    };
    let seen: Vec<Option<bool>> = family.iter().map(|p| owns(*p)).collect();
    if seen.contains(&Some(true)) {
        Some(true)
    } else if seen[0].is_none() {
        None
    } else {
        Some(false)
    }
}

/// The pids whose parent is `pid` (from /proc/<pid>/task/*/children, else a /proc scan).
fn children_of(pid: u32) -> Vec<u32> {
    let mut out = Vec::new();
    if let Ok(entries) = std::fs::read_dir("/proc") {
        for e in entries.flatten() {
            let Ok(child) = e.file_name().to_string_lossy().parse::<u32>() else { continue };
            let Ok(stat) = std::fs::read_to_string(format!("/proc/{child}/stat")) else { continue };
            let Some((_, rest)) = stat.rsplit_once(") ") else { continue };
            if rest.split_whitespace().nth(1).and_then(|p| p.parse::<u32>().ok()) == Some(pid) {
                out.push(child);
            }
        }
    }
    out
}

/// Starts SUMO and connects to it (no TraCI command sent yet; [`super::client::launch`] adds
/// the handshake and the client).
pub(crate) fn start(opts: &LaunchOptions) -> Result<(Connection, SumoProcess)> {
    let _guard = LAUNCH_LOCK.lock().unwrap_or_else(|p| p.into_inner());
    let mut reasons = Vec::new();
    for _ in 0..opts.port_attempts.max(1) {
        let port = free_port().map_err(|e| TraciError::io("finding a free port", e))?;
        match try_port(opts, port)? {
            Attempt::Connected(conn, process) => return Ok((conn, process)),
            Attempt::Retry(why) => reasons.push(why),
        }
    }
    Err(TraciError::Launch {
        binary: opts.binary.display().to_string(),
        reason: format!("gave up after {} ports: {}", reasons.len(), reasons.join("; ")),
        stderr_tail: Vec::new(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::traci::launch;

    #[test]
    fn the_owner_of_a_connections_server_end_is_found_through_proc() {
        let l = TcpListener::bind("127.0.0.1:0").unwrap();
        let server_port = l.local_addr().unwrap().port();
        let client = std::net::TcpStream::connect(("127.0.0.1", server_port)).unwrap();
        let client_port = client.local_addr().unwrap().port();
        if !Path::new("/proc/net/tcp").exists() {
            return assert_eq!(peer_owned_by(std::process::id(), client_port, server_port), None);
        }
        let (accepted, _) = l.accept().unwrap();
        assert_eq!(peer_owned_by(std::process::id(), client_port, server_port), Some(true));
        let mut other = Command::new("sleep").arg("5").spawn().unwrap();
        assert_eq!(peer_owned_by(other.id(), client_port, server_port), Some(false), "a process that does not own the socket");
        let _ = other.kill();
        let _ = other.wait();
        drop(accepted);
        drop(client);
        drop(l);
        assert_eq!(peer_owned_by(std::process::id(), client_port, server_port), None, "no such connection");
    }

    /// A "SUMO" that runs but never listens (a real process: a shell script that sleeps) fails
    /// after one connect timeout, not after one per port attempt.
    #[test]
    fn a_sumo_that_never_listens_fails_after_one_timeout() {
        let d = tempfile::tempdir().unwrap();
        let fake = d.path().join("sumo");
        std::fs::write(&fake, "#!/bin/sh\nexec sleep 30\n").unwrap();
        std::fs::set_permissions(&fake, std::os::unix::fs::PermissionsExt::from_mode(0o755)).unwrap();
        let mut opts = LaunchOptions::with_binary(fake, ["-n", "x.net.xml"]);
        opts.connect_timeout = Duration::from_millis(800);
        let t0 = Instant::now();
        let err = launch(&opts).unwrap_err().to_string();
        assert!(err.contains("accepted no TraCI connection"), "{err}");
        assert!(t0.elapsed() < Duration::from_secs(3), "{:?}", t0.elapsed());
    }
}
