//! The crate's layers (ARCHITECTURE.md, "Layers"), checked from the source: a module imports only
//! modules of lower layers (never its own layer, never a higher one), and the files of one
//! module import each other without a cycle. Reading the `crate::` and `super::` paths of the
//! code is enough (comments and `#[cfg(test)]` modules are left out: a test may borrow any
//! fixture).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Every top-level module of `src/` and its layer, lowest first. A new module gets a line here.
const LAYERS: [(&str, u8); 21] = [
    ("tools", 0),
    ("plot_font", 0),
    ("dynamics", 0),
    ("metrics", 0),
    ("cleanup", 0),
    ("rng", 1),
    ("traci", 1),
    ("road", 1),
    ("traffic", 2),
    ("scene", 2),
    ("model", 3),
    ("mpc", 4),
    ("planner", 5),
    ("episode", 6),
    ("dataset", 6),
    ("eval", 7),
    ("sweep", 7),
    ("report", 8),
    ("bench", 9),
    ("cli", 10),
    // The binary's entry point and the crate root see everything.
    ("main", 11),
];

/// One source file: its module path (`["mpc", "fast"]`; `mod.rs` is its folder's module) and
/// its code without comments and test modules.
struct Source {
    module: Vec<String>,
    file: PathBuf,
    code: String,
}

fn sources(dir: &Path, out: &mut Vec<Source>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            sources(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            let rel = path.strip_prefix(src()).unwrap().with_extension("");
            let mut module: Vec<String> = rel.iter().map(|c| c.to_string_lossy().into_owned()).collect();
            if module.last().is_some_and(|m| m == "mod") {
                module.pop();
            }
            if module == ["lib"] {
                continue;
            }
            out.push(Source { module, code: code_of(&std::fs::read_to_string(&path).unwrap()), file: path });
        }
    }
}

fn src() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

/// The text without line comments and without the `#[cfg(test)] mod ...` block (by this
/// project's convention the last item of a file).
fn code_of(text: &str) -> String {
    let mut out = String::new();
    let mut lines = text.lines().peekable();
    while let Some(line) = lines.next() {
        let t = line.trim_start();
        if t.starts_with("#[cfg(test)]") && lines.peek().is_some_and(|next| next.trim_start().starts_with("mod ")) {
            break;
        }
        let code = match t.find("//") {
            Some(i) => &t[..i],
            None => t,
        };
        out.push_str(code);
        out.push('\n');
    }
    out
}

/// The identifiers that follow `prefix` (`crate::` -> `mpc`, `traffic`, ...).
fn after<'a>(code: &'a str, prefix: &'a str) -> impl Iterator<Item = &'a str> + 'a {
    code.match_indices(prefix).filter_map(move |(i, _)| {
        // `super::` must not be the end of a longer word (`foo_super::`).
        if i > 0 && code[..i].chars().next_back().is_some_and(|c| c.is_alphanumeric() || c == '_') {
            return None;
        }
        let rest = &code[i + prefix.len()..];
        let end = rest.find(|c: char| !(c.is_alphanumeric() || c == '_')).unwrap_or(rest.len());
        (end > 0).then(|| &rest[..end])
    })
}

#[test]
fn modules_import_only_lower_layers() {
    let mut all = Vec::new();
    sources(&src(), &mut all);
    let layer: BTreeMap<&str, u8> = LAYERS.into_iter().collect();
    let mut problems = Vec::new();
    for s in &all {
        let top = s.module[0].as_str();
        let Some(&own) = layer.get(top) else {
            problems.push(format!("{}: module `{top}` has no layer in tests/module_layers.rs (and ARCHITECTURE.md)", s.file.display()));
            continue;
        };
        let used: BTreeSet<&str> = after(&s.code, "crate::").filter(|m| *m != top).collect();
        for m in used {
            match layer.get(m) {
                Some(&l) if l < own => {}
                Some(&l) => problems.push(format!("{}: `{top}` (layer {own}) imports `{m}` (layer {l})", s.file.display())),
                None => problems.push(format!("{}: `{top}` imports `{m}`, which has no layer", s.file.display())),
            }
        }
        if after(&s.code, "super::").any(|m| m == "super") {
            problems.push(format!("{}: `super::super::` (name the module by its `crate::` path)", s.file.display()));
        }
    }
    assert!(problems.is_empty(), "layer violations:\n  {}", problems.join("\n  "));
}

#[test]
fn the_files_of_a_module_import_each_other_without_a_cycle() {
    let mut all = Vec::new();
    sources(&src(), &mut all);
    let names: BTreeSet<Vec<String>> = all.iter().map(|s| s.module.clone()).collect();
    // Edges between the files of one top-level module (a file's module -> a sibling's).
    let mut edges: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for s in all.iter().filter(|s| s.module.len() == 2) {
        let top = &s.module[0];
        let sibling = |name: &str| {
            let m = vec![top.clone(), name.to_string()];
            (names.contains(&m) && m != s.module).then(|| m.join("/"))
        };
        let crate_prefix = format!("crate::{top}::");
        let targets: BTreeSet<String> = after(&s.code, "super::").chain(after(&s.code, &crate_prefix)).filter_map(sibling).collect();
        edges.insert(s.module.join("/"), targets);
    }
    // Depth-first search for a back edge; each cycle reported once, as its path.
    fn visit(
        node: &str,
        edges: &BTreeMap<String, BTreeSet<String>>,
        state: &mut BTreeMap<String, u8>,
        path: &mut Vec<String>,
        cycles: &mut Vec<String>,
    ) {
        state.insert(node.to_string(), 1);
        path.push(node.to_string());
        for next in edges.get(node).into_iter().flatten() {
            match state.get(next.as_str()) {
                Some(1) => {
                    let from = path.iter().position(|p| p == next).unwrap();
                    cycles.push(format!("{} -> {next}", path[from..].join(" -> ")));
                }
                Some(_) => {}
                None => visit(next, edges, state, path, cycles),
            }
        }
        path.pop();
        state.insert(node.to_string(), 2);
    }
    let (mut state, mut cycles) = (BTreeMap::new(), Vec::new());
    for node in edges.keys() {
        if !state.contains_key(node.as_str()) {
            visit(node, &edges, &mut state, &mut Vec::new(), &mut cycles);
        }
    }
    assert!(cycles.is_empty(), "import cycles between the files of a module:\n  {}", cycles.join("\n  "));
}

/// The checks see what they must: a known import and a known sibling edge are found, and a
/// comment or a test module is not read as code.
#[test]
fn the_reader_finds_imports_and_skips_comments_and_tests() {
    let code = code_of("use crate::mpc::fast; // crate::cli\nfn f() { super::qp::solve(); }\n#[cfg(test)]\nmod tests {\n    use crate::cli;\n}\n");
    assert_eq!(after(&code, "crate::").collect::<Vec<_>>(), ["mpc"]);
    assert_eq!(after(&code, "super::").collect::<Vec<_>>(), ["qp"]);
    assert!(after("my_super::x", "super::").next().is_none());
    let mut all = Vec::new();
    sources(&src(), &mut all);
    let planner = all.iter().find(|s| s.module == ["planner", "registry"]).expect("src/planner/registry.rs");
    assert!(after(&planner.code, "super::").any(|m| m == "pas"), "the registry names its planners' files");
    assert!(all.iter().any(|s| s.module == ["traffic"]), "mod.rs is its folder's module");
}

// Invariants of ARCHITECTURE.md ("Invariants") that the source shows.

fn all_sources() -> Vec<Source> {
    let mut all = Vec::new();
    sources(&src(), &mut all);
    all
}

/// Whether `s` is one of `modules`: a top-level module (`bench`) or a file (`traffic/world_run`).
fn within(s: &Source, modules: &[&str]) -> bool {
    let path = s.module.join("/");
    modules.iter().any(|m| path == *m || path.starts_with(&format!("{m}/")))
}

/// "file: names `x`" for each file `pick` selects whose code names one of `names`.
fn naming(all: &[Source], pick: impl Fn(&Source) -> bool, names: &[&str]) -> Vec<String> {
    let mut found = Vec::new();
    for s in all.iter().filter(|s| pick(s)) {
        found.extend(names.iter().filter(|n| s.code.contains(*n)).map(|n| format!("{}: names `{n}`", s.file.display())));
    }
    found
}

fn source<'a>(all: &'a [Source], module: &str) -> &'a Source {
    all.iter().find(|s| s.module.join("/") == module).unwrap_or_else(|| panic!("no src/{module}"))
}

/// Only `traci` knows TraCI's bytes: no other module opens a socket, encodes or decodes
/// big-endian values, or reaches into the client's codec, framing or connection.
#[test]
fn only_traci_knows_the_wire_format() {
    let all = all_sources();
    let wire =
        ["std::net", "TcpStream", "TcpListener", "UdpSocket", "to_be_bytes", "from_be_bytes", "traci::codec", "traci::message", "traci::connection"];
    let found = naming(&all, |s| !within(s, &["traci"]), &wire);
    assert!(found.is_empty(), "TraCI's wire format outside traci:\n  {}", found.join("\n  "));
    assert!(source(&all, "traci/connection").code.contains("TcpStream"), "the check sees the socket where it is");
}

/// SUMO runs under TraCI only in `episode` and the benchmarks (the only users of `traci`
/// outside it), and the SUMO binaries are named only where a process is started: the TraCI
/// launcher, the world-run builder (plain runs of the world), netconvert's `road::build`, the
/// benchmarks, and `episode::run`, which picks `sumo` or `sumo-gui` for the launcher.
#[test]
fn sumo_is_driven_and_started_only_in_known_places() {
    let all = all_sources();
    let mut found = naming(&all, |s| !within(s, &["traci", "episode", "bench"]), &["crate::traci"]);
    let starters = ["tools", "traci/launcher", "traffic/world_run", "road/build", "episode/run", "bench"];
    found.extend(naming(&all, |s| !within(s, &starters), &["sumo_binary", "sumo_command", "netconvert_binary"]));
    assert!(found.is_empty(), "SUMO driven or started elsewhere:\n  {}", found.join("\n  "));
    assert!(source(&all, "traffic/world_run").code.contains("sumo_command"), "the check sees the world-run builder start SUMO");
}

/// `dynamics`, `mpc` and `metrics` do no IO, and `model` only to load a file: none of them
/// names the file system, processes, the environment, the network or the console, and of
/// `tools` they use only the pure hash, `model` also the ONNX Runtime library's path and a
/// file's content hash.
#[test]
fn dynamics_mpc_and_metrics_do_no_io_and_model_only_loads() {
    let all = all_sources();
    let pure = ["dynamics", "mpc", "metrics"];
    let io = ["std::fs", "std::io", "std::net", "std::process", "std::env", "print!", "println!", "dbg!", "tools::{"];
    let mut found = naming(&all, |s| within(s, &pure) || within(s, &["model"]), &io);
    for s in all.iter().filter(|s| within(s, &pure) || within(s, &["model"])) {
        let allowed: &[&str] = if within(s, &["model"]) { &["fnv1a64", "onnxruntime_library", "file_fnv1a_hex"] } else { &["fnv1a64"] };
        found.extend(after(&s.code, "tools::").filter(|t| !allowed.contains(t)).map(|t| format!("{}: uses `tools::{t}`", s.file.display())));
    }
    assert!(found.is_empty(), "IO in a module that does none:\n  {}", found.join("\n  "));
    assert!(after(&source(&all, "model/onnx").code, "tools::").any(|t| t == "file_fnv1a_hex"), "the check sees the model's load");
}

/// Shipped files are found from the project root, never through the build-time crate path:
/// no code of `src/` outside its test modules names `CARGO_MANIFEST_DIR`.
#[test]
fn no_code_finds_files_through_the_build_time_crate_path() {
    let found = naming(&all_sources(), |_| true, &["CARGO_MANIFEST_DIR"]);
    assert!(found.is_empty(), "the build-time crate path in shipped code:\n  {}", found.join("\n  "));
}

/// Every planner (the MPC, PAS, NS, the fallback) and the physics model take lanes from the
/// scene's lane table (`Lanes` and the `Scene` lane queries), never from a lane width, a local
/// map's lane offsets or the literal US-101 width; the scene has no lane width of its own.
#[test]
fn the_planners_take_lanes_from_the_lane_table() {
    let all = all_sources();
    let found = naming(&all, |s| within(s, &["mpc", "planner", "model/physics"]), &["road.lane_width", ".lane_width_m()", "3.66", ".maps["]);
    assert!(found.is_empty(), "lanes from a width or a local map in a planner:\n  {}", found.join("\n  "));
    assert!(!source(&all, "scene").code.contains("pub lane_width_m"), "the scene's road facts hold the lane table, no lane width");
    assert!(source(&all, "mpc/problem").code.contains("lanes.index_of"), "the check sees the lane table's use");
    assert!(source(&all, "planner/pas").code.contains("lane_centre_beside"), "the check sees the scene's lane queries");
}

/// One desired-speed rule (issue 28): the planners and the MPC's targets take the ego's desired
/// speed from `RoadFacts::desired_speed_mps`, never from the speed limit directly (the MPC's
/// speed bound, `speed_limit_factor` times the limit, is a bound, not a desire), and the Python
/// environments ask Rust for it instead of capping a setting themselves.
#[test]
fn the_desired_speed_is_decided_by_one_function() {
    let all = all_sources();
    let mut found = naming(&all, |s| within(s, &["planner"]), &["speed_limit_mps"]);
    for s in all.iter().filter(|s| within(s, &["mpc"])) {
        for line in s.code.lines().filter(|l| l.contains("speed_limit_mps") && !l.contains("speed_limit_factor")) {
            found.push(format!("{}: `{}`", s.file.display(), line.trim()));
        }
    }
    let python = Path::new(env!("CARGO_MANIFEST_DIR")).join("python/mpcformer");
    for f in ["env.py", "vector.py"] {
        let text = std::fs::read_to_string(python.join(f)).unwrap();
        if text.contains("speed_limit_mps") {
            found.push(format!("python/mpcformer/{f}: names `speed_limit_mps`"));
        }
        assert!(text.contains("desired_speed_with"), "python/mpcformer/{f} asks Rust for the desired speed");
    }
    assert!(found.is_empty(), "the desired speed decided outside `RoadFacts::desired_speed_mps`:\n  {}", found.join("\n  "));
    for (module, call) in [("planner/pas", "desired_speed_mps("), ("planner/ns", "desired_speed_mps("), ("mpc/problem", "desired_speed_mps(")] {
        assert!(source(&all, module).code.contains(call), "the check sees {module} use the rule");
    }
}

/// One hash and one random source: FNV-1a's offset basis appears only in `tools`, SplitMix64's
/// increment only in `rng`, and no random-number crate is a dependency.
#[test]
fn one_hash_and_one_random_source() {
    let all = all_sources();
    let mut found = Vec::new();
    for (constant, home) in [("cbf29ce484222325", "tools"), ("9e3779b97f4a7c15", "rng")] {
        let with: Vec<String> =
            all.iter().filter(|s| s.code.to_lowercase().replace('_', "").contains(constant)).map(|s| s.module.join("/")).collect();
        if with != [home] {
            found.push(format!("0x{constant} in {with:?}, not only in {home}"));
        }
    }
    let manifest = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("Cargo.toml")).unwrap();
    let deps = manifest.split("\n[dependencies]\n").nth(1).expect("Cargo.toml has [dependencies]").split("\n[").next().unwrap();
    found.extend(
        deps.lines().filter_map(|l| l.split('=').next()).map(str::trim).filter(|name| name.contains("rand")).map(|n| format!("dependency `{n}`")),
    );
    assert!(found.is_empty(), "a second hash or random source:\n  {}", found.join("\n  "));
}
