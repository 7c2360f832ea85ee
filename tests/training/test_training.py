"""Loss, schedule and the training loop: checkpoints, exact resume, NaN stop, corrupt samples."""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import pytest
import torch
import yaml

import fadnet_nas
from fadnet_nas import SpecError
from fadnet_nas.data import CorruptSampleError, SyntheticConfig, build_dataset
from fadnet_nas.errors import TrainingError
from fadnet_nas.training.losses import multiscale_loss, pool_ground_truth
from fadnet_nas.training.schedule import PAPER_WEIGHTS, SUPERNET_LR, SYNTHETIC_LR, dump_schedule, load_schedule, sceneflow_schedule
from fadnet_nas.training.trainer import TrainConfig, Trainer

from ..helpers import ROOT, run_cli


def test_shortened_schedule_compresses_the_lr_decay():
    short = load_schedule("synthetic").with_length(steps=20)
    assert [r.steps for r in short.rounds] == [20] * 4
    # 200 steps halved every 100 -> 20 steps halved every 10; the 900-step round every 300 -> every 7
    assert [r.lr_decay_every for r in short.rounds] == [10, 10, 10, 7]
    assert short.rounds[0].lr_at(0, 9) == SYNTHETIC_LR and short.rounds[0].lr_at(0, 10) == SYNTHETIC_LR / 2
    epochs = sceneflow_schedule().with_length(epochs=2)
    assert [r.lr_decay_every for r in epochs.rounds] == [1, 1, 1, 1]


def test_a_supernet_trains_the_synthetic_schedule_at_its_own_rate():
    from fadnet_nas.supernet.store import SupernetSettings

    single, supernet = load_schedule("synthetic"), load_schedule(SupernetSettings.schedule)
    assert [r.lr for r in single.rounds] == [SYNTHETIC_LR] * 4 and [r.lr for r in supernet.rounds] == [SUPERNET_LR] * 4
    assert SUPERNET_LR < SYNTHETIC_LR and supernet.name == "synthetic-supernet" != single.name
    # everything but the rate (and the name) is the synthetic schedule's
    strip = [dataclasses.replace(r, lr=0.0) for r in single.rounds], [dataclasses.replace(r, lr=0.0) for r in supernet.rounds]
    assert strip[0] == strip[1]
    assert dataclasses.replace(single, rounds=(), name="") == dataclasses.replace(supernet, rounds=(), name="")


def test_paper_schedule_and_yaml_round_trip(tmp_path):
    schedule = sceneflow_schedule()
    assert [r.epochs for r in schedule.rounds] == [20, 20, 20, 30]
    assert schedule.rounds[3].weights == (1.0, 0, 0, 0, 0, 0, 0) and schedule.rounds[0].weights == PAPER_WEIGHTS[0]
    assert schedule.rounds[0].lr_at(9, 0) == 1e-4 and schedule.rounds[0].lr_at(10, 0) == 5e-5
    dump_schedule(schedule, tmp_path / "s.yaml")
    assert load_schedule(str(tmp_path / "s.yaml")).rounds == schedule.rounds


@pytest.mark.parametrize("rounds,message", [
    ([{"weights": [1, 0, 0], "epochs": 2}], "rounds[0].weights: expected 7"),
    ([{"weights": [1, 0, 0, 0, 0, 0, 0]}], "rounds[0]: give exactly one of epochs or steps"),
    ([{"weights": [1, 0, 0, 0, 0, 0, 0], "steps": 0}], "rounds[0].steps: must be >= 1, got 0"),
    ([{"weights": [1, 0, 0, 0, 0, 0, 0], "steps": 5, "momentum": 1}], "rounds[0].momentum: unknown key"),
])
def test_bad_schedules_name_file_and_key(tmp_path, rounds, message):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump({"rounds": rounds}))
    with pytest.raises(SpecError, match=rf"^{path}: " + message.replace("[", r"\[").replace("]", r"\]")):
        load_schedule(str(path))


def test_ground_truth_pooling_is_masked_and_keeps_pixel_units():
    gt = torch.tensor([[[[4.0, 8.0], [0.0, 0.0]]]])
    valid = gt > 0
    pooled, ok = pool_ground_truth(gt, valid, 2)
    assert pooled.item() == 6.0 and ok.item()  # mean of the valid pixels, not (4+8+0+0)/4


def test_loss_counts_only_valid_pixels_below_max_disp():
    gt = torch.full((1, 1, 4, 4), 10.0)
    gt[..., 0, 0] = 500.0  # beyond max_disp: ignored
    valid = torch.ones_like(gt, dtype=torch.bool)
    outputs = [gt.clone()] + [torch.full((1, 1, 4 // 2**s, 4 // 2**s), 10.0) for s in range(1, 3)]
    weights = (1.0, 0.0, 0.0)
    assert multiscale_loss(outputs, gt, valid, weights, 192).item() == 0.0
    outputs[0] = outputs[0] + 3.0  # smooth L1 of an error of 3 is 2.5
    assert multiscale_loss(outputs, gt, valid, weights, 192).item() == pytest.approx(2.5)


def _tiny_spec_file(tmp_path: Path) -> Path:
    spec = fadnet_nas.variant("fadnet-t").replace(name="tiny", encoder_ratio=1, decoder_ratio=1)
    path = tmp_path / "tiny.yaml"
    fadnet_nas.dump_spec(spec, path)
    return path


TRAIN_ARGS = ["--steps", "6", "--height", "64", "--width", "128", "--batch-size", "2", "--val-samples", "2", "--no-progress",
              "--data", "synthetic:16", "--device", "cpu"]


def _train(spec: Path, out: Path, *extra: str) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen([sys.executable, "-m", "fadnet_nas.train", "--spec", str(spec), "--out", str(out), *TRAIN_ARGS, *extra],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _weights(path: Path) -> dict[str, torch.Tensor]:
    return torch.load(path, weights_only=False)["state_dict"]


def test_train_evaluate_predict_on_the_written_checkpoint(tmp_path):
    spec = _tiny_spec_file(tmp_path)
    result = run_cli("fadnet_nas.train", "--spec", str(spec), "--out", str(tmp_path / "run"), *TRAIN_ARGS)
    assert result.returncode == 0, result.stderr
    run = tmp_path / "run"
    assert {"last.pth", "final.pth", "metrics.csv", "curve.csv", "learning_curve.png", "summary.json",
            "schedule.yaml"} <= {p.name for p in run.iterdir()}
    assert "the constant guess" in result.stdout  # every epoch line says whether the model beats it
    curve = list(csv.DictReader((run / "curve.csv").open()))
    assert [int(r["global_step"]) for r in curve] == list(range(1, 25))  # 24 steps: a point every step
    assert cv2.imread(str(run / "learning_curve.png")).shape[1] > 400
    summary = json.loads((run / "summary.json").read_text())
    assert [r["round"] for r in summary["rounds"]] == [1, 2, 3, 4] and summary["global_steps"] == 24
    assert "round  steps train loss" in result.stdout
    assert len((run / "metrics.csv").read_text().splitlines()) == 5  # header + one epoch per round

    again = run_cli("fadnet_nas.train", "--spec", str(spec), "--out", str(run), *TRAIN_ARGS)
    assert again.returncode == 2 and "already holds a run; pass --resume" in again.stderr

    evaluated = run_cli("fadnet_nas.evaluate", "--spec", str(spec), "--weights", str(run / "final.pth"),
                        "--data", "synthetic:3", "--synthetic-size", "64x128", "--json")
    assert evaluated.returncode == 0, evaluated.stderr
    scores = json.loads(evaluated.stdout)[0]
    assert scores["headline"]["metric"] == "epe" and scores["all"]["num_images"] == 3 and scores["all"]["epe"] > 0

    preview = run_cli("fadnet_nas.data", "preview", "--out", str(tmp_path / "pairs"), "--count", "1", "--height", "70", "--width", "130")
    assert preview.returncode == 0, preview.stderr
    left, right = sorted((tmp_path / "pairs").glob("0000_l*.png"))[0], sorted((tmp_path / "pairs").glob("0000_r*.png"))[0]
    predicted = run_cli("fadnet_nas.predict", "--spec", str(spec), "--weights", str(run / "final.pth"), str(left), str(right),
                        "-o", str(tmp_path / "d.png"), "--pfm", str(tmp_path / "d.pfm"))
    assert predicted.returncode == 0, predicted.stderr
    disparity = fadnet_nas.data.read_pfm(tmp_path / "d.pfm")
    assert disparity.shape == (70, 130) and (tmp_path / "d.png").stat().st_size > 0

    wrong = run_cli("fadnet_nas.evaluate", "--spec", "fadnet-t", "--weights", str(run / "final.pth"))
    assert wrong.returncode == 2 and wrong.stderr.count("\n") == 1 and "does not fit spec 'fadnet-t'" in wrong.stderr


@pytest.mark.parametrize("how", [signal.SIGKILL, signal.SIGINT])
def test_a_killed_run_resumes_exactly(tmp_path, how):
    spec = _tiny_spec_file(tmp_path)
    reference = _train(spec, tmp_path / "uninterrupted")
    assert reference.wait(timeout=300) == 0, reference.stderr.read()

    interrupted = _train(spec, tmp_path / "killed")
    checkpoint = tmp_path / "killed" / "last.pth"
    deadline = time.time() + 300
    while not checkpoint.exists() and interrupted.poll() is None and time.time() < deadline:
        time.sleep(0.02)
    interrupted.send_signal(how)
    code = interrupted.wait(timeout=120)
    if code == 0:
        pytest.skip("the run finished before it could be interrupted")
    assert code == (130 if how == signal.SIGINT else -signal.SIGKILL)
    if how == signal.SIGINT:
        assert "checkpoint saved" in interrupted.stderr.read()
    position = torch.load(checkpoint, weights_only=False)["position"]
    assert position["global_step"] < 24

    resumed = run_cli("fadnet_nas.train", "--spec", str(spec), "--out", str(tmp_path / "killed"), *TRAIN_ARGS, "--resume")
    assert resumed.returncode == 0, resumed.stderr
    expected, got = _weights(tmp_path / "uninterrupted" / "final.pth"), _weights(tmp_path / "killed" / "final.pth")
    for name, tensor in expected.items():
        assert torch.equal(tensor, got[name]), name


def _trainer(tmp_path: Path, train_data, steps: int = 3) -> Trainer:
    spec = fadnet_nas.variant("fadnet-t").replace(name="tiny", encoder_ratio=1, decoder_ratio=1)
    schedule = load_schedule("synthetic").with_length(steps=steps)
    config = TrainConfig(spec=spec, schedule=schedule, out_dir=tmp_path / "run", batch_size=2, crop_size=(64, 128),
                         val_samples=None, progress=False)
    return Trainer(config, train_data, None)


def test_a_non_finite_loss_stops_and_keeps_the_last_good_checkpoint(tmp_path):
    data = build_dataset("synthetic:8", "train", synthetic=SyntheticConfig(64, 128))
    trainer = _trainer(tmp_path, data)

    def poison(t: Trainer) -> None:
        if t.position.round == 1:
            with torch.no_grad():
                t.network.cunet.pred_flow0.weight.fill_(float("nan"))

    with pytest.raises(TrainingError, match="non-finite loss .* at round 2, epoch 1, step 1; stopped, the last good checkpoint is"):
        trainer.run(on_epoch_end=poison)
    saved = torch.load(tmp_path / "run" / "last.pth", weights_only=False)
    assert saved["position"]["round"] == 1
    assert all(torch.isfinite(v).all() for v in saved["state_dict"].values() if v.is_floating_point())


class _SomeCorrupt(torch.utils.data.Dataset):
    def __init__(self, base):
        self.base = base

    def __len__(self):
        return len(self.base)

    def __getitem__(self, index):
        if index == 3:
            raise CorruptSampleError("/data/pair3/left.png: cannot read image", "/data/pair3/left.png")
        return self.base[index]


def test_corrupt_samples_are_skipped_and_counted(tmp_path):
    data = _SomeCorrupt(build_dataset("synthetic:8", "train", synthetic=SyntheticConfig(64, 128)))
    trainer = _trainer(tmp_path, data, steps=4)  # 4 steps x 2 samples = every sample once per round
    trainer.run()
    assert len(trainer.skipped) == 4 and all("pair3" in s for s in trainer.skipped)
    assert trainer.finish()["skipped_corrupt_samples"] == 4


def test_two_process_ddp_ends_with_identical_weights(tmp_path):
    # a rank that hangs after its last line (the Gloo teardown deadlock _leave_process_group avoids) times out here
    spec = _tiny_spec_file(tmp_path)
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    result = subprocess.run(
        [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_port", str(29500 + os.getpid() % 1000),
         "-m", "fadnet_nas.train", "--spec", str(spec), "--out", str(tmp_path / "ddp"), "--steps", "2", "--size", "64x128",
         "--batch-size", "1", "--val-samples", "1", "--no-progress", "--data", "synthetic:8", "--device", "cpu"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    summary = json.loads((tmp_path / "ddp" / "summary.json").read_text())
    assert len(summary["rank_weight_checksums"]) == 2 and summary["ranks_identical"]
    assert "ranks hold identical weights: yes" in result.stdout


def test_initial_weights_depend_on_the_seed_only(tmp_path):
    # regression: search proxies trained in one process started from different weights
    data = build_dataset("synthetic:8", "train", synthetic=SyntheticConfig(64, 128))
    first = _trainer(tmp_path, data).network.state_dict()
    torch.rand(1000)  # whatever else consumed random numbers in between
    second = _trainer(tmp_path, data).network.state_dict()
    assert all(torch.equal(first[k], second[k]) for k in first)


def test_the_synthetic_schedule_keeps_its_shape_when_scaled_for_the_proxy():
    from fadnet_nas.training.schedule import scaled_schedule, synthetic_schedule

    full = synthetic_schedule()
    assert tuple(r.weights for r in full.rounds) == PAPER_WEIGHTS
    assert [r.steps for r in full.rounds] == [200, 200, 200, 900]
    proxy = scaled_schedule(full, 260)
    assert [r.steps for r in proxy.rounds] == [35, 35, 35, 156]
    # the learning rate is halved in the middle of rounds 1-3 and at each third of round 4, scaled or not
    for schedule in (full, proxy):
        for r, parts in zip(schedule.rounds, (2, 2, 2, 3)):
            every = r.lr_decay_every
            assert abs(every - r.steps / parts) <= 1
            assert r.lr_at(0, every - 1) == r.lr and r.lr_at(0, every) == r.lr * r.lr_decay
        last = schedule.rounds[3]
        assert last.lr_at(0, last.steps - 2) == last.lr * last.lr_decay**2
    # the moving average's horizon (1 / (1 - ema) steps) scales with the run: 100 of 1500 steps, 17 of 260
    assert full.ema == 0.99 and proxy.ema == pytest.approx(1 - 0.01 * 1500 / 260)
    assert [r.steps for r in scaled_schedule(full, 4).rounds] == [1, 1, 1, 2]  # every round at least one step
    with pytest.raises(ValueError, match="step-based"):
        scaled_schedule(sceneflow_schedule(), 100)


def test_a_warm_up_ramps_the_first_steps_of_a_round():
    schedule = load_schedule("synthetic")
    r = dataclasses.replace(schedule.rounds[0], warmup=4)
    assert [round(r.lr_at(0, s) / r.lr, 2) for s in range(6)] == [0.2, 0.4, 0.6, 0.8, 1.0, 1.0]


def test_a_moving_average_of_the_weights_is_validated_saved_and_resumed(tmp_path):
    schedule = load_schedule("synthetic")
    dump_schedule(schedule, tmp_path / "s.yaml")
    assert load_schedule(str(tmp_path / "s.yaml")).ema == 0.99
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump({"optimizer": {"ema": 1.5}, "rounds": [
        {"weights": [1, 0, 0, 0, 0, 0, 0], "steps": 2}]}))
    with pytest.raises(SpecError, match=r"bad.yaml: optimizer.ema: must be <= 0.999999, got 1.5"):
        load_schedule(str(tmp_path / "bad.yaml"))

    data = build_dataset("synthetic:8", "train", synthetic=SyntheticConfig(64, 128))
    trainer = _trainer(tmp_path, data, steps=2)
    # scaled to 2 steps a round, the synthetic schedule's horizon of 100 of 900 steps is under one step
    assert trainer.config.schedule.ema == 0.0
    config = dataclasses.replace(trainer.config, schedule=dataclasses.replace(trainer.config.schedule, ema=0.9))
    trainer = Trainer(config, data, None)
    trainer.run()
    trainer.finish()
    final, last = _weights(tmp_path / "run" / "final.pth"), torch.load(tmp_path / "run" / "last.pth", weights_only=False)
    averaged = {k.removeprefix("module."): v for k, v in last["ema"].items() if k.startswith("module.")}
    assert all(torch.equal(final[k], averaged[k]) for k in final)
    moved = [k for k in final if final[k].is_floating_point() and not torch.equal(final[k], last["state_dict"][k])]
    assert len(moved) > len(final) // 2  # the average lags the last step's weights
    without = dataclasses.replace(schedule.with_length(steps=2), ema=None)
    plain = Trainer(dataclasses.replace(trainer.config, schedule=without, out_dir=tmp_path / "plain"), data, None)
    assert plain.average is None and plain.final_network is plain.network
    with pytest.warns(DeprecationWarning, match="use Trainer.final_network"):  # the names of before issue 30
        assert plain.evaluated is plain.final_network
    with pytest.warns(DeprecationWarning, match="use Trainer.validation_network"):
        assert plain.validation_model() is plain.network
