"""Issue 27, probe 9, against real SUMO: when one environment's SUMO dies, the native vector
environment ends that environment's episode alone (an error in its info, a fresh SUMO at its
autoreset) and the healthy environment's episode goes on unchanged; SIGTERM to a Python process
using the environments removes their temporary folders and kills their SUMOs."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np

import mpcformer

ACTIONS = np.array([[0.3, 0.0]] * 5 + [[0.0, -0.9]] * 10, dtype=np.float32)


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return not stat.rsplit(")", 1)[1].strip().startswith("Z")


def test_a_dead_sumo_ends_only_its_own_episode_and_that_environment_recovers(tmp_path):
    warm = str(tmp_path / "warm")
    v = mpcformer.OffRampVectorEnv(2, warm_states=warm, seed_pool=[3])
    single = mpcformer.OffRampEnv(case="case4", warm_states=warm)
    try:
        obs, _ = v.reset(options={"cases": ["case2", "case4"], "seeds": [21, 22]})
        assert np.array_equal(obs[1], single.reset(seed=22)[0])
        for k in range(5):
            a = ACTIONS[k]
            obs, _, term, trunc, _ = v.step(np.stack([a, a]))
            o1, *_ = single.step(a)
            assert np.array_equal(obs[1], o1) and not (term.any() or trunc.any())
        dead = v.sumo_pids[0]
        os.kill(dead, signal.SIGKILL)
        a = ACTIONS[5]
        obs, rewards, term, trunc, infos = v.step(np.stack([a, a]))
        # Environment 0's episode ended with its SUMO, named; environment 1 stepped on.
        assert trunc[0] and not term[0] and rewards[0] == 0.0
        assert infos["_error"].tolist() == [True, False]
        assert "environment 0" in infos["error"][0]
        assert infos["_final_info"][0] and infos["final_info"][0]["error"] == infos["error"][0]
        assert infos["final_info"][0]["seed"] == 21
        assert not (term[1] or trunc[1])
        o1, r1, *_ = single.step(a)
        assert np.array_equal(obs[1], o1) and rewards[1] == r1
        # Environment 0 was reset on a fresh SUMO (from the seed pool), both go on.
        assert v.sumo_pids[0] not in (None, dead) and not _alive(dead)
        for k in range(6, 12):
            a = ACTIONS[k]
            obs, rewards, term, trunc, infos = v.step(np.stack([a, a]))
            assert "error" not in infos
            o1, r1, te1, tr1, _ = single.step(a)
            if te1 or tr1:
                break
            assert np.array_equal(obs[1], o1) and rewards[1] == r1
    finally:
        v.close()
        single.close()


def test_sigterm_removes_the_temporary_folders_and_kills_the_sumos(tmp_path):
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    package = str(Path(mpcformer.__file__).resolve().parents[1])
    script = textwrap.dedent("""
        import sys
        import numpy as np
        import mpcformer
        v = mpcformer.OffRampVectorEnv(2, warm_states=None, seed_pool=[1])
        v.reset(seed=0)
        v.wait_prepared()
        # The environments' SUMOs and their standbys' (prefetch).
        print(" ".join(str(p) for p in v.sumo_pids + v.standby_sumo_pids), flush=True)
        while True:
            v.step(np.zeros((2, 2)))
    """)
    env = dict(os.environ, TMPDIR=str(tmp), PYTHONPATH=os.pathsep.join([package, os.environ.get("PYTHONPATH", "")]))
    p = subprocess.Popen([sys.executable, "-c", script], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = p.stdout.readline()
        assert line, p.stderr.read()
        pids = [int(x) for x in line.split()]
        assert len(set(pids)) == 4 and all(_alive(x) for x in pids)
        assert any(tmp.iterdir()), "the environments' folders are in TMPDIR"
        p.send_signal(signal.SIGTERM)
        code = p.wait(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
    assert code == -signal.SIGTERM, (code, p.stderr.read())
    t0 = time.time()
    while any(_alive(x) for x in pids) and time.time() - t0 < 5:
        time.sleep(0.05)
    assert not any(_alive(x) for x in pids)
    assert list(tmp.iterdir()) == [], "no temporary folder left behind"
