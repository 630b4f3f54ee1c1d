//! Issue 27, "no silent wrong result": each probe of the reliability probe of main, reproduced
//! with the real binary, real SUMO and real files, and now a clear error or a correct result.
//! The setup is the issue's: the shipped scenario and world copied to a folder (the world's
//! corridor pointing at the project's networks), sweeps of PAS on case 3 (with a shorter
//! warm-up and time limit, so each test takes seconds).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use mpcformer::sweep::{read_results, EpisodeRow};

const BIN: &str = env!("CARGO_BIN_EXE_mpcformer");

fn repo(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

/// The folder S in `dir`: the scenario, the world (its corridor and calibrated file
/// absolute), the targets and the boundary's speeds; `edit_world` and `edit_scenario` change
/// the texts. Returns the scenario file.
fn setup(dir: &Path, edit_world: impl Fn(String) -> String, edit_scenario: impl Fn(String) -> String) -> PathBuf {
    let s = dir.join("S");
    std::fs::create_dir_all(&s).unwrap();
    for f in ["calibration_targets.toml", "ngsim_downstream_speed.csv"] {
        std::fs::copy(repo("scenarios").join(f), s.join(f)).unwrap();
    }
    let world = std::fs::read_to_string(repo("scenarios/us101_world.toml"))
        .unwrap()
        .replace("corridor = \"../", &format!("corridor = \"{}/", repo("").display()))
        .replace("calibrated = \"", &format!("calibrated = \"{}/", repo("scenarios").display()));
    std::fs::write(s.join("us101_world.toml"), edit_world(world)).unwrap();
    let scenario = std::fs::read_to_string(repo("scenarios/offramp.toml"))
        .unwrap()
        .replace("warmup_s = 180.0", "warmup_s = 60.0")
        .replace("time_limit_s = 90.0", "time_limit_s = 25.0");
    std::fs::write(s.join("offramp.toml"), edit_scenario(scenario)).unwrap();
    s.join("offramp.toml")
}

fn plain(dir: &Path) -> PathBuf {
    setup(dir, |w| w, |s| s)
}

/// `mpcformer sweep SCENARIO --planner pas --case case3 --workers 1 --episodes N --out OUT ...`.
fn sweep(scenario: &Path, out: &Path, episodes: u32, extra: &[&str]) -> Output {
    Command::new(BIN)
        .env("MPCFORMER_VENV", mpcformer::tools::venv().unwrap())
        .env_remove("MPCFORMER_WARM_STATES")
        .arg("sweep")
        .arg(scenario)
        .args(["--planner", "pas", "--case", "case3", "--workers", "1", "--episodes", &episodes.to_string(), "--out"])
        .arg(out)
        .args(extra)
        .output()
        .unwrap()
}

fn report(dir: &Path) -> Output {
    Command::new(BIN).env("MPCFORMER_VENV", mpcformer::tools::venv().unwrap()).arg("report").arg(dir).output().unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn rows(out: &Path) -> Vec<EpisodeRow> {
    read_results(&out.join("episodes.jsonl")).unwrap().rows
}

/// (episode, duration, mean speed) of each row: the traffic an episode met shows in them.
fn traffic(out: &Path) -> Vec<(u32, f64, f64)> {
    let mut v: Vec<_> = rows(out)
        .iter()
        .map(|r| {
            let m = r.ok_metrics().unwrap_or_else(|| panic!("an ok row: {r:?}"));
            (r.episode, m.duration_s, m.avg_speed_mps)
        })
        .collect();
    v.sort_by_key(|t| t.0);
    v
}

fn states(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> =
        std::fs::read_dir(dir).unwrap().flatten().map(|e| e.path()).filter(|p| p.to_string_lossy().ends_with(".state.xml.gz")).collect();
    v.sort();
    v
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap().flatten() {
        std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
    }
}

/// Probe 1: two warm-state files swapped gave rows "ok" with another episode's traffic (the
/// lookup checked only the key file). Now the state's content hash is checked: each swapped
/// state is rebuilt, with a line saying so, and the traffic is the reference's.
#[test]
fn a_swapped_warm_state_is_rebuilt_and_gives_the_reference_traffic() {
    let d = tempfile::tempdir().unwrap();
    let sc = plain(d.path());
    let reference = d.path().join("REF");
    let o = sweep(&sc, &reference, 2, &[]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let cache = d.path().join("warm_copy");
    copy_dir(&reference.join("warm_states"), &cache);
    let s = states(&cache);
    assert_eq!(s.len(), 2, "one state per seed");
    let tmp = cache.join("swap");
    std::fs::rename(&s[0], &tmp).unwrap();
    std::fs::rename(&s[1], &s[0]).unwrap();
    std::fs::rename(&tmp, &s[1]).unwrap();
    let out = d.path().join("swapped");
    let o = sweep(&sc, &out, 2, &["--warm-states", cache.to_str().unwrap()]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert_eq!(err.matches("its contents are not the state saved for this case and seed").count(), 2, "{err}");
    assert_eq!(err.matches("; rebuilding it").count(), 2, "{err}");
    assert_eq!(traffic(&out), traffic(&reference), "the reference's traffic, not the swapped states'");
    // Rebuilt once: the next run loads them without a word.
    let again = d.path().join("again");
    let o = sweep(&sc, &again, 2, &["--warm-states", cache.to_str().unwrap()]);
    assert!(!stderr(&o).contains("rebuilding"), "{}", stderr(&o));
    assert_eq!(traffic(&again), traffic(&reference));
    // The fingerprint says how warm states are made and checked, not only that they are on.
    let record = std::fs::read_to_string(out.join("sweep.json")).unwrap();
    assert!(record.contains("key_version") && record.contains("--save-state.precision 17") && record.contains("FNV-1a of its bytes"), "{record}");
}

/// Probe 7: a corrupt warm state (truncated, random, empty) gave an error row on every rerun,
/// never rebuilt; a failed save left `*.tmp.xml.gz` behind. Now each is rebuilt once with a
/// line, the rows are the reference's, and a failed save leaves no scratch file.
#[test]
fn corrupt_warm_states_are_rebuilt_once_and_a_failed_save_leaves_no_scratch_file() {
    let d = tempfile::tempdir().unwrap();
    let sc = plain(d.path());
    let reference = d.path().join("REF");
    let o = sweep(&sc, &reference, 3, &[]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let cache = d.path().join("warm_copy");
    copy_dir(&reference.join("warm_states"), &cache);
    let s = states(&cache);
    assert_eq!(s.len(), 3);
    let bytes = std::fs::read(&s[0]).unwrap();
    std::fs::write(&s[0], &bytes[..bytes.len() / 2]).unwrap();
    let mut rng = mpcformer::rng::Rng::new(5, "noise");
    std::fs::write(&s[1], (0..4096).map(|_| (rng.uniform() * 256.0) as u8).collect::<Vec<u8>>()).unwrap();
    std::fs::write(&s[2], b"").unwrap();
    let out = d.path().join("corrupt");
    let o = sweep(&sc, &out, 3, &["--warm-states", cache.to_str().unwrap()]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert_eq!(err.matches("; rebuilding it").count(), 3, "{err}");
    for f in &s {
        assert!(err.contains(&f.display().to_string()), "names {}: {err}", f.display());
    }
    assert_eq!(traffic(&out), traffic(&reference));
    let o = sweep(&sc, &d.path().join("again"), 3, &["--warm-states", cache.to_str().unwrap()]);
    assert!(!stderr(&o).contains("rebuilding"), "rebuilt once: {}", stderr(&o));

    // A save that fails (the state's place is taken by a folder): an error row, no scratch file.
    let cache2 = d.path().join("warm_blocked");
    copy_dir(&reference.join("warm_states"), &cache2);
    for f in states(&cache2) {
        std::fs::remove_file(&f).unwrap();
        std::fs::create_dir_all(f.join("blocked")).unwrap();
        std::fs::remove_file(f.to_string_lossy().replace(".state.xml.gz", ".key")).unwrap();
    }
    let out = d.path().join("blocked");
    let o = sweep(&sc, &out, 1, &["--warm-states", cache2.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(!rows(&out)[0].is_ok());
    let left: Vec<String> = std::fs::read_dir(&cache2).unwrap().flatten().map(|e| e.file_name().to_string_lossy().into_owned()).collect();
    assert!(left.iter().all(|n| !n.contains(".tmp")), "{left:?}");
}

fn edit_line(file: &Path, line: usize, edit: impl Fn(&mut serde_json::Value)) {
    let text = std::fs::read_to_string(file).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let mut v: serde_json::Value = serde_json::from_str(&lines[line]).unwrap();
    edit(&mut v);
    lines[line] = v.to_string();
    std::fs::write(file, lines.join("\n") + "\n").unwrap();
}

/// A change to one row's JSON.
type Edit = dyn Fn(&mut serde_json::Value);

fn table9_episodes(dir: &Path) -> Vec<String> {
    std::fs::read_to_string(dir.join("table9.csv")).unwrap().lines().skip(1).map(|l| l.split(',').nth(4).unwrap().to_string()).collect()
}

/// Probes 2 and 4: `report` dropped a row without an outcome without a word (and resume never
/// reran it), counted a success without its measures, used a wrong-seed row and one whose v/c
/// contradicts its case, and let a later conflicting row win. Now each invalid row is left out
/// and named (stderr, table9.md, left_out.csv), a resumed sweep reruns it, and conflicting rows
/// are refused by report and sweep alike, naming both lines.
#[test]
fn report_names_every_row_it_leaves_out_resume_reruns_them_and_conflicts_are_refused() {
    let d = tempfile::tempdir().unwrap();
    let sc = plain(d.path());
    let out = d.path().join("REF");
    let o = sweep(&sc, &out, 2, &[]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let results = out.join("episodes.jsonl");
    let pristine = std::fs::read_to_string(&results).unwrap();

    let cases: [(&str, Box<Edit>); 5] = [
        ("a finished (\"ok\") row without its `outcome`", Box::new(|v| drop(v.as_object_mut().unwrap().remove("outcome")))),
        ("the metrics do not parse: unknown outcome `succes`", Box::new(|v| v["outcome"] = "succes".into())),
        (
            "without `duration_s`, `avg_speed_mps`, `planner_plans`",
            Box::new(|v| {
                v["outcome"] = "success".into();
                for k in ["duration_s", "avg_speed_mps", "planner_plans"] {
                    v.as_object_mut().unwrap().remove(k);
                }
            }),
        ),
        ("is not the seed of its case and episode", Box::new(|v| v["seed"] = 12345.into())),
        ("v/c 0.4 contradicts its case's v/c 0.8", Box::new(|v| v["vc"] = 0.4.into())),
    ];
    for (why, edit) in cases {
        std::fs::write(&results, &pristine).unwrap();
        edit_line(&results, 1, edit);
        let o = report(&out);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(0), "{err}");
        assert!(err.contains("1 row(s) left out") && err.contains("line 2 (case3 pas #1): ") && err.contains(why), "{why}: {err}");
        assert_eq!(table9_episodes(&out), vec!["1"], "{why}");
        let md = std::fs::read_to_string(out.join("table9.md")).unwrap();
        assert!(md.contains("line 2 (case3 pas #1): ") && md.contains(why), "{md}");
        let csv = std::fs::read_to_string(out.join("left_out.csv")).unwrap();
        assert!(csv.starts_with("line,case,planner,episode,reason\n2,case3,pas,1,") && csv.contains(&why.replace('"', "\"\"")), "{csv}");
        // The resumed sweep reruns it (the same seed gives the same episode).
        let o = sweep(&sc, &out, 2, &[]);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(0), "{err}");
        assert!(err.contains("line 2 (case3 pas #1)") && err.contains("2 episodes planned, 1 already done, 1 run now"), "{why}: {err}");
        let o = report(&out);
        assert_eq!(table9_episodes(&out), vec!["2"], "{why}: {}", stderr(&o));
    }

    // A later row of the same episode with another outcome: refused, naming both lines.
    std::fs::write(&results, &pristine).unwrap();
    let first = pristine.lines().next().unwrap();
    let mut v: serde_json::Value = serde_json::from_str(first).unwrap();
    let other = if v["outcome"] == "collision" { "success" } else { "collision" };
    v["outcome"] = other.into();
    std::fs::write(&results, format!("{pristine}{v}\n")).unwrap();
    let o = report(&out);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("lines 1 and 3 are both finished rows of case3 pas #0 and they disagree"), "{err}");
    let o = sweep(&sc, &out, 2, &[]);
    assert!(o.status.code() == Some(1) && stderr(&o).contains("lines 1 and 3 are both finished rows"), "{}", stderr(&o));
    // The shipped results stay readable, every row of them used.
    let shipped = d.path().join("table9");
    copy_dir(&repo("scenarios/results/table9"), &shipped);
    let o = report(&shipped);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(!stderr(&o).contains("left out"), "{}", stderr(&o));
    assert_eq!(std::fs::read_to_string(shipped.join("left_out.csv")).unwrap(), "line,case,planner,episode,reason\n");
}

/// Probe 3: a model with outputs far outside the contract (C = 1e30) gave ok rows and
/// successes. Now every planning step falls back, naming the output, so the episode is an
/// error row of kind planner and the sweep exits 2.
#[test]
fn a_model_outside_the_contracts_bounds_is_a_planner_failure_naming_the_output() {
    let d = tempfile::tempdir().unwrap();
    let sc = plain(d.path());
    let out = d.path().join("out");
    let model = repo("models/test/out_of_bounds_C.onnx");
    let o = Command::new(BIN)
        .env("MPCFORMER_VENV", mpcformer::tools::venv().unwrap())
        .arg("sweep")
        .arg(&sc)
        .args(["--planner", "mpcformer", "--case", "case3", "--episodes", "1", "--workers", "1", "--model"])
        .arg(&model)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    let r = &rows(&out)[0];
    assert!(r.is_planner_failure(), "{r:?}");
    let e = r.error.as_deref().unwrap();
    assert!(e.contains("model output `C` is outside the contract's bounds (|C| <= 0.5"), "{e}");
}

/// Probe 5: `time_limit_s = 1e12` aborted on a failed allocation, `--episodes 4294967295`
/// tried to allocate 378 GB, v/c 1000 ran. Now each is refused before anything is allocated,
/// naming the field or flag.
#[test]
fn sizes_and_counts_are_refused_before_allocation() {
    let d = tempfile::tempdir().unwrap();
    let sc = setup(d.path(), |w| w, |s| s.replace("time_limit_s = 25.0", "time_limit_s = 1e12"));
    let o = sweep(&sc, &d.path().join("a"), 1, &[]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("field `episode.time_limit_s`: must be at most 3600 s"), "{}", stderr(&o));

    let d = tempfile::tempdir().unwrap();
    let sc = plain(d.path());
    let o = sweep(&sc, &d.path().join("b"), u32::MAX, &[]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("1 case(s) x 1 planner(s) x 4294967295 episodes would be 4294967295 episodes; at most 10000000"), "{}", stderr(&o));
    assert!(!d.path().join("b/episodes.jsonl").exists());

    let d = tempfile::tempdir().unwrap();
    let sc = setup(d.path(), |w| w.replacen("vc = 0.8", "vc = 1000.0", 1), |s| s);
    let o = sweep(&sc, &d.path().join("c"), 1, &[]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains(".vc`: v/c must be > 0 and at most 2, got 1000"), "{}", stderr(&o));
}

/// Probe 6: ONNX Runtime wrote a telemetry database into ~/.cache/Microsoft/DeveloperTools/
/// despite `with_telemetry(false)`. Now the binary sets ORT_DISABLE_TELEMETRY=1 (unless the
/// user set it) before ONNX Runtime starts: nothing is written. With the variable set to 0 by
/// the user the database appears, so this test sees it when it is there. ONNX Runtime itself
/// skips telemetry where it sees a CI service's variable (`CI`, `GITHUB_ACTIONS`, `JENKINS_URL`
/// ...), so both runs drop those: they see what a user's machine sees, in CI as well.
#[test]
fn onnx_runtime_writes_no_telemetry() {
    const CI_MARKERS: [&str; 12] = [
        "CI",
        "TF_BUILD",
        "GITHUB_ACTIONS",
        "GITLAB_CI",
        "CIRCLECI",
        "TRAVIS",
        "JENKINS_URL",
        "CODEBUILD_BUILD_ID",
        "BUILDKITE",
        "TEAMCITY_VERSION",
        "APPVEYOR",
        "BITBUCKET_BUILD_NUMBER",
    ];
    let run = |ort_var: Option<&str>| {
        let home = tempfile::tempdir().unwrap();
        let mut c = Command::new(BIN);
        for v in CI_MARKERS {
            c.env_remove(v);
        }
        c.env("MPCFORMER_VENV", mpcformer::tools::venv().unwrap())
            .env("HOME", home.path())
            .env_remove("XDG_CACHE_HOME")
            .env_remove("ORT_DISABLE_TELEMETRY")
            .args(["bench", "onnx", "--iters", "1", "--batches", "1", "--model"])
            .arg(repo("models/test/tiny.onnx"));
        if let Some(v) = ort_var {
            c.env("ORT_DISABLE_TELEMETRY", v);
        }
        let o = c.output().unwrap();
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
        home.path().join(".cache/Microsoft/DeveloperTools/.onnxruntime").exists()
    };
    assert!(!run(None), "the binary wrote ONNX Runtime's telemetry cache");
    assert!(run(Some("0")), "with telemetry on, ONNX Runtime writes its cache (else this test could not fail)");
}

/// Probe 8: a changed base_seed was named only as a scenario hash; a world file that is not
/// TOML printed its first line; a car-following model name went into the route XML unescaped.
#[test]
fn a_changed_base_seed_bad_world_toml_and_odd_names_are_clear() {
    let d = tempfile::tempdir().unwrap();
    let sc = plain(d.path());
    let out = d.path().join("out");
    let o = sweep(&sc, &out, 1, &[]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let text = std::fs::read_to_string(&sc).unwrap();
    std::fs::write(&sc, text.replace("base_seed = 101", "base_seed = 987654")).unwrap();
    let o = sweep(&sc, &out, 1, &[]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("base_seed (scenario file): 101 -> 987654"), "{}", stderr(&o));

    std::fs::write(&sc, text.replace("world = \"us101_world.toml\"", "world = \"ngsim_downstream_speed.csv\"")).unwrap();
    let o = sweep(&sc, &d.path().join("w"), 1, &[]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("offramp.toml: field `world` names \"ngsim_downstream_speed.csv\", which is not a readable world file"), "{err}");
    assert!(err.contains("ngsim_downstream_speed.csv: line 1, column 7: "), "{err}");
    assert!(!err.contains("time_s,speed"), "no excerpt of the file: {err}");

    // A model name with quotes: one attribute value in the route file, which SUMO reads as the
    // (unknown) model's whole name, not as further attributes.
    let d = tempfile::tempdir().unwrap();
    let sc = setup(d.path(), |w| w.replacen("car_follow_model = \"Krauss\"", "car_follow_model = 'Krauss\" tau=\"9'", 2), |s| s);
    let out = d.path().join("out");
    let o = sweep(&sc, &out, 1, &["--no-warm-states"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let e = rows(&out)[0].error.clone().unwrap();
    assert!(e.contains("Krauss\" tau=\"9"), "{e}");
}
