"""A non-editable wheel install (maturin build, then pip into a fresh venv outside the project):
the package imports, finds no scenario on its own and says to set MPCFORMER_ROOT; with it set,
it makes the environment and runs it on real SUMO."""

from __future__ import annotations

import os
import subprocess
import sys
import sysconfig
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

PROBE = """
import sys
import mpcformer
assert "{venv}" in mpcformer.__file__, mpcformer.__file__
try:
    mpcformer.OffRampEnv(case="case4", warm_states=None)
except FileNotFoundError as e:
    print("ERROR:", e)
    sys.exit(0)
import gymnasium as gym, numpy as np
env = gym.make("mpcformer/OffRamp-v0", case="case4", warm_states=None)
obs, info = env.reset(seed=1)
obs, r, term, trunc, info = env.step(np.zeros(2, dtype=np.float32))
print("OK", obs.shape, info["case"], env.spec.max_episode_steps)
env.close()
"""


def run(cmd: list[str], **kw) -> subprocess.CompletedProcess:
    r = subprocess.run(cmd, capture_output=True, text=True, **kw)
    assert r.returncode == 0, f"{' '.join(cmd)}:\n{r.stdout[-2000:]}\n{r.stderr[-4000:]}"
    return r


def test_a_wheel_installed_into_a_fresh_venv_finds_its_scenario_or_says_how(tmp_path):
    bin_dir = Path(sys.executable).parent
    maturin = bin_dir / "maturin"
    assert maturin.is_file(), f"maturin is not in {bin_dir} (scripts/setup installs it)"
    env = {k: v for k, v in os.environ.items() if k not in ("MPCFORMER_ROOT", "MPCFORMER_SCENARIO", "PYTHONPATH")}
    env["PATH"] = f"{bin_dir}{os.pathsep}{env.get('PATH', '')}"
    run([str(maturin), "build", "--release", "--quiet", "-o", str(tmp_path / "dist")], cwd=ROOT / "python", env=env)
    wheel = next((tmp_path / "dist").glob("mpcformer-*.whl"))
    venv = tmp_path / "venv"
    run([sys.executable, "-m", "venv", str(venv)])
    py = venv / "bin" / "python"
    # The wheel's dependencies (gymnasium, numpy) from this environment, so nothing is downloaded.
    site = run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]).stdout.strip()
    Path(site, "deps-from-test.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    run([str(py), "-m", "pip", "install", "--quiet", "--no-deps", "--no-index", "--force-reinstall", str(wheel)], env=env)
    probe = PROBE.format(venv=str(venv))
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    r = run([str(py), "-c", probe], cwd=outside, env=env)
    assert r.stdout.startswith("ERROR:") and "MPCFORMER_ROOT" in r.stdout, r.stdout
    r = run([str(py), "-c", probe], cwd=outside, env=env | {"MPCFORMER_ROOT": str(ROOT)})
    assert r.stdout.strip() == "OK (29,) case4 450", r.stdout + r.stderr
