//! `mpcformer bench traci`: the anchor scenario (straight 5-lane 1 km road, 6000 veh/h,
//! 3600 steps of 0.1 s) stepped by SUMO alone, by this client (step only; position+speed
//! subscriptions of every vehicle), by Python traci (step only; the same subscriptions) and by
//! libsumo (the same subscriptions), all in one run. Each figure is the median loop wall time
//! over `repeats` runs.

use std::path::PathBuf;
use std::process::Command;
use std::time::Instant;

use crate::bench::straight_road::{BuiltScenario, StraightRoad};
use crate::metrics::stats;
use crate::traci::constants::{domain, var};
use crate::traci::{launch, LaunchOptions, StepResults, Value, VehicleVar};

/// Benchmark settings.
#[derive(Debug, Clone)]
pub struct TraciBenchOptions {
    /// Steps of 0.1 s (default 3600).
    pub steps: u32,
    /// Runs per variant; the median is reported (default 3).
    pub repeats: u32,
    /// Scenario (default: the anchor).
    pub road: StraightRoad,
    pub seed: u64,
}

impl Default for TraciBenchOptions {
    fn default() -> Self {
        Self { steps: 3600, repeats: 3, road: StraightRoad::default(), seed: 42 }
    }
}

/// One measured variant.
#[derive(Debug, Clone)]
pub struct Row {
    pub variant: &'static str,
    /// Median loop wall time (s).
    pub loop_s: f64,
    /// Vehicle records read per run (subscription variants), for a sanity check.
    pub records: u64,
    /// CPU time of the client process during the loop (s), median; NaN for SUMO alone.
    pub client_cpu_s: f64,
}

/// All variants of one run.
#[derive(Debug, Clone)]
pub struct TraciBenchReport {
    pub rows: Vec<Row>,
}

impl TraciBenchReport {
    fn get(&self, variant: &str) -> f64 {
        self.rows.iter().find(|r| r.variant == variant).map(|r| r.loop_s).unwrap_or(f64::NAN)
    }
    /// Rust with subscriptions / Python stepping only (goal <= 1.1).
    pub(crate) fn rust_subs_over_python_step(&self) -> f64 {
        self.get(RUST_SUBS) / self.get(PY_STEP)
    }
    /// Python with subscriptions / Rust with subscriptions (goal >= 2.5).
    pub(crate) fn python_subs_over_rust_subs(&self) -> f64 {
        self.get(PY_SUBS) / self.get(RUST_SUBS)
    }
    /// The table (Markdown) and, last, the summary line.
    pub(crate) fn render(&self) -> String {
        let sumo = self.get(SUMO_ALONE);
        let mut s = String::from("| variant | loop wall time (s) | x SUMO alone | client CPU (s) | vehicle records read |\n|---|---|---|---|---|\n");
        for r in &self.rows {
            let cpu = if r.client_cpu_s.is_nan() { "-".to_string() } else { format!("{:.3}", r.client_cpu_s) };
            let records = if r.records == 0 { "-".to_string() } else { r.records.to_string() };
            s.push_str(&format!("| {} | {:.3} | {:.2} | {cpu} | {records} |\n", r.variant, r.loop_s, r.loop_s / sumo));
        }
        s.push_str(&format!(
            "rust_subs_over_python_step={:.3} python_subs_over_rust_subs={:.3}\n",
            self.rust_subs_over_python_step(),
            self.python_subs_over_rust_subs()
        ));
        s
    }
}

const SUMO_ALONE: &str = "sumo alone";
const RUST_STEP: &str = "Rust client, step only";
const RUST_SUBS: &str = "Rust client, subscriptions of position+speed";
const RUST_CONTEXT: &str = "Rust client, one junction context subscription of position+speed";
const PY_STEP: &str = "Python traci, step only";
const PY_SUBS: &str = "Python traci, subscriptions of position+speed";
const LIBSUMO_SUBS: &str = "Python libsumo, subscriptions of position+speed";

fn sumo_alone(scn: &BuiltScenario, seed: u64, end_s: f64) -> anyhow::Result<f64> {
    let bin = crate::tools::sumo_binary()?;
    let run = |end: f64| -> anyhow::Result<f64> {
        let t0 = Instant::now();
        let st = crate::tools::sumo_command(&bin)?.args(scn.sumo_args(seed)).arg("--end").arg(format!("{end}")).status()?;
        anyhow::ensure!(st.success(), "sumo alone exited with {st}");
        Ok(t0.elapsed().as_secs_f64())
    };
    // The loop alone: a full run minus a run that only loads.
    Ok((run(end_s)? - run(0.0)?).max(0.0))
}

/// Runs the client for `steps`; with `subscribe`, every departing vehicle is subscribed to
/// position+speed (departures come from a subscription to the simulation's departed ids).
pub(crate) fn rust_loop(scn: &BuiltScenario, seed: u64, steps: u32, subscribe: bool) -> anyhow::Result<LoopTiming> {
    let mut c = launch(&LaunchOptions::new(scn.sumo_args(seed))?)?;
    let mut out = StepResults::new();
    let mut records = 0u64;
    let sim_response = domain::subscription_response(domain::SIMULATION);
    if subscribe {
        c.subscribe(domain::SIMULATION, "", &[var::DEPARTED_VEHICLES_IDS])?;
    }
    let vars = [VehicleVar::Position, VehicleVar::Speed];
    let mut departed: Vec<String> = Vec::new();
    let cpu0 = process_cpu_s();
    let t0 = Instant::now();
    for _ in 0..steps {
        c.step_into(0.0, &mut out)?;
        if subscribe {
            records += out.vehicles().len() as u64;
            departed.clear();
            if let Some(Value::StringList(ids)) = out.generic(sim_response, "").and_then(|g| g.value(var::DEPARTED_VEHICLES_IDS)) {
                departed.extend(ids.iter().cloned());
            }
            for id in &departed {
                c.queue_vehicle_subscription(id, &vars);
            }
        }
    }
    let wall_s = t0.elapsed().as_secs_f64();
    let cpu_s = process_cpu_s() - cpu0;
    c.close()?;
    Ok(LoopTiming { wall_s, cpu_s, records })
}

/// Reads every vehicle through a single context subscription around junction "a" (the
/// road's upstream end) whose range covers the whole road.
pub(crate) fn rust_context_loop(scn: &BuiltScenario, seed: u64, steps: u32, road_length_m: f64) -> anyhow::Result<LoopTiming> {
    let mut c = launch(&LaunchOptions::new(scn.sumo_args(seed))?)?;
    let mut out = StepResults::new();
    c.subscribe_context(domain::JUNCTION, "a", road_length_m + 100.0, &[VehicleVar::Position, VehicleVar::Speed], &[])?;
    let mut records = 0u64;
    let cpu0 = process_cpu_s();
    let t0 = Instant::now();
    for _ in 0..steps {
        c.step_into(0.0, &mut out)?;
        records += out.contexts().iter().map(|ctx| ctx.vehicles().len() as u64).sum::<u64>();
    }
    let wall_s = t0.elapsed().as_secs_f64();
    let cpu_s = process_cpu_s() - cpu0;
    c.close()?;
    Ok(LoopTiming { wall_s, cpu_s, records })
}

/// One loop's figures.
#[derive(Debug, Clone, Copy)]
pub(crate) struct LoopTiming {
    /// s.
    pub wall_s: f64,
    /// CPU time of the client process (s).
    pub cpu_s: f64,
    pub records: u64,
}

/// User + system CPU time of this process so far (s), from /proc/self/stat.
fn process_cpu_s() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // Fields after the parenthesised command name; utime and stime are the 12th and 13th.
    let rest = stat.rsplit_once(')').map(|(_, r)| r).unwrap_or("");
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| fields.get(i).and_then(|f| f.parse::<f64>().ok()).unwrap_or(f64::NAN);
    (ticks(11) + ticks(12)) / 100.0
}

fn reference_script() -> PathBuf {
    crate::tools::project_file("scripts/traci_reference.py")
}

/// Runs the Python peer; returns its loop time (s).
pub(crate) fn python_loop(scn: &BuiltScenario, seed: u64, steps: u32, backend: &str, mode: &str) -> anyhow::Result<LoopTiming> {
    let dir = crate::cleanup::tempdir()?;
    let result_file = dir.path().join("timing.jsonl");
    let out = Command::new(crate::tools::python()?)
        .env("SUMO_HOME", crate::tools::sumo_home()?)
        .arg(reference_script())
        .arg("--sumo")
        .arg(crate::tools::sumo_binary()?)
        .arg("--backend")
        .arg(backend)
        .arg("--mode")
        .arg(mode)
        .arg("--steps")
        .arg(steps.to_string())
        .arg("--out")
        .arg(&result_file)
        .arg("--")
        .args(scn.sumo_args(seed))
        .output()?;
    anyhow::ensure!(out.status.success(), "python {backend} {mode} failed: {}", String::from_utf8_lossy(&out.stderr));
    let text = std::fs::read_to_string(&result_file)?;
    let last = text.lines().last().unwrap_or("");
    let v: serde_json::Value = serde_json::from_str(last)?;
    let wall_s = v["loop_s"].as_f64().ok_or_else(|| anyhow::anyhow!("no loop_s in the python output: {last}"))?;
    let cpu_s = v["cpu_s"].as_f64().unwrap_or(f64::NAN);
    let records = v["records"].as_u64().unwrap_or(0);
    Ok(LoopTiming { wall_s, cpu_s, records })
}

/// Runs every variant `repeats` times and reports medians. `progress` gets a line per variant.
pub fn run(opts: &TraciBenchOptions, mut progress: impl FnMut(&str)) -> anyhow::Result<TraciBenchReport> {
    let dir = crate::cleanup::tempdir()?;
    let scn = opts.road.build(dir.path())?;
    let reps = opts.repeats.max(1);
    let end_s = opts.steps as f64 * 0.1;
    let mut rows = Vec::new();
    let mut measure = |variant: &'static str, f: &mut dyn FnMut() -> anyhow::Result<LoopTiming>| -> anyhow::Result<()> {
        progress(variant);
        let mut times = Vec::new();
        let mut cpus = Vec::new();
        let mut records = 0;
        for _ in 0..reps {
            let t = f()?;
            times.push(t.wall_s);
            cpus.push(t.cpu_s);
            records = t.records;
        }
        // The nearest-rank median: the upper middle value of an even number of repeats.
        rows.push(Row { variant, loop_s: stats::quantile(&times, 0.5), records, client_cpu_s: stats::quantile(&cpus, 0.5) });
        Ok(())
    };
    let wall_only = |wall_s| LoopTiming { wall_s, cpu_s: f64::NAN, records: 0 };
    measure(SUMO_ALONE, &mut || Ok(wall_only(sumo_alone(&scn, opts.seed, end_s)?)))?;
    measure(RUST_STEP, &mut || rust_loop(&scn, opts.seed, opts.steps, false))?;
    measure(RUST_SUBS, &mut || rust_loop(&scn, opts.seed, opts.steps, true))?;
    measure(RUST_CONTEXT, &mut || rust_context_loop(&scn, opts.seed, opts.steps, opts.road.length_m))?;
    measure(PY_STEP, &mut || python_loop(&scn, opts.seed, opts.steps, "traci", "step"))?;
    measure(PY_SUBS, &mut || python_loop(&scn, opts.seed, opts.steps, "traci", "subs"))?;
    measure(LIBSUMO_SUBS, &mut || python_loop(&scn, opts.seed, opts.steps, "libsumo", "subs"))?;
    Ok(TraciBenchReport { rows })
}
