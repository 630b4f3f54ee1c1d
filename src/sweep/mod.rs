//! Batches of closed-loop episodes: the deterministic job list (cases x planners x episodes,
//! seeds, shards), the append-only results file, the configuration fingerprint and lock of a
//! results directory, the parallel runner that resumes, and merging shard outputs.

pub mod check;
pub mod fingerprint;
pub mod job;
pub mod lock;
pub mod merge;
pub mod offramp;
pub mod results;
pub mod runner;

pub use crate::metrics::PlannerStats;
pub use check::{check_results, CheckedRows};
pub use fingerprint::{CaseSeeds, DirectoryRecord, RunConfig};
pub use job::{episode_seed, episode_seed_of_key, plan_jobs, plan_jobs_keyed, Job, JobKey, Shard};
pub use lock::{DirLock, LockError};
pub use merge::{merge, MergeError, MergeSummary};
pub use offramp::{jobs_of, run_offramp_sweep, SweepError, SweepRequest};
pub use results::{read_results, read_rows, EpisodeRow, InvalidRow, ResultsError, ResultsFile, ResultsWriter, RowContext, SCHEMA_VERSION};
pub use runner::{run_sweep, CaseInfo, EpisodeReport, EpisodeWorker, RunSettings, SweepSummary, WorkerError};
