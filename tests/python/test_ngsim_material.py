"""The NGSIM material scripts: scripts/ngsim_targets on the committed excerpts
(tests/fixtures/shared/ngsim, always) and against the committed targets (where the full material
is), scripts/ngsim_fixtures against the full material, and scripts/get_ngsim's checksums on real
files served from a local folder (no network)."""

import hashlib
import os
import subprocess
import sys
import tomllib
import warnings

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
EXCERPTS = os.path.join(ROOT, "tests", "fixtures", "shared", "ngsim")
FT = 0.3048


def full_ngsim(test, fixture_test):
    """The full NGSIM folder ($MPCFORMER_SHARED/ngsim, else ../shared/ngsim) when it holds the
    macro field, else None after a warning (shown in pytest's summary) that only the excerpt
    test ran."""
    shared = os.environ.get("MPCFORMER_SHARED")
    d = os.path.join(shared, "ngsim") if shared else os.path.join(ROOT, "..", "shared", "ngsim")
    if os.path.exists(os.path.join(d, "us101_macro", "velocity_ftps.txt")):
        return d
    warnings.warn(f"{test}: the full NGSIM material is not in {d}: only the excerpt was checked, by {fixture_test}; scripts/get_ngsim fetches it")
    return None


def script(name, *args):
    return subprocess.run([sys.executable, os.path.join(ROOT, "scripts", name), *args], capture_output=True, text=True, cwd=ROOT)


def sha256(path):
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


def test_ngsim_targets_on_the_excerpts_write_the_targets_file_the_world_reads(tmp_path):
    out = tmp_path / "targets.toml"
    r = script("ngsim_targets", EXCERPTS, "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "us101_subset: 4 vehicles" in r.stdout and "104 rows x 72 columns" in r.stdout, r.stdout
    got = tomllib.loads(out.read_text())
    with open(os.path.join(ROOT, "scenarios", "calibration_targets.toml"), "rb") as f:
        shipped = tomllib.load(f)
    # The same file as the shipped one but for the numbers.
    assert [(m["key"], m["target_source"]) for m in got["measures"]] == [(m["key"], m["target_source"]) for m in shipped["measures"]]
    assert got["macro"] == shipped["macro"]
    assert [lane["ngsim_lane"] for lane in got["lane_densities"]] == [lane["ngsim_lane"] for lane in shipped["lane_densities"]]
    assert all(m["target"] > 0 for m in got["measures"]) and got["field_targets"]["net_gap_congested_median_s"] > 0
    # Lane densities recomputed here from the excerpt: the mean over every cell (veh/ft -> veh/km).
    for lane in got["lane_densities"]:
        with open(os.path.join(EXCERPTS, "us101_lanes", f"NGSIM_US101_Lane{lane['ngsim_lane']}_Density_Data.txt")) as f:
            cells = [float(x) for line in f for x in line.split()]
        assert len(cells) == 112 * 18
        assert abs(lane["target_vpkm"] - sum(cells) / len(cells) * 1000 / FT) < 0.006, lane


def test_ngsim_targets_reproduce_the_committed_targets_from_the_full_material():
    d = full_ngsim("test_ngsim_targets_reproduce_the_committed_targets_from_the_full_material", "test_ngsim_targets_on_the_excerpts_write_the_targets_file_the_world_reads")
    if d is None:
        return
    r = script("ngsim_targets", d, "--check")
    assert r.returncode == 0 and "up to date" in r.stdout, r.stdout + r.stderr


def test_the_excerpts_are_cut_from_the_full_material():
    d = full_ngsim("test_the_excerpts_are_cut_from_the_full_material", "test_ngsim_targets_on_the_excerpts_write_the_targets_file_the_world_reads")
    if d is None:
        return
    r = script("ngsim_fixtures", d, "--check")
    assert r.returncode == 0 and "up to date" in r.stdout, r.stdout + r.stderr
    r = script("get_ngsim", "--verify", "--dest", d)
    assert r.returncode == 0 and "every fetchable file present and checked" in r.stdout, r.stdout


def test_the_scripts_name_what_to_fetch_when_the_material_is_missing(tmp_path):
    for name in ["ngsim_targets", "ngsim_fixtures", "world_boundary", "ngsim_consistency"]:
        r = script(name, str(tmp_path))
        assert r.returncode != 0 and "scripts/get_ngsim" in r.stderr and str(tmp_path) in r.stderr, (name, r.stderr)


def serve_excerpts(base, repo, commit):
    """Lays two real files out as a repository at a commit under `base`: the velocity excerpt as
    one file, the subset excerpt as per-vehicle files (LF); returns the manifest rows."""
    top = base / repo / commit
    (top / "vehicles").mkdir(parents=True)
    velocity = os.path.join(EXCERPTS, "us101_macro", "velocity_ftps.txt")
    (top / "velocity.txt").write_bytes(open(velocity, "rb").read())
    subset = os.path.join(EXCERPTS, "us101_subset", "trajectories.csv")
    lines = open(subset, newline="").read().split("\r\n")[:-1]
    ids = []
    for line in lines[1:]:
        vid = line.split(",", 1)[0]
        if vid not in ids:
            ids.append(vid)
    for vid in ids:
        rows = [line for line in lines[1:] if line.split(",", 1)[0] == vid]
        (top / "vehicles" / f"{vid}.csv").write_text("\n".join([lines[0], *rows]) + "\n")
    size = os.path.getsize
    return [
        ["us101_macro/velocity_ftps.txt", sha256(velocity), str(size(velocity)), "raw", repo, commit, "velocity.txt", ""],
        ["us101_subset/trajectories.csv", sha256(subset), str(size(subset)), "concat-crlf", repo, commit, "vehicles", " ".join(ids)],
    ]


def test_get_ngsim_installs_only_what_matches_its_checksum(tmp_path):
    base = tmp_path / "base"
    rows = serve_excerpts(base, "someone/ngsim-copy", "0123abc")
    manifest = tmp_path / "manifest.tsv"
    manifest.write_text("# test\ntarget\tsha256\tbytes\tkind\trepo\tcommit\tpath\tids\n" + "".join("\t".join(r) + "\n" for r in rows))
    dest = tmp_path / "shared" / "ngsim"
    args = ["--manifest", str(manifest), "--dest", str(dest), "--base-url", base.as_uri()]
    r = script("get_ngsim", *args)
    assert r.returncode == 0 and r.stdout.count("fetched  ") == 2, r.stdout
    for target in ["us101_macro/velocity_ftps.txt", "us101_subset/trajectories.csv"]:
        assert open(dest / target, "rb").read() == open(os.path.join(EXCERPTS, target), "rb").read(), target
    r = script("get_ngsim", "--verify", *args)
    assert r.returncode == 0 and r.stdout.count("ok       ") == 2, r.stdout
    # A local file that changed: --verify names it and fails; a fetch replaces it.
    with open(dest / "us101_macro/velocity_ftps.txt", "a") as f:
        f.write("1.0\n")
    r = script("get_ngsim", "--verify", *args)
    assert r.returncode == 1 and "DIFFERS  us101_macro/velocity_ftps.txt" in r.stdout, r.stdout
    assert script("get_ngsim", *args).returncode == 0 and sha256(dest / "us101_macro/velocity_ftps.txt") == rows[0][1]
    # A source that changed upstream: named with both checksums, nothing installed.
    os.remove(dest / "us101_macro/velocity_ftps.txt")
    with open(base / "someone/ngsim-copy/0123abc/velocity.txt", "a") as f:
        f.write("2.0\n")
    r = script("get_ngsim", *args)
    assert r.returncode == 1 and "FAILED   us101_macro/velocity_ftps.txt" in r.stdout and rows[0][1] in r.stdout, r.stdout
    assert not os.path.exists(dest / "us101_macro/velocity_ftps.txt") and not os.path.exists(dest / "us101_macro/velocity_ftps.txt.tmp")
    # A source that is not there: the URL is named.
    os.remove(base / "someone/ngsim-copy/0123abc/vehicles" / f"{rows[1][7].split()[0]}.csv")
    os.remove(dest / "us101_subset/trajectories.csv")
    r = script("get_ngsim", *args)
    assert r.returncode == 1 and "FAILED   us101_subset/trajectories.csv: fetching file://" in r.stdout, r.stdout
