//! SIGINT, SIGTERM and SIGHUP end the binary cleanly: registered temporary folders removed and
//! SUMO children killed ([`crate::cleanup`]), one line on stderr saying what is kept, exit status
//! 128 + the signal number (130, 143, 129), as shells report a death by signal.
//!
//! The signals are blocked in every thread (installed before any thread starts, so all inherit
//! the mask) and taken by one thread with `sigwait`: the cleanup runs as ordinary code, not in a
//! signal handler. Children get the default mask back (the standard library resets it on spawn).

/// Blocks the signals and starts the thread that waits for them. Call first in `main`.
pub fn install() {
    // SAFETY: plain libc calls on a sigset_t owned here; `pthread_sigmask` before any other
    // thread exists.
    let set = unsafe {
        let mut set: libc::sigset_t = std::mem::zeroed();
        libc::sigemptyset(&mut set);
        for sig in [libc::SIGINT, libc::SIGTERM, libc::SIGHUP] {
            libc::sigaddset(&mut set, sig);
        }
        if libc::pthread_sigmask(libc::SIG_BLOCK, &set, std::ptr::null_mut()) != 0 {
            return; // default behaviour stays: the process dies at once
        }
        set
    };
    let spawned = std::thread::Builder::new().name("signals".into()).spawn(move || loop {
        let mut sig: libc::c_int = 0;
        // SAFETY: `set` is a valid, initialised sigset_t.
        if unsafe { libc::sigwait(&set, &mut sig) } != 0 {
            continue;
        }
        let cleaned = crate::cleanup::on_interrupt();
        crate::cleanup::settle();
        eprintln!(
            "mpcformer: interrupted by {}; killed {} SUMO process(es), removed {} temporary folder(s); results already written are kept (a sweep resumes when run again)",
            name(sig),
            cleaned.children_killed,
            cleaned.dirs_removed
        );
        std::process::exit(128 + sig);
    });
    if spawned.is_err() {
        // No thread to take them: unblock, so the signals keep their default effect.
        // SAFETY: as above.
        unsafe { libc::pthread_sigmask(libc::SIG_UNBLOCK, &set, std::ptr::null_mut()) };
    }
}

fn name(sig: libc::c_int) -> &'static str {
    match sig {
        libc::SIGINT => "SIGINT",
        libc::SIGTERM => "SIGTERM",
        libc::SIGHUP => "SIGHUP",
        _ => "a signal",
    }
}
