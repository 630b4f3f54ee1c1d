"""Training through the explicit dynamics on synthetic data: the loss falls, the CLI runs end to end."""

import json
import os

import pytest
import torch

from scripts.model import dataset, network, train


def args_for(data, out, **kw):
    a = train.parser().parse_args(["--data", data, "--out", out, "--preset", "cpu-fast", "--no-progress"])
    for k, v in kw.items():
        setattr(a, k, v)
    return train.resolve(a)


@pytest.mark.parametrize("loss_beta,prior_tau", [(1.0, 0.0), (0.1, 0.0), (1.0, 0.3)])
def test_state_loss_falls_on_tiny_data(synthetic_dir, tmp_path, loss_beta, prior_tau):
    a = args_for(synthetic_dir, str(tmp_path), loss_beta=loss_beta, accel_prior_tau=prior_tau)
    torch.manual_seed(0)
    _, arrays = dataset.load(synthetic_dir)
    data = train.to_tensors(arrays, torch.device("cpu"))
    model = network.build("tiny", accel_prior_tau_s=prior_tau)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    idx = torch.arange(0, 64)
    b = {k: v[idx] for k, v in data.items()}
    _, _, before, _ = train.forward_loss(model, b, a)
    for _ in range(40):
        loss, _, _, _ = train.forward_loss(model, b, a)
        opt.zero_grad()
        loss.backward()
        opt.step()
    _, _, after, _ = train.forward_loss(model, b, a)
    assert after < 0.6 * before, (before, after)


def test_best_of_m_selection_trains_too(synthetic_dir, tmp_path):
    a = args_for(synthetic_dir, str(tmp_path), mode_selection="best-of-m")
    torch.manual_seed(0)
    _, arrays = dataset.load(synthetic_dir)
    data = train.to_tensors(arrays, torch.device("cpu"))
    model = network.build("tiny")
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    b = {k: v[:64] for k, v in data.items()}
    _, _, before, _ = train.forward_loss(model, b, a)
    for _ in range(20):
        loss, _, _, _ = train.forward_loss(model, b, a)
        opt.zero_grad()
        loss.backward()
        opt.step()
    _, _, after, _ = train.forward_loss(model, b, a)
    assert after < before


def test_cli_trains_reports_ade_fde_and_checkpoints(synthetic_dir, tmp_path, capsys):
    out = str(tmp_path / "run")
    train.main(["--data", synthetic_dir, "--out", out, "--preset", "cpu-fast", "--epochs", "2", "--seed", "3",
                "--no-progress"])
    text = capsys.readouterr().out
    assert "epoch 1/2" in text and "epoch 2/2" in text and "ADE" in text and "FDE" in text
    with open(os.path.join(out, "metrics.json")) as f:
        m = json.load(f)
    assert len(m["history"]) == 2 and m["history"][-1]["val_ade"] > 0 and "test" in m
    model, ckpt = train.load_checkpoint(os.path.join(out, "model.pt"))
    assert ckpt["config"]["d_model"] == 16


def test_same_seed_same_numbers(synthetic_dir, tmp_path):
    runs = []
    for i in range(2):
        a = args_for(synthetic_dir, str(tmp_path / f"r{i}"), epochs=1, seed=7)
        _, result = train.train(a, log=lambda m: None)
        runs.append(result["history"][0]["train_loss"])
    assert runs[0] == runs[1]


def test_cli_reports_a_bad_dataset_as_one_clear_error(tmp_path, capsys):
    (tmp_path / "manifest.json").write_text("{}")
    code = train.main(["--data", str(tmp_path), "--out", str(tmp_path / "o"), "--preset", "cpu-fast"])
    assert code == 2
    assert "manifest.json: field 'schema' missing" in capsys.readouterr().err


def test_resume_continues_bit_for_bit(synthetic_dir, tmp_path):
    straight = args_for(synthetic_dir, str(tmp_path / "straight"), epochs=2, seed=4)
    _, whole = train.train(straight, log=lambda m: None)
    first = args_for(synthetic_dir, str(tmp_path / "resumed"), epochs=2, seed=4)
    # An interrupted run: only epoch 1 finished (its last.pt is what a killed run leaves).
    first.epochs = 1
    train.train(first, log=lambda m: None)
    again = args_for(synthetic_dir, str(tmp_path / "resumed"), epochs=2, seed=4, resume=True)
    logs = []
    _, resumed = train.train(again, log=logs.append)
    assert any("resuming" in m for m in logs)
    keys = ("train_loss", "val_ade", "val_fde")
    assert [[h[k] for k in keys] for h in resumed["history"]] == [[h[k] for k in keys] for h in whole["history"]]


def test_resume_refuses_other_settings(synthetic_dir, tmp_path):
    a = args_for(synthetic_dir, str(tmp_path / "r"), epochs=1, seed=4)
    train.train(a, log=lambda m: None)
    b = args_for(synthetic_dir, str(tmp_path / "r"), epochs=1, seed=5, resume=True)
    try:
        train.train(b, log=lambda m: None)
    except SystemExit as e:
        assert "seed" in str(e) and "new --out" in str(e)
    else:
        raise AssertionError("resume with another seed was accepted")


def test_resume_accepts_a_run_saved_before_loss_beta_and_the_prior_existed_only_at_their_defaults(synthetic_dir, tmp_path):
    a = args_for(synthetic_dir, str(tmp_path / "r"), epochs=1, seed=4)
    train.train(a, log=lambda m: None)
    last = tmp_path / "r" / "last.pt"
    state = torch.load(last, weights_only=False)
    del state["train_args"]["loss_beta"]
    del state["train_args"]["accel_prior_tau"]
    torch.save(state, last)
    again = args_for(synthetic_dir, str(tmp_path / "r"), epochs=2, seed=4, resume=True)
    logs = []
    train.train(again, log=logs.append)
    assert any("resuming" in m for m in logs)
    other = args_for(synthetic_dir, str(tmp_path / "r"), epochs=3, seed=4, resume=True, loss_beta=0.1)
    with pytest.raises(SystemExit, match="loss_beta"):
        train.train(other, log=lambda m: None)
    prior = args_for(synthetic_dir, str(tmp_path / "r"), epochs=3, seed=4, resume=True, accel_prior_tau=0.3)
    with pytest.raises(SystemExit, match="accel_prior_tau"):
        train.train(prior, log=lambda m: None)


@pytest.mark.parametrize("tau", ["-0.3", "nan"])
def test_a_negative_or_undefined_prior_time_constant_is_refused(synthetic_dir, tmp_path, tau):
    with pytest.raises(SystemExit, match="accel-prior-tau"):
        train.main(["--data", synthetic_dir, "--out", str(tmp_path), "--preset", "cpu-fast", "--accel-prior-tau", tau])


def test_two_datasets_are_split_and_evaluated_separately(synthetic_dir, tmp_path):
    from scripts.model import synthetic

    other = str(tmp_path / "other")
    dataset.write(other, synthetic.generate(episodes=30, windows=3, seed=9), "synthetic", {"synthetic": True})
    a = args_for(synthetic_dir, str(tmp_path / "mix"), epochs=1, seed=2)
    a.data = [synthetic_dir, other]
    _, result = train.train(a, log=lambda m: None)
    per = result["history"][0]["val_per_dataset"]
    assert len(per) == 2 and all(v["ade"] > 0 for v in per.values())
    assert len(result["test_per_dataset"]) == 2
    mean = sum(v["ade"] for v in per.values()) / 2
    assert abs(result["history"][0]["val_ade"] - mean) < 1e-12


def test_train_every_thins_only_the_training_part(synthetic_dir, tmp_path):
    from scripts.model import synthetic

    other = str(tmp_path / "other")
    dataset.write(other, synthetic.generate(episodes=30, windows=3, seed=9), "synthetic", {"synthetic": True})
    full = train.load_datasets([synthetic_dir, other], 0)
    thin = train.load_datasets([synthetic_dir, other], 0, [3, 1])
    (f0, f1), (t0, t1) = list(full[2].values()), list(thin[2].values())
    assert list(t0[0]) == list(f0[0][::3]) and list(t1[0]) == list(f1[0])
    assert all(list(t[k]) == list(f[k]) for t, f in ((t0, f0), (t1, f1)) for k in (1, 2))
    try:
        train.load_datasets([synthetic_dir, other], 0, [2, 2, 2])
    except SystemExit as e:
        assert "--train-every" in str(e)
    else:
        raise AssertionError("three values for two datasets were accepted")


def test_stop_after_epoch_keeps_the_schedule_and_resumes(synthetic_dir, tmp_path):
    whole = args_for(synthetic_dir, str(tmp_path / "whole"), epochs=2, seed=5, schedule="cosine")
    _, full = train.train(whole, log=lambda m: None)
    cut = args_for(synthetic_dir, str(tmp_path / "cut"), epochs=2, seed=5, schedule="cosine", stop_after_epoch=1)
    _, part = train.train(cut, log=lambda m: None)
    assert len(part["history"]) == 1 and part["history"][0] == {**full["history"][0], "elapsed_s": part["history"][0]["elapsed_s"]}
    rest = args_for(synthetic_dir, str(tmp_path / "cut"), epochs=2, seed=5, schedule="cosine", resume=True)
    _, resumed = train.train(rest, log=lambda m: None)
    assert [h["val_ade"] for h in resumed["history"]] == [h["val_ade"] for h in full["history"]]


def test_a_time_block_dataset_without_validation_time_trains_and_is_left_out_of_the_validation_mean(synthetic_dir, tmp_path):
    """A dataset split by time blocks (the NGSIM datasets' split_rule) whose times fall in training
    and test blocks only (the complete scenes span less than 3 minutes) trains with the others;
    the validation mean is over the datasets that have validation samples."""
    import numpy as np

    from scripts.model import synthetic

    other = str(tmp_path / "blocks")
    arrays = synthetic.generate(episodes=30, windows=3, seed=9)
    rule = {"rule": "time-blocks", "block_s": 30.0, "guard_s": 8.0, "window_before_s": 3.8, "window_after_s": 5.0,
            "pattern": ["train", "train", "train", "test", "test", "train", "train", "validation", "train", "train"]}
    dataset.write(other, arrays, "synthetic", {"synthetic": True, "split_rule": rule})
    s = len(arrays["track_id"])
    # Half the samples mid-way through block 0 (train), half mid-way through block 3 (test).
    times = np.where(np.arange(s) % 2 == 0, 15_000, 3 * 30_000 + 15_000).astype(np.int64)
    np.save(os.path.join(other, "time_ms.npy"), times)
    _, _, splits = train.load_datasets([synthetic_dir, other], 0)
    tr, va, te = splits["blocks (synthetic)"]
    assert len(tr) == (s + 1) // 2 and len(va) == 0 and len(te) == s // 2
    a = args_for(synthetic_dir, str(tmp_path / "mix"), epochs=1, seed=2)
    a.data = [synthetic_dir, other]
    _, result = train.train(a, log=lambda m: None)
    per = result["history"][0]["val_per_dataset"]
    assert list(per) == [f"{os.path.basename(synthetic_dir)} (synthetic)"]
    assert abs(result["history"][0]["val_ade"] - next(iter(per.values()))["ade"]) < 1e-12
    assert len(result["test_per_dataset"]) == 2
