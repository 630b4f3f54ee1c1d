//! Runs the jobs of a sweep on `workers` threads (rayon), one episode worker (one SUMO) per
//! thread, appending a row per finished episode. Already finished episodes (an ok row of the
//! same configuration and seed) are skipped, so rerunning the same command resumes. A failing
//! episode is retried once on a fresh worker, then recorded as an error; an episode whose
//! planner fell back on at least `planner_failure_share` of its steps is an error row of kind
//! "planner". When the first `stop_after_same_cause` episodes of a planner all end in an error
//! with the same cause (a broken model, a SUMO that does not start), the sweep stops early
//! instead of running every remaining episode into the same error.

use std::collections::HashSet;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};

use super::check::check_results;
use super::fingerprint::DirectoryRecord;
use super::job::{Job, JobKey};
use super::results::{EpisodeRow, InvalidRow, ResultsError, ResultsWriter, RowContext};
use crate::metrics::EpisodeMetrics;
use crate::metrics::PlannerStats;

/// What a finished episode hands back.
#[derive(Debug, Clone)]
pub struct EpisodeReport {
    pub metrics: EpisodeMetrics,
    pub planner: PlannerStats,
    /// For a collision: its forensics.
    pub collision: Option<crate::metrics::CollisionForensics>,
}

/// Why an episode could not be run or a worker not be started, with its causes (the row and
/// the early stop get [`crate::tools::error_chain`] of it).
pub type WorkerError = Box<dyn std::error::Error + Send + Sync + 'static>;

/// Runs episodes one after another on one thread (typically owning one SUMO process).
pub trait EpisodeWorker {
    /// Runs one episode. `Err` means the episode could not be run (SUMO died, bad input); an
    /// episode that ends in failure or collision is `Ok`.
    fn run(&mut self, job: &Job) -> Result<EpisodeReport, WorkerError>;
}

/// Case facts that go into each row.
pub trait CaseInfo: Sync {
    /// (v/c, style mix name) of a case id.
    fn describe(&self, case: &str) -> (f64, String);

    /// The aggressive share of a case generated from a grid (`None` for a named case).
    fn aggressive_share(&self, _case: &str) -> Option<f64> {
        None
    }
}

/// How episodes are judged and when the sweep gives up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunSettings {
    /// An episode whose planner fell back on at least this share of its planning steps is an
    /// error row (1.0: only when it fell back on every step).
    pub planner_failure_share: f64,
    /// Stop when a planner's first this many episodes all fail with the same cause (0: never).
    pub stop_after_same_cause: usize,
}

impl Default for RunSettings {
    fn default() -> Self {
        Self { planner_failure_share: 1.0, stop_after_same_cause: 3 }
    }
}

/// Counts of one sweep run.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct SweepSummary {
    /// Jobs in this shard.
    pub planned: usize,
    /// Skipped because already finished.
    pub skipped: usize,
    pub ok: usize,
    /// Error rows written (episodes that could not be run, and planner failures).
    pub errors: usize,
    /// Why the sweep stopped before running every job, if it did.
    pub stopped_early: Option<String>,
}

impl SweepSummary {
    /// Whether every planned episode has an ok row now.
    pub(crate) fn complete(&self) -> bool {
        self.errors == 0 && self.stopped_early.is_none()
    }
}

/// Keys with a valid "ok" row in `path` of the job's configuration and seed (missing file:
/// none). Rows that are not valid ([`super::check`], against the `sweep.json` beside `path`)
/// are not finished: they are named on stderr and their episodes run again.
pub(crate) fn finished_keys(path: &Path, jobs: &[Job]) -> Result<HashSet<JobKey>, ResultsError> {
    if !path.exists() {
        return Ok(HashSet::new());
    }
    let record = match DirectoryRecord::load(path.parent().unwrap_or(Path::new("."))) {
        Ok(r) => r,
        Err(e) => return Err(ResultsError::Record { message: e.to_string() }),
    };
    let checked = check_results(path, &record)?;
    let want: std::collections::HashMap<JobKey, (&str, u64)> = jobs.iter().map(|j| (j.key(), (j.config.as_str(), j.seed))).collect();
    let done: HashSet<JobKey> = checked
        .rows
        .into_iter()
        .filter(|r| r.is_ok() && want.get(&r.key()).is_some_and(|(config, seed)| r.config.as_deref() == Some(*config) && r.seed == *seed))
        .map(|r| r.key())
        .collect();
    let rerun: Vec<&InvalidRow> = checked.left_out.iter().filter(|r| want.contains_key(&r.key) && !done.contains(&r.key)).collect();
    if !rerun.is_empty() {
        eprintln!("sweep: {} row(s) of {} are not valid; their episodes run again:", rerun.len(), path.display());
        for r in rerun {
            eprintln!("  line {} ({} {} #{}): {}", r.line, r.key.case, r.key.planner, r.key.episode, r.reason);
        }
    }
    Ok(done)
}

/// An error message with its numbers blanked, so "port 41234" and "port 41877" are one cause.
fn cause_class(message: &str) -> String {
    let mut out = String::with_capacity(message.len());
    let mut in_digits = false;
    for ch in message.chars() {
        if ch.is_ascii_digit() {
            if !in_digits {
                out.push('#');
            }
            in_digits = true;
        } else {
            in_digits = false;
            out.push(ch);
        }
    }
    out
}

/// The first episodes' causes per planner, to stop early on a repeated one.
#[derive(Debug, Default)]
struct EarlyStop {
    first: std::collections::HashMap<String, Vec<Option<String>>>,
}

impl EarlyStop {
    /// Records one finished episode (`cause` for an error row); a stop message once the
    /// planner's first `k` episodes all failed the same way.
    fn record(&mut self, planner: &str, cause: Option<&str>, k: usize) -> Option<String> {
        if k == 0 {
            return None;
        }
        let seen = self.first.entry(planner.to_string()).or_default();
        if seen.len() >= k {
            return None;
        }
        seen.push(cause.map(cause_class));
        if seen.len() < k {
            return None;
        }
        let first = seen[0].as_ref()?;
        if seen.iter().all(|c| c.as_ref() == Some(first)) {
            Some(format!("the first {k} episodes of planner {planner} failed with the same cause: {}", cause.unwrap_or_default()))
        } else {
            None
        }
    }
}

/// Runs `jobs` with `workers` threads, appending to `results` (`episodes.jsonl`).
/// `make_worker` builds one worker per thread (and again after a failed episode).
pub fn run_sweep<W, F>(
    jobs: &[Job],
    results: &Path,
    workers: usize,
    cases: &dyn CaseInfo,
    make_worker: F,
    show_progress: bool,
    settings: RunSettings,
) -> Result<SweepSummary, ResultsError>
where
    W: EpisodeWorker,
    F: Fn() -> Result<W, WorkerError> + Sync,
{
    let done = finished_keys(results, jobs)?;
    let todo: Vec<&Job> = jobs.iter().filter(|j| !done.contains(&j.key())).collect();
    let mut summary = SweepSummary { planned: jobs.len(), skipped: jobs.len() - todo.len(), ..Default::default() };
    let writer = Mutex::new(ResultsWriter::open(results)?);
    // A bar on a terminal; plain lines every 5 % in logs (CI, cluster jobs).
    let on_terminal = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let plain_progress = show_progress && !on_terminal;
    let started = Instant::now();
    let bar = if show_progress && on_terminal { ProgressBar::new(todo.len() as u64) } else { ProgressBar::hidden() };
    bar.set_length(todo.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} episodes, eta {eta} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let next = AtomicUsize::new(0);
    let ok = AtomicUsize::new(0);
    let errors = AtomicUsize::new(0);
    let write_error: Mutex<Option<ResultsError>> = Mutex::new(None);
    let early = Mutex::new(EarlyStop::default());
    let stop: Mutex<Option<String>> = Mutex::new(None);
    let workers = workers.max(1).min(todo.len().max(1));
    let pool = rayon::ThreadPoolBuilder::new().num_threads(workers).build().expect("thread pool");
    pool.scope(|s| {
        for _ in 0..workers {
            s.spawn(|_| {
                let mut worker: Option<W> = None;
                loop {
                    if write_error.lock().map(|e| e.is_some()).unwrap_or(true) || stop.lock().map(|s| s.is_some()).unwrap_or(true) {
                        return;
                    }
                    let i = next.fetch_add(1, Ordering::SeqCst);
                    let Some(job) = todo.get(i) else { return };
                    let t0 = Instant::now();
                    let mut attempts = 0;
                    let mut last_err = String::new();
                    let mut report = None;
                    while attempts < 2 && report.is_none() {
                        attempts += 1;
                        if worker.is_none() {
                            match make_worker() {
                                Ok(w) => worker = Some(w),
                                Err(e) => {
                                    last_err = format!("starting a worker: {}", crate::tools::error_chain(e.as_ref()));
                                    continue;
                                }
                            }
                        }
                        match worker.as_mut().expect("worker present").run(job) {
                            Ok(r) => report = Some(r),
                            Err(e) => {
                                last_err = crate::tools::error_chain(e.as_ref());
                                worker = None; // a fresh SUMO for the retry
                            }
                        }
                    }
                    if report.is_none() {
                        crate::cleanup::park_if_interrupted(); // its failure may be the interrupt's SUMO kills
                    }
                    let (vc, style) = cases.describe(&job.case);
                    let ctx = RowContext {
                        case: job.case.clone(),
                        vc,
                        style,
                        aggressive_share: cases.aggressive_share(&job.case),
                        planner: job.planner.clone(),
                        episode: job.episode,
                        seed: job.seed,
                        config: job.config.clone(),
                        attempts,
                        wall_s: t0.elapsed().as_secs_f64(),
                    };
                    let row = match &report {
                        Some(r) if r.planner.plans > 0 && r.planner.fallback_share() >= settings.planner_failure_share => {
                            errors.fetch_add(1, Ordering::SeqCst);
                            let cause = format!(
                                "the planner fell back on {} of {} planning steps ({:.0} %, the limit is {:.0} %); first {}",
                                r.planner.fallbacks,
                                r.planner.plans,
                                100.0 * r.planner.fallback_share(),
                                100.0 * settings.planner_failure_share,
                                r.planner.first_fallback.as_deref().unwrap_or("fallback: no reason given")
                            );
                            bar.suspend(|| eprintln!("episode {} {} #{} (seed {}): {cause}", job.case, job.planner, job.episode, job.seed));
                            EpisodeRow::planner_failed(&ctx, &r.metrics, &r.planner, &cause).with_collision(r.collision.as_ref())
                        }
                        Some(r) => {
                            ok.fetch_add(1, Ordering::SeqCst);
                            EpisodeRow::ok(&ctx, &r.metrics, &r.planner).with_collision(r.collision.as_ref())
                        }
                        None => {
                            errors.fetch_add(1, Ordering::SeqCst);
                            bar.suspend(|| {
                                eprintln!("episode {} {} #{} (seed {}) failed twice: {last_err}", job.case, job.planner, job.episode, job.seed)
                            });
                            EpisodeRow::error(&ctx, &last_err)
                        }
                    };
                    let cause = if row.is_ok() { None } else { row.error.as_deref() };
                    if let Some(why) = early.lock().expect("early-stop lock").record(&job.planner, cause, settings.stop_after_same_cause) {
                        let mut s = stop.lock().expect("stop lock");
                        if s.is_none() {
                            *s = Some(why);
                        }
                    }
                    // Not after an interrupt: its SUMO kills may be what failed this episode.
                    let appended = crate::cleanup::unless_interrupted(|| writer.lock().expect("writer lock").append(&row));
                    if let Err(e) = appended {
                        *write_error.lock().expect("error lock") = Some(e);
                        return;
                    }
                    bar.inc(1);
                    if plain_progress {
                        let done = bar.position() as usize;
                        let step = (todo.len() / 20).max(1);
                        if done.is_multiple_of(step) || done == todo.len() {
                            eprintln!("sweep: {done}/{} episodes ({:.0} s)", todo.len(), started.elapsed().as_secs_f64());
                        }
                    }
                }
            });
        }
    });
    bar.finish_and_clear();
    if let Some(e) = write_error.into_inner().expect("error lock") {
        return Err(e);
    }
    summary.ok = ok.into_inner();
    summary.errors = errors.into_inner();
    summary.stopped_early = stop.into_inner().expect("stop lock");
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_same_cause_on_the_first_k_episodes_stops_and_numbers_do_not_make_causes_differ() {
        let mut e = EarlyStop::default();
        assert_eq!(e.record("pas", Some("no connection on port 41234"), 3), None);
        assert_eq!(e.record("mpcformer", None, 3), None);
        assert_eq!(e.record("pas", Some("no connection on port 41877"), 3), None);
        let stop = e.record("pas", Some("no connection on port 40001"), 3).unwrap();
        assert!(stop.contains("first 3 episodes of planner pas"), "{stop}");
        let mut e = EarlyStop::default();
        e.record("pas", Some("a"), 2);
        assert_eq!(e.record("pas", None, 2), None, "an ok episode among the first k: no stop");
        let mut e = EarlyStop::default();
        e.record("pas", Some("a"), 2);
        assert_eq!(e.record("pas", Some("b"), 2), None, "different causes: no stop");
        assert_eq!(EarlyStop::default().record("pas", Some("a"), 0), None);
    }
}
