//! An environment's next episode, started in the background on a second session (its own
//! SUMO) while the current one runs: in a vector environment every environment waits for the
//! slowest at each step, so a reset (loading the warm state, waiting to insert the ego: 40-400
//! ms) held the others idle; with the next episode prepared, the reset is a swap.
//!
//! The prepared episode is the one a reset of the active session would start: a reset's result
//! depends on (case, seed) alone, whatever the session ran before
//! (`tests/episode_sumo.rs::one_sumo_for_many_episodes_gives_what_a_fresh_sumo_per_episode_gives`).

use std::thread::JoinHandle;

use crate::{Observed, Session};

/// What a preparation's thread returns: the session and the episode's first observation.
type Prepared = (Box<Session>, Result<Observed, String>);

/// An environment's second session.
pub(crate) enum Standby {
    /// Nothing prepared.
    Idle(Box<Session>),
    /// Preparing (case, seed) on its own thread.
    Preparing { case: String, seed: u64, pid: Option<u32>, handle: JoinHandle<Prepared> },
    /// (case, seed) prepared.
    Ready { case: String, seed: u64, session: Box<Session>, result: Result<Observed, String> },
}

impl Standby {
    /// Starts `case` with `seed` in the background: on `self`'s session once whatever it is
    /// preparing has finished (the caller does not wait for that; that episode is dropped).
    pub(crate) fn prepare(self, case: String, seed: u64) -> Self {
        let pid = self.sumo_pid();
        let case_for_thread = case.clone();
        let handle = std::thread::spawn(move || {
            let (mut session, _) = self.wait();
            let r = session.reset(&case_for_thread, seed);
            (session, r)
        });
        Standby::Preparing { case, seed, pid, handle }
    }

    /// Whether this standby prepares (or has prepared) exactly (case, seed).
    pub(crate) fn prepares(&self, case: &str, seed: u64) -> bool {
        match self {
            Standby::Preparing { case: c, seed: s, .. } | Standby::Ready { case: c, seed: s, .. } => c == case && *s == seed,
            Standby::Idle(_) => false,
        }
    }

    /// Its SUMO's process id (while it prepares, the one it had when it started: a reset that
    /// replaces a dead SUMO shows the new one only afterwards); None before its first SUMO.
    pub(crate) fn sumo_pid(&self) -> Option<u32> {
        match self {
            Standby::Idle(s) | Standby::Ready { session: s, .. } => s.runner.sumo_pid(),
            Standby::Preparing { pid, .. } => *pid,
        }
    }

    /// The same standby with its preparation finished (waits for its thread).
    pub(crate) fn finished(self) -> Self {
        match self {
            Standby::Preparing { case, seed, handle, .. } => {
                let (session, result) = join(handle, &case, seed);
                Standby::Ready { case, seed, session, result }
            }
            other => other,
        }
    }

    /// The session, once its preparation (if any) has finished, with the prepared episode's
    /// first observation (None for an idle one).
    pub(crate) fn wait(self) -> (Box<Session>, Option<Result<Observed, String>>) {
        match self.finished() {
            Standby::Idle(s) => (s, None),
            Standby::Ready { session, result, .. } => (session, Some(result)),
            Standby::Preparing { .. } => unreachable!("finished"),
        }
    }
}

fn join(handle: JoinHandle<Prepared>, case: &str, seed: u64) -> Prepared {
    handle.join().unwrap_or_else(|_| panic!("an environment's standby thread panicked preparing case {case} seed {seed}"))
}
