"""The encoder-decoder's output shapes, structural zeros, bounds and what masks guarantee."""

import pytest
import torch

from scripts.model import export, network


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(1)
    return network.build("tiny", init_gain=1.0).eval()


def run(model, *args):
    with torch.no_grad():
        return model(*args)


@pytest.mark.parametrize("batch,n", [(1, 1), (3, 5), (2, 25)])
def test_output_shapes(model, batch, n):
    outs = run(model, *export.example_inputs(batch, n, seed=2))
    m = model.cfg.modes
    want = [(batch, n, 7, 7, 4, 4), (batch, n, 7, 4, 2), (batch, n, 7, 7, 4, 2), (batch, m, n, 6, 2),
            (batch, m, n, 6, 2), (batch, m)]
    assert [tuple(o.shape) for o in outs] == want
    assert all(o.dtype == torch.float32 for o in outs)


def test_structural_zeros_bounds_and_probabilities(model):
    masked = [(0, 3), (1, 1), (1, 6)]
    C, Be, Bs, mu, sigma, prob = run(model, *export.example_inputs(2, 25, seed=4, masked=masked))
    eye = torch.arange(7)
    assert C[:, :, eye, eye].abs().max() == 0
    assert Bs[:, :, eye, eye].abs().max() == 0
    assert Be[:, :, 0].abs().max() == 0
    assert Bs[:, :, :, 0].abs().max() == 0
    for b, s in masked:
        for t in (C[b, :, s], C[b, :, :, s], Be[b, :, s], Bs[b, :, s], Bs[b, :, :, s]):
            assert t.abs().max() == 0
        assert mu[b, :, :, s - 1].abs().max() == 0
        assert (sigma[b, :, :, s - 1] == 1.0).all()
    # Present pairs have non-trivial entries (the test model's weights are not small).
    assert C[0, :, 1, 0].abs().max() > 1e-3 and Be[0, :, 1].abs().max() > 1e-3 and Bs[0, :, 0, 1].abs().max() > 1e-3
    assert C.abs().max() < model.cfg.c_max and Be.abs().max() < model.cfg.b_max and Bs.abs().max() < model.cfg.b_max
    assert mu[..., 0].abs().max() < model.cfg.mu_a_max and mu[..., 1].abs().max() < model.cfg.mu_steer_max
    assert (sigma[..., 0] > model.cfg.sigma_min[0]).all() and (sigma[..., 1] > model.cfg.sigma_min[1]).all()
    torch.testing.assert_close(prob.sum(1), torch.ones(2), rtol=0, atol=1e-6)
    assert (prob > 0).all()


def test_masked_slot_inputs_cannot_change_any_output(model):
    traj, mp, mask, u = export.example_inputs(2, 25, seed=6, masked=[(0, 2), (1, 5)])
    ref = run(model, traj, mp, mask, u)
    traj2, mp2 = traj.clone(), mp.clone()
    traj2[0, 2] = torch.randn_like(traj2[0, 2]) * 50
    traj2[1, 5] = float("nan")
    mp2[0, 2] = float("inf")
    mp2[1, 5] = torch.randn_like(mp2[1, 5]) * 50
    got = run(model, traj2, mp2, mask, u)
    for a, b in zip(ref, got):
        assert torch.equal(a, b)


def test_invalid_history_steps_cannot_change_any_output(model):
    traj, mp, mask, u = export.example_inputs(1, 10, seed=7)
    traj[0, 4, :6, :] = 0.0  # LRV first seen 14 steps ago
    ref = run(model, traj, mp, mask, u)
    traj2 = traj.clone()
    traj2[0, 4, :6, :5] = torch.randn(6, 5) * 30  # valid flag stays 0
    got = run(model, traj2, mp, mask, u)
    for a, b in zip(ref, got):
        assert torch.equal(a, b)


def test_present_neighbour_changes_outputs(model):
    """Not a vacuous guarantee: a present slot's history does move the outputs."""
    traj, mp, mask, u = export.example_inputs(1, 10, seed=8)
    ref = run(model, traj, mp, mask, u)
    traj2 = traj.clone()
    traj2[0, 1, :, 2] += 5.0  # FV 5 m/s faster
    got = run(model, traj2, mp, mask, u)
    assert (ref[0] - got[0]).abs().max() > 1e-4 and (ref[3] - got[3]).abs().max() > 1e-4


def test_scenes_in_a_batch_are_independent(model):
    traj, mp, mask, u = export.example_inputs(3, 12, seed=9, masked=[(1, 4)])
    full = run(model, traj, mp, mask, u)
    one = run(model, traj[1:2], mp[1:2], mask[1:2], u[1:2])
    for a, b in zip(full, one):
        torch.testing.assert_close(a[1:2], b, rtol=1e-5, atol=1e-6)


def test_shorter_horizon_is_a_prefix(model):
    """C, B for step k do not depend on n; mu, sigma for step k depend only on u_ego[:k+1]."""
    traj, mp, mask, u = export.example_inputs(2, 25, seed=10, masked=[(0, 6)])
    long = run(model, traj, mp, mask, u)
    u_alt = u.clone()
    u_alt[:, 5:] = torch.randn_like(u_alt[:, 5:])
    short = run(model, traj, mp, mask, u_alt[:, :5])
    for a, b in zip(long[:3], short[:3]):
        torch.testing.assert_close(a[:, :5], b, rtol=1e-5, atol=1e-6)
    for a, b in zip(long[3:5], short[3:5]):
        torch.testing.assert_close(a[:, :, :5], b, rtol=1e-5, atol=1e-6)


def test_reactions_depend_on_the_planned_ego_controls(model):
    traj, mp, mask, u = export.example_inputs(1, 25, seed=13)
    ref = run(model, traj, mp, mask, u)
    u2 = u.clone()
    u2[0, :, 0] += 2.0  # ego accelerates harder
    got = run(model, traj, mp, mask, u2)
    assert (ref[3] - got[3]).abs().max() > 1e-4
    assert torch.equal(ref[0], got[0])  # C does not take u_ego (eq. 23)


def test_all_neighbours_masked_is_finite(model):
    masked = [(0, s) for s in range(1, 7)]
    outs = run(model, *export.example_inputs(1, 25, seed=14, masked=masked))
    assert all(torch.isfinite(o).all() for o in outs)
    assert outs[0].abs().max() == 0 and outs[3].abs().max() == 0


def test_pair_order_places_source_in_column():
    pairs = network.ordered_pairs()
    assert len(pairs) == 42 and len(set(pairs)) == 42
    assert pairs[0] == (1, 0)  # row 0 (ego), column 1 (FV): the effect of FV on the ego
    assert all(src != dst for src, dst in pairs)


def test_acceleration_prior_starts_reactions_at_the_present_acceleration():
    """With the head's output at zero (zero output weights) the mean accelerations are the present
    ones decaying as exp(-t/tau); steering means stay zero, absent slots zero, the bound holds."""
    tau = 0.5
    model = network.build("tiny", init_gain=0.0, accel_prior_tau_s=tau).eval()
    traj, mp, mask, u = export.example_inputs(2, 25, seed=8, masked=[(1, 4)])
    traj[0, 1:, -1, 4] = torch.tensor([1.5, -2.0, 0.0, 3.0, -0.5, 40.0])  # the last one beyond the bound
    mu = run(model, traj, mp, mask, u)[3]
    t = (torch.arange(25) + 1.0) * 0.2
    decay = torch.exp(-t / tau)
    for b in range(2):
        for s in range(1, 7):
            got = mu[b, :, :, s - 1, 0]
            if not mask[b, s]:
                assert got.abs().max() == 0
                continue
            a0 = float(traj[b, s, -1, 4])
            if abs(a0) < 0.95 * model.cfg.mu_a_max:
                torch.testing.assert_close(got, (a0 * decay).expand_as(got), rtol=1e-5, atol=1e-5)
            assert got.abs().max() < model.cfg.mu_a_max
    assert mu[..., 1].abs().max() < 1e-6
    without = network.build("tiny", init_gain=0.0).eval()
    assert run(without, traj, mp, mask, u)[3].abs().max() == 0
