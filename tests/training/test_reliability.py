"""Training under hostile conditions: two Ctrl-C at the worst moment, a full disk, NaN weights, bad files."""

from __future__ import annotations

import csv
import dataclasses
import errno
import math

import pytest
import torch
import yaml

import fadnet_nas
from fadnet_nas.data import EvalTransform, SyntheticConfig, build_dataset
from fadnet_nas.errors import DataError, OutputError, SpecError, TrainingError
from fadnet_nas.training import run_checkpoint
from fadnet_nas.training.schedule import load_schedule
from fadnet_nas.training.trainer import TrainConfig, Trainer

from ..helpers import run_cli, stop_after_updates

SPEC = fadnet_nas.variant("fadnet-t").replace(name="tiny", encoder_ratio=1, decoder_ratio=1)


def _data():
    return build_dataset("synthetic:8", "train", synthetic=SyntheticConfig(64, 128))


def _trainer(out, steps: int = 3, val=None) -> Trainer:
    config = TrainConfig(spec=SPEC, schedule=load_schedule("synthetic").with_length(steps=steps), out_dir=out,
                         batch_size=2, crop_size=(64, 128), val_samples=2 if val is not None else None, progress=False,
                         report=False)
    return Trainer(config, _data(), val)


def _final_weights(trainer: Trainer) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in trainer.network.state_dict().items()}


def test_two_ctrl_c_inside_an_update_still_resume_exactly(tmp_path):
    reference = _trainer(tmp_path / "reference")
    reference.run()
    expected = _final_weights(reference)

    trainer = _trainer(tmp_path / "run")
    step = trainer.optimizer.step
    answers = []

    def interrupted_step(*args, **kwargs):  # two SIGINTs arrive in the middle of the 5th update
        result = step(*args, **kwargs)
        if trainer.position.global_step == 4:
            answers.extend([trainer.request_stop(), trainer.request_stop()])
        return result

    trainer.optimizer.step = interrupted_step
    with pytest.raises(KeyboardInterrupt):
        trainer.run()
    assert answers == [False, False]  # neither request broke into the update
    saved = torch.load(tmp_path / "run" / "last.pth", weights_only=True)
    assert saved["position"]["global_step"] == 5  # the update and the position moved together
    assert trainer.request_stop() is True  # outside an update a second request stops at once

    resumed = _trainer(tmp_path / "run")
    resumed.resume()
    resumed.run()
    got = _final_weights(resumed)
    for name, tensor in expected.items():
        assert torch.equal(tensor, got[name]), name


def test_a_full_disk_is_one_line_and_resume_never_repeats_a_metrics_row(tmp_path, monkeypatch):
    reference = _trainer(tmp_path / "reference")
    reference.run()
    expected_rows = list(csv.DictReader((tmp_path / "reference" / "metrics.csv").open()))

    real_save, calls = run_checkpoint.atomic_save, []

    def full_disk_on_the_third_save(path, write):
        calls.append(path)
        if len(calls) == 3:
            raise OutputError(f"{path.parent}: cannot write {path.name} (No space left on device)")
        real_save(path, write)

    monkeypatch.setattr(run_checkpoint, "atomic_save", full_disk_on_the_third_save)
    trainer = _trainer(tmp_path / "run")
    with pytest.raises(OutputError, match="No space left on device"):
        trainer.run()
    monkeypatch.undo()
    resumed = _trainer(tmp_path / "run")
    resumed.resume()
    resumed.run()
    rows = list(csv.DictReader((tmp_path / "run" / "metrics.csv").open()))
    assert [(r["round"], r["epoch"]) for r in rows] == [(r["round"], r["epoch"]) for r in expected_rows]


def test_a_failed_write_leaves_no_temp_file_and_a_killed_one_is_cleaned_up(tmp_path, monkeypatch):
    run = tmp_path / "run"
    run.mkdir()
    stale = run / ".last.pth.k1ll3d.tmp"
    stale.write_bytes(b"half a checkpoint")
    _trainer(run, steps=1).run()
    assert not stale.exists()
    assert not list(run.glob(".*.tmp"))

    def no_space(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr("os.fsync", no_space)
    with pytest.raises(OutputError, match=rf"^{run}: cannot write metrics.csv \(No space left on device\)$"):
        fadnet_nas.files.atomic_write_text(run / "metrics.csv", "x")
    assert not list(run.glob(".*.tmp"))


@pytest.mark.parametrize("when, message", [
    (4, "non-finite loss .* at round 2, epoch 1, step 2"),  # mid-round: the next step's loss
    (6, "non-finite weights after 6 steps .*not saved, the last good checkpoint is"),  # the update before a save
])
def test_weights_that_turn_non_finite_stop_the_run_before_anything_is_saved(tmp_path, when, message):
    trainer = _trainer(tmp_path / "run")
    step = trainer.optimizer.step

    def diverging_step(*args, **kwargs):
        result = step(*args, **kwargs)
        if trainer.position.global_step + 1 == when:
            with torch.no_grad():
                trainer.network.cunet.pred_flow0.weight.fill_(float("inf"))
        return result

    trainer.optimizer.step = diverging_step
    with pytest.raises(TrainingError, match=message):
        trainer.run()
    saved = torch.load(tmp_path / "run" / "last.pth", weights_only=True)
    assert saved["position"]["round"] == 1 and not (tmp_path / "run" / "final.pth").exists()
    assert all(torch.isfinite(v).all() for v in saved["state_dict"].values() if v.is_floating_point())


class _NoValidPixels(torch.utils.data.Dataset):
    def __init__(self):
        self.base = build_dataset("synthetic:2", "val", EvalTransform(), synthetic=SyntheticConfig(64, 128))

    def __len__(self):
        return len(self.base)

    def __getitem__(self, index):
        item = dict(self.base[index])
        item["valid"] = torch.zeros_like(item["valid"])
        item["nonocc"] = torch.zeros_like(item["nonocc"])
        return item


def test_a_validation_epe_that_is_not_finite_stops_the_run(tmp_path):
    trainer = _trainer(tmp_path / "run", steps=1, val=_NoValidPixels())
    with pytest.raises(TrainingError, match="no validation pixel has valid ground truth at round 1"):
        trainer.run()


class _Unreadable(torch.utils.data.Dataset):
    """Validation data whose image cannot be read (as a truncated PNG would be)."""

    def __init__(self, folder):
        self.base = build_dataset("synthetic:2", "val", EvalTransform(), synthetic=SyntheticConfig(64, 128))
        self.folder = folder

    def __len__(self):
        return len(self.base)

    def __getitem__(self, index):
        raise DataError(f"{self.folder / 'left.png'}: cannot read the image")


@pytest.mark.parametrize("curve", [True, False], ids=["curve-point", "end-of-epoch"])
def test_validation_data_that_fails_keeps_the_training_so_far(tmp_path, curve):
    reference = _trainer(tmp_path / "reference")  # the same run without validation, which never changes the training
    reference.run()
    expected = _final_weights(reference)

    trainer = _trainer(tmp_path / "run", val=_Unreadable(tmp_path))
    if not curve:  # no learning curve: the first read of the validation data is the epoch's validation
        trainer.config = dataclasses.replace(trainer.config, curve_every=0)
    with pytest.raises(DataError) as raised:
        trainer.run()
    assert str(raised.value) == (f"{tmp_path / 'left.png'}: cannot read the image; stopped, the training so far is "
                                 f"saved in {tmp_path / 'run' / 'last.pth'} (resuming the run goes on from there)")
    saved = torch.load(tmp_path / "run" / "last.pth", weights_only=True)
    assert saved["position"]["global_step"] == trainer.position.global_step > 0  # every update made is kept

    resumed = _trainer(tmp_path / "run")  # the data fixed (here: no validation), the run goes on from there
    resumed.resume()
    resumed.run()
    got = _final_weights(resumed)
    for name, tensor in expected.items():
        assert torch.equal(tensor, got[name]), name


def test_a_stop_before_the_first_checkpoint_names_none(tmp_path):
    trainer = _trainer(tmp_path / "run")
    with torch.no_grad():
        trainer.network.cunet.pred_flow0.weight.fill_(float("nan"))
    with pytest.raises(TrainingError, match=r"non-finite loss .* at round 1, epoch 1, step 1; stopped, no checkpoint "
                                            r"was saved yet$"):
        trainer.run()
    assert not (tmp_path / "run" / "last.pth").exists()


def test_our_checkpoints_load_without_unpickling_code(tmp_path):
    trainer = _trainer(tmp_path / "run", steps=1)
    trainer.run()
    trainer.finish()
    for name in ("last.pth", "final.pth"):
        torch.load(tmp_path / "run" / name, weights_only=True)


def test_resuming_from_a_final_checkpoint_says_what_it_is(tmp_path):
    trainer = _trainer(tmp_path / "run", steps=1)
    trainer.run()
    trainer.finish()
    (tmp_path / "copy").mkdir()
    (tmp_path / "copy" / "last.pth").write_bytes((tmp_path / "run" / "final.pth").read_bytes())
    with pytest.raises(TrainingError, match="is not a resumable checkpoint .*a final.pth holds weights only"):
        _trainer(tmp_path / "copy").resume()


@pytest.mark.parametrize("optimizer, rounds, message", [
    ({}, [{"weights": [1, 0, 0, 0, 0, 0, 0], "steps": 2, "lr": float("inf")}], "rounds[0].lr: expected a finite number"),
    ({"betas": [2, 3]}, [{"weights": [1, 0, 0, 0, 0, 0, 0], "steps": 2}], "optimizer.betas[0]: must be <= 0.999999"),
    ({"weight_decay": "heavy"}, [{"weights": [1, 0, 0, 0, 0, 0, 0], "steps": 2}],
     "optimizer.weight_decay: expected a finite number, got 'heavy'"),
])
def test_schedules_that_cannot_train_are_refused(tmp_path, optimizer, rounds, message):
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump({"optimizer": optimizer, "rounds": rounds}))
    with pytest.raises(SpecError) as info:
        load_schedule(str(path))
    assert str(info.value).startswith(f"{path}: ") and message in str(info.value)


def _tiny_spec_file(tmp_path, name: str):
    path = tmp_path / "spec.yaml"
    fadnet_nas.dump_spec(SPEC.replace(name=name), path)
    return path


def test_a_spec_name_cannot_climb_out_of_runs(tmp_path):
    spec = _tiny_spec_file(tmp_path, "../../w/run")
    work = tmp_path / "work"
    work.mkdir()
    result = run_cli("fadnet_nas.train", "--spec", str(spec), "--steps", "1", "--height", "64", "--width", "128",
                     "--batch-size", "1", "--val-samples", "0", "--data", "synthetic:2", "--device", "cpu",
                     "--no-progress", cwd=work)
    assert result.returncode == 0, result.stderr
    assert (work / "runs" / "w-run" / "final.pth").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["spec.yaml", "work"]


@pytest.mark.parametrize("args, message", [
    (["--out", "FILE"], "--out {tmp}/FILE: exists and is not a folder"),
    (["--data", "synthetic:99999999999999999999"], "synthetic takes no path, only an optional sample count"),
    (["--out", "FILE/run"], "--out {tmp}/FILE/run: cannot create the folder"),  # (under a file: not even root can)
])
def test_bad_outputs_and_data_fail_in_one_line_before_training(tmp_path, args, message):
    (tmp_path / "FILE").write_text("not a folder")
    args = [a.replace("FILE", str(tmp_path / "FILE")) for a in args]
    result = run_cli("fadnet_nas.train", "--spec", "fadnet-t", "--device", "cpu", *args, cwd=tmp_path)
    assert result.returncode != 0 and "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message.format(tmp=tmp_path) in lines[0], result.stderr


def test_a_resumed_run_draws_the_same_learning_curve(tmp_path):
    val = build_dataset("synthetic:2", "val", EvalTransform(), synthetic=SyntheticConfig(64, 128))

    def trainer(out):
        t = _trainer(out, val=val)
        t.config.curve_every, t.config.curve_samples = 2, 2
        return t

    reference = trainer(tmp_path / "reference")
    reference.run()
    interrupted = trainer(tmp_path / "run")
    stop_after_updates(interrupted, 7)
    with pytest.raises(KeyboardInterrupt):
        interrupted.run()
    resumed = trainer(tmp_path / "run")
    resumed.resume()
    resumed.run()

    def points(t):
        return [(p["global_step"], p["round"], p["train_epe"], p["val_epe"]) for p in t.metrics.curve]

    assert [p[0] for p in points(reference)] == [2, 4, 6, 8, 10, 12]
    assert points(resumed) == points(reference)
    rows = list(csv.DictReader((tmp_path / "run" / "curve.csv").open()))
    assert [int(r["global_step"]) for r in rows] == [2, 4, 6, 8, 10, 12]
    assert (tmp_path / "run" / "learning_curve.png").stat().st_size > 0


def test_the_learning_curve_scores_no_more_pairs_than_validation(tmp_path):
    val = build_dataset("synthetic:3", "val", EvalTransform(), synthetic=SyntheticConfig(64, 128))
    trainer = _trainer(tmp_path / "run", steps=1, val=val)  # val_samples=2 of the 3 pairs
    trainer.config.curve_every = 1  # curve_samples stays at its default, 16
    trainer.run()
    assert len(trainer._curve_data) == 2
    assert len(trainer.metrics.curve) == 4 and all(math.isfinite(p["val_epe"]) for p in trainer.metrics.curve)


@pytest.mark.parametrize(("args", "amp"), [((), "auto"), (("--amp", "on"), "on"), (("--amp", "off"), "off"), (("--no-amp",), "off")])
def test_train_amp_option_and_its_deprecated_flag(args, amp, capsys):
    from fadnet_nas.train import build_parser

    parsed = build_parser().parse_args(["--spec", "fadnet-t", *args])
    assert parsed.amp == amp
    warning = capsys.readouterr().err
    assert ("--no-amp is deprecated; use --amp off" in warning) == ("--no-amp" in args)


@pytest.mark.parametrize("reset", [True, False])
def test_a_round_starts_with_a_fresh_optimizer_state_when_the_schedule_says_so(tmp_path, reset):
    trainer = _trainer(tmp_path / "run", steps=2)
    trainer.config.schedule = dataclasses.replace(trainer.config.schedule, reset_each_round=reset)
    trainer.run()
    # four rounds of two updates: Adam's step count holds the last round's two, or all eight
    steps = {int(state["step"]) for state in trainer.optimizer.state.values()}
    assert steps == ({2} if reset else {8})


def test_a_run_stopped_at_a_round_boundary_resumes_exactly_with_the_reset(tmp_path):
    def trainer(out):
        t = _trainer(out, steps=3)
        t.config.schedule = dataclasses.replace(t.config.schedule, reset_each_round=True)
        return t

    reference = trainer(tmp_path / "reference")
    reference.run()
    interrupted = trainer(tmp_path / "run")
    stop_after_updates(interrupted, 3)  # the last update of round 1: round 2 (and its reset) is next
    with pytest.raises(KeyboardInterrupt):
        interrupted.run()
    assert torch.load(tmp_path / "run" / "last.pth", weights_only=True)["position"]["global_step"] == 3
    resumed = trainer(tmp_path / "run")
    resumed.resume()
    resumed.run()
    got = resumed.network.state_dict()
    for name, tensor in _final_weights(reference).items():
        assert torch.equal(tensor, got[name]), name


def test_a_schedule_file_round_trips_the_reset(tmp_path):
    from fadnet_nas.training.schedule import dump_schedule

    schedule = dataclasses.replace(load_schedule("synthetic"), reset_each_round=True)
    dump_schedule(schedule, tmp_path / "s.yaml")
    assert load_schedule(str(tmp_path / "s.yaml")).reset_each_round is True
    assert "reset_each_round" in (tmp_path / "s.yaml").read_text()
    with pytest.raises(SpecError, match="reset_each_round"):
        text = (tmp_path / "s.yaml").read_text().replace("reset_each_round: true", "reset_each_round: 3")
        (tmp_path / "bad.yaml").write_text(text)
        load_schedule(str(tmp_path / "bad.yaml"))
