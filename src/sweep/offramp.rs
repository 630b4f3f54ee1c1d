//! The off-ramp sweep: the scenario's cases x planners x episodes, each worker thread owning
//! one SUMO (reloaded per episode) and one instance of each planner.
//!
//! The output directory belongs to one configuration: it is locked while the sweep runs,
//! `sweep.json` records the configuration of its rows, and a rerun whose configuration
//! differs from what is there is refused with the differences named (or, with `restart`,
//! the old results are moved aside first). Worker files (SUMO route files) live in
//! `OUT/.work/`, removed when the worker ends and, for a killed run, at the next start.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use super::check::check_results;
use super::fingerprint::{file_hash, CaseSeeds, DirectoryRecord, RecordError, RunConfig, SHARED_PARTS};
use super::job::{plan_jobs_keyed, Job, Shard};
use super::lock::{DirLock, LockError};
use super::results::ResultsError;
use super::runner::{run_sweep, CaseInfo, EpisodeReport, EpisodeWorker, RunSettings, SweepSummary, WorkerError};
use crate::episode::{EpisodeRunner, OffRampScenario, WarmStates};
use crate::planner::registry::{build, check_names};
use crate::planner::{Planner, PlannerError, PlannerOptions};

/// What to run.
#[derive(Debug, Clone)]
pub struct SweepRequest {
    pub planners: Vec<String>,
    /// Episodes per case (default: the scenario's).
    pub episodes: Option<u32>,
    /// Cases to run (default: the scenario's).
    pub cases: Option<Vec<String>>,
    pub workers: usize,
    pub shard: Shard,
    pub show_progress: bool,
    pub planner_options: PlannerOptions,
    /// Planner health and early stop.
    pub settings: RunSettings,
    /// Move results of another configuration aside (`episodes.jsonl.replaced-<unix s>`)
    /// instead of refusing.
    pub restart: bool,
    /// Start episodes from the warm states kept here (`None`: run the warm-up every episode).
    pub warm_states: Option<WarmStates>,
}

/// A sweep that could not start or could not record.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    #[error(transparent)]
    Planner(#[from] PlannerError),
    #[error(transparent)]
    Results(#[from] ResultsError),
    #[error(transparent)]
    Record(#[from] RecordError),
    #[error(transparent)]
    Lock(#[from] LockError),
    #[error("{what} would be {count} episodes; at most {max} are run by one sweep (split it with --shard i/n or fewer --episodes)")]
    TooMany { what: String, count: u128, max: u64 },
    #[error("unknown case `{case}` (the scenario {file} has: {known})")]
    UnknownCase { case: String, file: String, known: String },
    #[error("creating {dir}: {source}")]
    Dir { dir: String, source: std::io::Error },
    #[error("reading {file} for the configuration fingerprint: {source}")]
    Fingerprint { file: PathBuf, source: std::io::Error },
    #[error(
        "{dir} holds results of another configuration:\n  {}\nChoose a new --out, or pass --restart to move the old results aside (to episodes.jsonl.replaced-<time>) and start over",
        differences.join("\n  ")
    )]
    OtherConfiguration { dir: PathBuf, differences: Vec<String> },
}

impl CaseInfo for OffRampScenario {
    fn describe(&self, case: &str) -> (f64, String) {
        OffRampScenario::describe(self, case)
    }

    fn aggressive_share(&self, case: &str) -> Option<f64> {
        self.grid_cell(case).map(|c| c.aggressive_share)
    }
}

struct OffRampWorker<'s> {
    runner: EpisodeRunner<'s>,
    planners: HashMap<String, Box<dyn Planner>>,
    _dir: crate::cleanup::TempDir,
}

/// Why an off-ramp worker could not start or run an episode.
#[derive(Debug, thiserror::Error)]
enum OffRampWorkerError {
    #[error("creating the worker directory in {}", dir.display())]
    Dir { dir: PathBuf, source: std::io::Error },
    #[error(transparent)]
    Planner(#[from] PlannerError),
    #[error("planner {0} was not built for this worker")]
    NotBuilt(String),
    #[error(transparent)]
    Episode(#[from] crate::episode::run::EpisodeError),
}

impl EpisodeWorker for OffRampWorker<'_> {
    fn run(&mut self, job: &Job) -> Result<EpisodeReport, WorkerError> {
        let planner = self.planners.get_mut(&job.planner).ok_or_else(|| OffRampWorkerError::NotBuilt(job.planner.clone()))?;
        let r = self.runner.run(&job.case, job.seed, planner.as_mut()).map_err(OffRampWorkerError::from)?;
        Ok(EpisodeReport { metrics: r.metrics, planner: r.planner, collision: r.collision })
    }
}

/// The most episodes one sweep (one shard) plans: its job list is allocated up front.
pub const MAX_JOBS: u64 = 10_000_000;

/// The cases of a request with their seed keys ([`super::job::episode_seed_of_key`]): named
/// cases by their position in the list, grid cells by their values.
fn seed_keys(scenario: &OffRampScenario, req: &SweepRequest) -> Result<Vec<(String, u64)>, SweepError> {
    let cases = req.cases.clone().unwrap_or_else(|| scenario.cases.clone());
    for c in &cases {
        if !scenario.cases.contains(c) {
            return Err(SweepError::UnknownCase { case: c.clone(), file: scenario.file.display().to_string(), known: scenario.cases.join(", ") });
        }
    }
    Ok(cases.iter().enumerate().map(|(i, c)| (c.clone(), scenario.grid_cell(c).map_or(i as u64, |cell| cell.seed_key()))).collect())
}

/// The jobs of a request (validated: planners and cases exist, at most [`MAX_JOBS`] of them
/// before any is allocated), without configurations.
pub fn jobs_of(scenario: &OffRampScenario, req: &SweepRequest) -> Result<Vec<Job>, SweepError> {
    check_names(&req.planners)?;
    let keyed = seed_keys(scenario, req)?;
    let episodes = req.episodes.unwrap_or(scenario.spec.episodes_per_case);
    let count = keyed.len() as u128 * req.planners.len() as u128 * episodes as u128 / req.shard.count.max(1) as u128;
    if count > MAX_JOBS as u128 {
        let what = format!("{} case(s) x {} planner(s) x {episodes} episodes", keyed.len(), req.planners.len());
        let what = if req.shard.count > 1 { format!("{what} in shard {}/{}", req.shard.index, req.shard.count) } else { what };
        return Err(SweepError::TooMany { what, count, max: MAX_JOBS });
    }
    Ok(plan_jobs_keyed(&keyed, &req.planners, episodes, scenario.spec.base_seed, req.shard))
}

fn hash_of(file: &Path) -> Result<String, SweepError> {
    file_hash(file).map_err(|source| SweepError::Fingerprint { file: file.into(), source })
}

/// The configuration of (case, planner) under `scenario`, with the planner's own configuration
/// `planner_config` ([`Planner::config`]: its settings and its model's content hash; see
/// [`super::fingerprint`]).
/// `warm_states`: whether episodes start from warm states (their traffic can differ from the
/// uninterrupted warm-up in the 5th-6th digit, see `episode::warm`, so it is part of the result).
pub(crate) fn run_config(
    scenario: &OffRampScenario,
    case: &str,
    planner: &str,
    planner_config: &serde_json::Value,
    warm_states: bool,
) -> Result<RunConfig, SweepError> {
    let world = &scenario.world;
    let mut parts = BTreeMap::new();
    parts.insert("scenario".to_string(), hash_of(&scenario.file)?);
    let mut world_hashes = vec![hash_of(&world.file)?];
    if world.calibrated_applied {
        world_hashes.push(hash_of(&world.calibrated_file)?);
    }
    world_hashes.push(hash_of(&world.corridor.spec_file)?);
    world_hashes.push(hash_of(world.net_file())?);
    if let Some(b) = &world.spec.boundary {
        world_hashes.push(hash_of(&world.file.parent().unwrap_or(Path::new(".")).join(&b.speed_file))?);
    }
    parts.insert("world".to_string(), world_hashes.join("+"));
    let spec = world.case(case).map_err(|e| SweepError::UnknownCase { case: case.into(), file: e.to_string(), known: scenario.cases.join(", ") })?;
    let styles: BTreeMap<&String, _> = spec.mix.keys().filter_map(|s| world.spec.styles.get(s).map(|st| (s, st))).collect();
    let case_json = serde_json::json!({"vc": spec.vc, "mix": spec.mix, "styles": styles, "episode": scenario.spec.episode});
    parts.insert("case".to_string(), case_json.to_string());
    parts.insert("planner".to_string(), serde_json::json!({ "name": planner, "config": planner_config }).to_string());
    parts.insert("version".to_string(), env!("CARGO_PKG_VERSION").to_string());
    if warm_states {
        // Only when on: directories written before this part existed stay resumable cold.
        parts.insert("warm_states".to_string(), crate::episode::warm::fingerprint_part());
    }
    Ok(RunConfig { case: case.into(), planner: planner.into(), parts })
}

/// Why the rows already in `results` may not be resumed under `configs`: rows without a
/// fingerprint (schema 1), rows of another shared configuration (scenario, world, version),
/// and rows of a job of this run computed under another configuration or seed.
/// Rows that are not valid ([`super::check`]) are no conflict: they are rerun. A changed base
/// seed is named as such (the record keeps it since seed rules were recorded).
fn conflicts(
    results: &Path,
    record: &DirectoryRecord,
    jobs: &[Job],
    configs: &HashMap<String, RunConfig>,
    base_seed: u64,
) -> Result<Vec<String>, SweepError> {
    if !results.exists() {
        return Ok(Vec::new());
    }
    let rows = check_results(results, record)?.rows;
    let any_current = configs.values().next();
    let mut out: Vec<String> = Vec::new();
    let mut push = |s: String| {
        if !out.contains(&s) && out.len() < 12 {
            out.push(s);
        }
    };
    let old_bases: std::collections::BTreeSet<u64> = record.seeds.values().map(|s| s.base_seed).collect();
    for old in old_bases.into_iter().filter(|b| *b != base_seed) {
        push(format!("base_seed (scenario file): {old} -> {base_seed} (every episode's seed derives from it)"));
    }
    let by_key: HashMap<_, &Job> = jobs.iter().map(|j| (j.key(), j)).collect();
    for row in &rows {
        let Some(fp) = &row.config else {
            push(format!("{} {} #{}: a schema-1 row without a configuration fingerprint", row.case, row.planner, row.episode));
            continue;
        };
        let old = record.configs.get(fp);
        if let (Some(old), Some(cur)) = (old, any_current) {
            for part in SHARED_PARTS {
                if old.parts.get(part) != cur.parts.get(part) {
                    let shared = RunConfig {
                        case: String::new(),
                        planner: String::new(),
                        parts: [(part.to_string(), old.parts.get(part).cloned().unwrap_or_default())].into(),
                    };
                    let now = RunConfig {
                        case: String::new(),
                        planner: String::new(),
                        parts: [(part.to_string(), cur.parts.get(part).cloned().unwrap_or_default())].into(),
                    };
                    for d in shared.differences(&now) {
                        push(d);
                    }
                }
            }
        }
        if let Some(job) = by_key.get(&row.key()) {
            if fp != &job.config {
                match (old, configs.get(&job.config)) {
                    (Some(old), Some(cur)) => {
                        for d in old.differences(cur) {
                            push(format!("{} {}: {d}", row.case, row.planner));
                        }
                    }
                    _ => push(format!("{} {} #{}: configuration {fp} (not in sweep.json), now {}", row.case, row.planner, row.episode, job.config)),
                }
            }
            if row.seed != job.seed {
                push(format!("{} {} #{}: seed {} -> {}", row.case, row.planner, row.episode, row.seed, job.seed));
            }
        }
    }
    Ok(out)
}

/// Removes worker folders left by killed runs (the caller holds the directory's lock, so
/// no live sweep owns them).
fn clear_stale_work(work: &Path) {
    if let Ok(entries) = std::fs::read_dir(work) {
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() && e.file_name().to_string_lossy().starts_with("worker-") {
                let _ = std::fs::remove_dir_all(&p);
            }
        }
    }
}

/// Runs the sweep into `out_dir/episodes.jsonl` (resuming what is there).
pub fn run_offramp_sweep(scenario: &OffRampScenario, req: &SweepRequest, out_dir: &Path) -> Result<SweepSummary, SweepError> {
    let mut jobs = jobs_of(scenario, req)?;
    let ctx = scenario.planner_context();
    // Build each planner once up front so a bad model file fails before any episode; its
    // configuration goes into the fingerprint.
    let mut planner_configs: HashMap<&str, serde_json::Value> = HashMap::new();
    for p in &req.planners {
        planner_configs.insert(p, build(p, &ctx, &req.planner_options)?.config());
    }
    std::fs::create_dir_all(out_dir).map_err(|source| SweepError::Dir { dir: out_dir.display().to_string(), source })?;
    let _lock = DirLock::acquire(out_dir)?;
    let mut configs: HashMap<String, RunConfig> = HashMap::new();
    let mut fp_of: HashMap<(String, String), String> = HashMap::new();
    for job in &mut jobs {
        let k = (job.case.clone(), job.planner.clone());
        if !fp_of.contains_key(&k) {
            let c = run_config(scenario, &job.case, &job.planner, &planner_configs[job.planner.as_str()], req.warm_states.is_some())?;
            let fp = c.fingerprint();
            configs.insert(fp.clone(), c);
            fp_of.insert(k.clone(), fp);
        }
        job.config = fp_of[&k].clone();
    }
    let results = out_dir.join("episodes.jsonl");
    let mut record = DirectoryRecord::load(out_dir)?;
    let differences = conflicts(&results, &record, &jobs, &configs, scenario.spec.base_seed)?;
    if !differences.is_empty() {
        if !req.restart {
            return Err(SweepError::OtherConfiguration { dir: out_dir.into(), differences });
        }
        let stamp = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
        let aside = out_dir.join(format!("episodes.jsonl.replaced-{stamp}"));
        std::fs::rename(&results, &aside).map_err(|source| SweepError::Dir { dir: aside.display().to_string(), source })?;
        let _ = std::fs::rename(DirectoryRecord::file(out_dir), out_dir.join(format!("sweep.json.replaced-{stamp}")));
        eprintln!("sweep: results of another configuration moved aside to {}", aside.display());
        record = DirectoryRecord::default();
    }
    record.add(configs.into_values());
    for (case, key) in seed_keys(scenario, req)? {
        record.seeds.insert(case, CaseSeeds { base_seed: scenario.spec.base_seed, key });
    }
    record.save(out_dir)?;
    let work = out_dir.join(".work");
    clear_stale_work(&work);
    std::fs::create_dir_all(&work).map_err(|source| SweepError::Dir { dir: work.display().to_string(), source })?;
    let make = || -> Result<OffRampWorker<'_>, WorkerError> {
        let dir = crate::cleanup::tempdir_in(&work, "worker-").map_err(|source| OffRampWorkerError::Dir { dir: work.clone(), source })?;
        let mut runner = EpisodeRunner::new(scenario, dir.path());
        runner.warm_states = req.warm_states.clone();
        let mut planners = HashMap::new();
        for p in &req.planners {
            planners.insert(p.clone(), build(p, &ctx, &req.planner_options).map_err(OffRampWorkerError::from)?);
        }
        Ok(OffRampWorker { runner, planners, _dir: dir })
    };
    let summary = run_sweep(&jobs, &results, req.workers, scenario, make, req.show_progress, req.settings)?;
    let _ = std::fs::remove_dir(&work);
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::episode::spec::offramp_scenario_file;

    /// Each planner contributes its own configuration: an MPC setting changes the MPC planners'
    /// fingerprints, not PAS's or NS's; a model is its contents, not its path.
    #[test]
    fn a_planner_fingerprint_follows_its_own_settings_and_its_models_contents() {
        let sc = OffRampScenario::load(&offramp_scenario_file()).unwrap();
        let ctx = sc.planner_context();
        let fp = |planner: &str, opts: &PlannerOptions| {
            let config = build(planner, &ctx, opts).unwrap().config();
            run_config(&sc, "case1", planner, &config, true).unwrap().fingerprint()
        };
        let base = PlannerOptions::default();
        let other_mpc = PlannerOptions { mpc: crate::mpc::MpcSettings { deadline_ms: 7.0, ..Default::default() }, ..Default::default() };
        for p in ["pas", "ns"] {
            assert_eq!(fp(p, &base), fp(p, &other_mpc), "{p}");
        }
        assert_ne!(fp(crate::planner::MPCFORMER_PHYSICS, &base), fp(crate::planner::MPCFORMER_PHYSICS, &other_mpc));
        assert_ne!(fp(crate::planner::MPCFORMER, &base), fp(crate::planner::MPCFORMER, &other_mpc));
        // The same model and policy files copied elsewhere: the same configuration.
        let d = tempfile::tempdir().unwrap();
        let (model, policy) = (d.path().join("copy.onnx"), d.path().join("policy copy.onnx"));
        std::fs::copy(&base.model_file, &model).unwrap();
        std::fs::copy(&base.ns_policy_file, &policy).unwrap();
        let copied = PlannerOptions { model_file: model, ns_policy_file: policy, ..Default::default() };
        assert_eq!(fp(crate::planner::MPCFORMER, &base), fp(crate::planner::MPCFORMER, &copied));
        assert_eq!(fp("ns", &base), fp("ns", &copied));
        // Another model file: another configuration.
        let tiny = PlannerOptions { model_file: crate::tools::project_file("models/test/tiny.onnx"), ..Default::default() };
        assert_ne!(fp(crate::planner::MPCFORMER, &base), fp(crate::planner::MPCFORMER, &tiny));
    }

    /// Issue 29: grid cells are fingerprinted like any case (their v/c and mix in the case
    /// part), seeded by their values, and shards split the grid's jobs.
    #[test]
    fn grid_cells_have_their_own_fingerprints_seeds_and_shards() {
        let sc = OffRampScenario::load(&offramp_scenario_file()).unwrap();
        let grid = crate::traffic::Grid::parse("0.4,0.6", "0.5,1").unwrap();
        let g = sc.with_grid(&grid).unwrap();
        let pas = build("pas", &g.planner_context(), &PlannerOptions::default()).unwrap().config();
        let config = |case: &str| run_config(&g, case, "pas", &pas, true).unwrap();
        let (a, b) = (config("vc0.40_agg0.50"), config("vc0.60_agg0.50"));
        assert_ne!(a.fingerprint(), b.fingerprint());
        assert!(a.differences(&b).iter().any(|d| d.contains("resolved case parameters") && d.contains("\"vc\":0.4")), "{:?}", a.differences(&b));
        assert!(a.parts["case"].contains("\"mix\":{\"aggressive\":0.5,\"normal\":0.5}"), "{}", a.parts["case"]);
        // Table 8's case1 is the cell (0.4, 1): the same case part, its own name.
        let (cell, case1) = (config("vc0.40_agg1.00"), config("case1"));
        assert_eq!(cell.parts, case1.parts);
        assert_ne!(cell.fingerprint(), case1.fingerprint());
        let req = |shard| SweepRequest {
            planners: vec!["pas".into()],
            episodes: Some(3),
            cases: None,
            workers: 1,
            shard,
            show_progress: false,
            planner_options: PlannerOptions::default(),
            settings: RunSettings::default(),
            restart: false,
            warm_states: None,
        };
        let all = jobs_of(&g, &req(Shard::ALL)).unwrap();
        assert_eq!(all.len(), 4 * 3);
        let cell_seeds: Vec<u64> = all.iter().filter(|j| j.case == "vc0.60_agg1.00").map(|j| j.seed).collect();
        let alone = sc_with("0.6", "1");
        let alone_seeds: Vec<u64> = jobs_of(&alone, &req(Shard::ALL)).unwrap().iter().map(|j| j.seed).collect();
        assert_eq!(cell_seeds, alone_seeds, "a cell's seeds do not depend on the rest of the grid");
        let mut union: Vec<Job> = (0..3).flat_map(|i| jobs_of(&g, &req(Shard { index: i, count: 3 })).unwrap()).collect();
        assert_eq!(union.len(), all.len());
        union.sort_by_key(|j| j.key());
        let mut sorted = all.clone();
        sorted.sort_by_key(|j| j.key());
        assert_eq!(union, sorted);
    }

    fn sc_with(vc: &str, share: &str) -> OffRampScenario {
        let sc = OffRampScenario::load(&offramp_scenario_file()).unwrap();
        sc.with_grid(&crate::traffic::Grid::parse(vc, share).unwrap()).unwrap()
    }

    /// Warm-state use and the boundary's speed file change the traffic, so they change the
    /// configuration a row belongs to.
    #[test]
    fn warm_states_and_the_boundary_file_are_part_of_the_configuration() {
        let sc = OffRampScenario::load(&offramp_scenario_file()).unwrap();
        let pas = build("pas", &sc.planner_context(), &PlannerOptions::default()).unwrap().config();
        let cold = run_config(&sc, "case1", "pas", &pas, false).unwrap();
        let warm = run_config(&sc, "case1", "pas", &pas, true).unwrap();
        assert_ne!(cold.fingerprint(), warm.fingerprint());
        assert_eq!(warm.differences(&cold).len(), 1, "{:?}", warm.differences(&cold));
        let files = if sc.world.spec.boundary.is_some() { 5 } else { 4 } - usize::from(!sc.world.calibrated_applied);
        assert_eq!(cold.parts["world"].split('+').count(), files, "{}", cold.parts["world"]);
    }
}
