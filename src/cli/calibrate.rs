//! `mpcformer calibrate`: runs the world's calibration case for K seeds in parallel and
//! compares with NGSIM (Table 7 and the macro speed field); `--search` tunes the world's
//! `[search]` parameters with Nelder-Mead and writes the best to the calibrated file.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context as _};
use indicatif::{ProgressBar, ProgressStyle};

use crate::metrics::stats::mean_sd;
use crate::traffic::calibration::{compare, compare_fields, csv, field_csv, field_rows, load_matrix, markdown, mean_field, Targets};
use crate::traffic::field::{as_field, diagram_png};
use crate::traffic::search::{search, search_dir, SearchSettings};
use crate::traffic::sim::{run_seeds, RunRequest};
use crate::traffic::World;

/// Arguments of `mpcformer calibrate`.
#[derive(Debug, clap::Args)]
pub struct CalibrateArgs {
    /// World scenario file.
    #[arg(long, default_value = "scenarios/us101_world.toml", value_parser = crate::tools::shipped_path)]
    pub world: PathBuf,
    /// Output folder (calibration.csv, calibration.md, speed_field.csv, field.png; search/ for --search).
    #[arg(long)]
    pub out: PathBuf,
    /// Number of seeds (K), run in parallel.
    #[arg(long, default_value_t = 10)]
    pub seeds: u64,
    /// First seed; seeds are first..first+K.
    #[arg(long, default_value_t = 1)]
    pub first_seed: u64,
    /// Measured duration per run after the warm-up (s); NGSIM's 45 minutes by default.
    #[arg(long, default_value_t = 2700.0)]
    pub duration_s: f64,
    /// Case to run (default: the world's calibration_case).
    #[arg(long)]
    pub case: Option<String>,
    /// Parallel SUMO processes (default: the number of CPUs).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Keep each run's SUMO files under OUT/runs.
    #[arg(long)]
    pub keep_runs: bool,
    /// Tune the [search] parameters (Nelder-Mead), resumable from OUT/search/evaluations.jsonl.
    #[arg(long)]
    pub search: bool,
    /// Nelder-Mead iterations for --search.
    #[arg(long, default_value_t = 30)]
    pub max_iters: u64,
}

/// Runs the subcommand.
pub fn run(args: CalibrateArgs) -> anyhow::Result<ExitCode> {
    if args.seeds == 0 {
        bail!("--seeds must be at least 1");
    }
    if !(args.duration_s.is_finite() && args.duration_s > 0.0) {
        bail!("--duration-s must be > 0, got {}", args.duration_s);
    }
    let world = World::load(&args.world).with_context(|| format!("loading the world {}", args.world.display()))?;
    let targets = Targets::load(&world.targets_file).with_context(|| "loading the calibration targets".to_string())?;
    let case_name = args.case.clone().unwrap_or_else(|| world.spec.calibration_case.clone());
    let case = world.case(&case_name)?.clone();
    let macro_file = crate::tools::shared_ngsim_dir().join(&targets.macro_field.velocity_file);
    let ngsim_field = load_matrix(&macro_file, targets.macro_field.to_mps)
        .with_context(|| "loading the NGSIM macro field (set MPCFORMER_SHARED to the folder holding ngsim/)".to_string())?;
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let mut pool = rayon::ThreadPoolBuilder::new();
    if let Some(j) = args.jobs {
        pool = pool.num_threads(j.max(1));
    }
    let pool = pool.build()?;
    let seeds: Vec<u64> = (args.first_seed..args.first_seed + args.seeds).collect();

    if args.search {
        let settings = SearchSettings {
            seeds: seeds.clone(),
            duration_s: args.duration_s,
            max_iters: args.max_iters,
            out_dir: search_dir(&args.out),
            command: std::env::args().collect::<Vec<_>>().join(" "),
        };
        let bar = ProgressBar::new_spinner();
        bar.set_style(ProgressStyle::with_template("{spinner} {elapsed_precise} {msg}").unwrap());
        let progress = |e: &crate::traffic::search::Evaluation, replayed: bool| {
            bar.set_message(format!("{} theta {:?} objective {:.3}", if replayed { "replayed" } else { "evaluated" }, e.theta, e.objective));
            bar.tick();
            if !replayed {
                bar.println(format!("theta {:?} -> objective {:.3} ({:?})", e.theta, e.objective, e.error_pct));
            }
        };
        let outcome = pool.install(|| search(&world, &targets, &ngsim_field, &settings, &progress))?;
        bar.finish_and_clear();
        println!(
            "best theta {:?}, objective {:.3} %^2 ({} new evaluations, {} replayed from the log); written to {}",
            outcome.best_theta,
            outcome.best_objective,
            outcome.evaluations,
            outcome.replayed,
            outcome.written.display()
        );
        return Ok(ExitCode::SUCCESS);
    }

    let template = RunRequest { flows: world.case_flows(&case), case: case.clone(), seed: 0, duration_s: args.duration_s, speed_field: true };
    let bar = ProgressBar::new(seeds.len() as u64);
    bar.set_style(ProgressStyle::with_template("{bar:30} {pos}/{len} SUMO runs {elapsed_precise} (eta {eta})").unwrap());
    let runs_dir = args.out.join("runs");
    let done = || bar.inc(1);
    let runs = pool.install(|| run_seeds(&world, &template, &seeds, &runs_dir, args.keep_runs, &done))?;
    bar.finish_and_clear();
    if !args.keep_runs {
        let _ = std::fs::remove_dir(&runs_dir);
    }
    let rows = compare(&targets, &runs);
    let fields: Vec<_> = runs.iter().filter_map(|r| r.speed_field.as_ref()).collect();
    // Per-seed comparisons (one realisation against NGSIM's one) and the seed-mean field.
    let per_seed: Vec<_> = fields.iter().map(|f| compare_fields(&mean_field(&[*f]), &ngsim_field)).collect();
    let (seed_rmse, seed_rmse_sd) = mean_sd(&per_seed.iter().map(|c| c.cell_rmse_kmh).collect::<Vec<_>>());
    let sim_field = mean_field(&fields);
    let field_cmp = compare_fields(&sim_field, &ngsim_field);
    let first_seed_field = mean_field(&fields[..1]);
    let frows = field_rows(&ngsim_field, &fields);
    let header = format!(
        "World `{}`, case `{}` (v/c {}), {} seeds, {} s measured after {} s warm-up. Targets: {}. Lane changes: {}. OD flows (veh/h): main->main {:.1}, main->off {:.1}, on->main {:.1}, on->off {:.1}; implied capacity {:.0} veh/h.",
        world.file.display(),
        case.name,
        case.vc,
        seeds.len(),
        args.duration_s,
        world.spec.warmup_s,
        targets.source,
        targets.lane_change_note,
        template.flows.main_main,
        template.flows.main_off,
        template.flows.on_main,
        template.flows.on_off,
        world.implied_capacity_vph()
    );
    let write_atomic =
        |file: &std::path::Path, bytes: &[u8]| crate::tools::write_atomic(file, bytes).with_context(|| format!("writing {}", file.display()));
    write_atomic(&args.out.join("calibration.csv"), csv(&rows).as_bytes())?;
    write_atomic(&args.out.join("speed_field.csv"), field_csv(&frows).as_bytes())?;
    let mut md = markdown(&rows, &runs, Some(&field_cmp), &frows, &header);
    md.push_str(&format!(
        "Per seed (one simulated realisation against NGSIM's one): cell RMSE {seed_rmse:.2} ± {seed_rmse_sd:.2} km/h. `field.png` shows seed {}'s field.\n",
        seeds[0]
    ));
    write_atomic(&args.out.join("calibration.md"), md.as_bytes())?;
    diagram_png(
        &args.out.join("field.png"),
        &as_field(&ngsim_field),
        "NGSIM US-101, 15 June 2005, 07:50-08:35",
        &first_seed_field,
        &format!("Simulation, {} seed {}", case.name, seeds[0]),
        field_cmp.cols,
    )
    .map_err(|e| anyhow::anyhow!("drawing field.png: {e}"))?;
    print!("{md}");
    Ok(ExitCode::SUCCESS)
}
