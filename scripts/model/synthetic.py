"""SYNTHETIC tiny datasets, for tests and CI only (never a stand-in for SUMO or NGSIM data).

A straight five-lane road (Frenet = Cartesian), seven vehicles per episode in the slot roles
(ego, FV, RV, LFV, LRV, RFV, RRV), IDM car following, lane keeping, and in some episodes an ego
lane change to the left to which LRV reacts by yielding. Integrated with the nonlinear kinematic
bicycle (eq. 5) at dt = 0.2 s; sliding windows of Th history + N future steps become samples
written in the exact dataset schema of models/README.md (manifest "source": "synthetic").

    python -m scripts.model.synthetic --out out/synthetic --episodes 64 --seed 0
"""

import argparse

import numpy as np

from . import contract as K
from . import dataset

LANE_W = 3.66
NUM_LANES = 5


def _idm(v, v_des, gap, dv_closing, a_max=1.5, b=2.0, s0=2.0, headway=1.4):
    s_star = s0 + np.maximum(0.0, v * headway + v * dv_closing / (2.0 * np.sqrt(a_max * b)))
    return a_max * (1.0 - (v / v_des) ** 4 - (s_star / np.maximum(gap, 0.5)) ** 2)


def simulate(episodes, steps, rng, dt=K.DT):
    """States [steps, E, 7, 4] (s, v, y, psi) and applied accelerations [steps, E, 7]."""
    e = episodes
    lane = rng.integers(1, 4, size=e)  # ego lane 1..3, so left and right lanes exist
    lanes = np.stack([lane, lane, lane, lane + 1, lane + 1, lane - 1, lane - 1], axis=1)
    s_ego = rng.uniform(50, 150, size=e)
    offs = np.stack([np.zeros(e), rng.uniform(20, 40, e), -rng.uniform(20, 40, e), rng.uniform(5, 30, e),
                     -rng.uniform(5, 30, e), rng.uniform(5, 30, e), -rng.uniform(5, 30, e)], axis=1)
    x = np.zeros((e, 7, 4))
    x[:, :, 0] = s_ego[:, None] + offs
    x[:, :, 1] = rng.uniform(12, 25, size=(e, 7))
    x[:, :, 2] = (lanes + 0.5) * LANE_W + rng.normal(0, 0.2, size=(e, 7))
    v_des = rng.uniform(18, 30, size=(e, 7))
    leader = np.array([1, -1, 0, -1, 3, -1, 5])  # who each slot follows (-1: free road)
    change = rng.random(e) < 0.5  # ego changes lane to the left in these episodes
    t_change = rng.integers(10, steps - 10, size=e)
    target = lanes.astype(float)
    noise = np.zeros((e, 7))
    xs, accs = [], []
    for k in range(steps):
        s, v, y, psi = x[..., 0], x[..., 1], x[..., 2], x[..., 3]
        acc = np.zeros((e, 7))
        for i in range(7):
            if leader[i] >= 0:
                j = leader[i]
                acc[:, i] = _idm(v[:, i], v_des[:, i], s[:, j] - s[:, i] - 5.0, v[:, i] - v[:, j])
            else:
                acc[:, i] = _idm(v[:, i], v_des[:, i], np.full(e, 1e3), np.zeros(e))
        # LRV yields to an ego that moves into its lane ahead of it.
        ego_in = (y[:, 0] > (lanes[:, 0] + 0.9) * LANE_W) & (s[:, 0] > s[:, 4])
        yield_acc = _idm(v[:, 4], v_des[:, 4], s[:, 0] - s[:, 4] - 5.0, v[:, 4] - v[:, 0])
        acc[:, 4] = np.where(ego_in, np.minimum(acc[:, 4], yield_acc), acc[:, 4])
        noise = 0.9 * noise + rng.normal(0, 0.15, size=(e, 7))
        acc = np.clip(acc + noise, -6.0, 3.0)
        target[:, 0] = np.where(change & (k >= t_change), lanes[:, 0] + 1, lanes[:, 0])
        y_ref = (target + 0.5) * LANE_W
        psi_ref = np.clip(0.08 * (y_ref - y), -0.08, 0.08)
        steer = np.clip(1.5 * (psi_ref - psi) * K.WHEELBASE / np.maximum(v, 1.0) / dt * 0.3, -0.1, 0.1)
        xs.append(x.copy())
        accs.append(acc)
        beta = np.arctan(K.L_R / K.WHEELBASE * np.tan(steer))
        nx = x.copy()
        nx[..., 0] = s + dt * v * np.cos(psi + beta)
        nx[..., 2] = y + dt * v * np.sin(psi + beta)
        nx[..., 3] = psi + dt * v / K.L_R * np.sin(beta)
        nx[..., 1] = np.maximum(0.0, v + dt * acc)
        x = nx
    return np.array(xs), np.array(accs)


def local_map(s_y):
    """Map features [..., 3, 10, 5] for vehicles at Frenet (s, y) [..., 2] on the synthetic road."""
    y = s_y[..., 1]
    cur = np.clip(np.floor(y / LANE_W), 0, NUM_LANES - 1)
    out = np.zeros(y.shape + (3, 10, 5))
    for li, off in enumerate((0, 1, -1)):
        k = cur + off
        exists = ((k >= 0) & (k < NUM_LANES)).astype(float)
        out[..., li, :, 0] = np.array(K.MAP_WAYPOINTS_AHEAD_M)
        out[..., li, :, 1] = ((k + 0.5) * LANE_W - y)[..., None]
        out[..., li, :, 2] = exists[..., None]
        out[..., li, :, 3] = 200.0 * exists[..., None]
        out[..., li, :, 4] = (exists * (k == 0))[..., None]
    return out


def generate(episodes=32, windows=4, stride=5, horizon=K.HORIZON_STEPS, seed=0, drop_prob=0.2):
    """Arrays of the dataset schema: episodes * windows samples, one track id per episode."""
    rng = np.random.default_rng(seed)
    th = K.HISTORY_STEPS
    steps = th + horizon + (windows - 1) * stride + 1
    states, accs = simulate(episodes, steps, rng)
    samples = {k: [] for k in K.DATASET_ARRAYS}
    for w in range(windows):
        tc = th + w * stride  # current index (>= th so that x_prev = tc - 1 has history)
        hist = states[tc - th + 1:tc + 1]  # [Th, E, 7, 4]
        hacc = accs[tc - th + 1:tc + 1]
        ego_now = states[tc, :, 0, :]
        mask = rng.random((episodes, 7)) >= drop_prob
        mask[:, 0] = True
        traj = np.zeros((episodes, 7, th, 6))
        traj[..., 0] = (hist[..., 0] - ego_now[None, :, None, 0]).transpose(1, 2, 0)
        traj[..., 1] = (hist[..., 2] - ego_now[None, :, None, 2]).transpose(1, 2, 0)
        traj[..., 2] = hist[..., 1].transpose(1, 2, 0)
        traj[..., 3] = hist[..., 3].transpose(1, 2, 0)
        traj[..., 4] = hacc.transpose(1, 2, 0)
        traj[..., 5] = 1.0
        # A few neighbours entered the scene recently: their early history is invalid.
        late = rng.integers(0, th // 2, size=(episodes, 7)) * (rng.random((episodes, 7)) < 0.2)
        late[:, 0] = 0
        invalid = np.arange(th)[None, None, :] < late[..., None]
        traj[invalid] = 0.0
        traj *= mask[:, :, None, None]
        mp = local_map(states[tc][..., [0, 2]]) * mask[:, :, None, None, None]
        x_now = states[tc] * mask[..., None]
        x_prev = states[tc - 1] * mask[..., None]
        fut = states[tc + 1:tc + 1 + horizon].transpose(1, 0, 2, 3) * mask[:, None, :, None]
        x_now = x_now.reshape(episodes, 28).astype(np.float32)
        x_future = fut.reshape(episodes, horizon, 28).astype(np.float32)
        u = dataset.recover_controls_np(x_now, x_future)[:, :, 0, :]
        samples["traj"].append(traj)
        samples["map"].append(mp)
        samples["mask"].append(mask)
        samples["x_now"].append(x_now)
        samples["x_prev"].append(x_prev.reshape(episodes, 28))
        samples["x_future"].append(x_future)
        samples["future_valid"].append(np.repeat(mask[:, None, :], horizon, axis=1))
        samples["u_ego"].append(u)
        samples["track_id"].append(np.arange(episodes, dtype=np.int64) + 1000)
    out = {}
    for name, (dtype, _) in K.DATASET_ARRAYS.items():
        out[name] = np.concatenate(samples[name], axis=0).astype(dtype)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="dataset directory to write")
    ap.add_argument("--episodes", type=int, default=64)
    ap.add_argument("--windows", type=int, default=4, help="samples per episode (sliding windows)")
    ap.add_argument("--horizon", type=int, default=K.HORIZON_STEPS)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    arrays = generate(a.episodes, a.windows, horizon=a.horizon, seed=a.seed)
    dataset.write(a.out, arrays, "synthetic", {"synthetic": True, "note": "synthetic, for tests only"})
    print(f"wrote {arrays['x_now'].shape[0]} synthetic samples to {a.out}")


if __name__ == "__main__":
    main()
