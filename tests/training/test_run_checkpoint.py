"""``last.pth``'s format 1 stays readable: the keys the trainer writes, and a checkpoint spelled out key by key resumes."""

from __future__ import annotations

import dataclasses

import pytest
import torch

import fadnet_nas
from fadnet_nas.data import SyntheticConfig, build_dataset
from fadnet_nas.supernet.slicing import Supernet
from fadnet_nas.supernet.training import Sandwich, SupernetTrainer
from fadnet_nas.training import TrainConfig, Trainer
from fadnet_nas.training.run_checkpoint import FORMAT
from fadnet_nas.training.schedule import load_schedule
from fadnet_nas.training.state import rng_state

SPEC = fadnet_nas.variant("fadnet-t").replace(name="tiny", encoder_ratio=1, decoder_ratio=1)
#: the keys of a format-1 ``last.pth``, in the order the trainer has written them since the format began
FORMAT_1 = ["format", "state_dict", "optimizer", "scaler", "ema", "position", "rng", "spec", "schedule", "history",
            "curve", "curve_window", "summaries", "skipped", "init"]


def _data():
    return build_dataset("synthetic:8", "train", synthetic=SyntheticConfig(64, 128))


def _config(out, schedule=None) -> TrainConfig:
    return TrainConfig(spec=SPEC, schedule=schedule or load_schedule("synthetic").with_length(steps=3), out_dir=out,
                       batch_size=2, crop_size=(64, 128), val_samples=None, progress=False, report=False)


def _saved(trainer: Trainer) -> dict:
    trainer.out.mkdir(parents=True, exist_ok=True)
    trainer.save()
    return torch.load(trainer.checkpoint_path, weights_only=True)


def test_last_pth_holds_the_format_1_keys_in_their_order(tmp_path):
    state = _saved(Trainer(_config(tmp_path / "average"), _data(), None))
    assert FORMAT == "fadnet_nas.train/1" and state["format"] == FORMAT
    assert list(state) == FORMAT_1
    assert list(state["position"]) == ["round", "epoch", "step", "global_step"]
    without = dataclasses.replace(load_schedule("synthetic").with_length(steps=3), ema=None)
    assert list(_saved(Trainer(_config(tmp_path / "plain", without), _data(), None))) == [k for k in FORMAT_1 if k != "ema"]
    base = SPEC.replace(name="base", encoder_ratio=2, decoder_ratio=2)
    config = dataclasses.replace(_config(tmp_path / "supernet"), spec=Supernet(base, [(1, 1), (2, 2)]).spec)
    supernet = _saved(SupernetTrainer(config, _data(), None, base, [(1, 1), (2, 2)], Sandwich(random_subnets=0)))
    assert list(supernet) == FORMAT_1[:-1] + ["supernet", "init"]  # a subclass's entries come just before init


def test_a_format_1_last_pth_spelled_out_key_by_key_resumes_exactly(tmp_path):
    reference = Trainer(_config(tmp_path / "reference"), _data(), None)
    reference.run()
    expected = {k: v.clone() for k, v in reference.network.state_dict().items()}

    stopped = Trainer(_config(tmp_path / "run"), _data(), None)

    def stop_after_round_2(trainer: Trainer) -> None:
        if trainer.position.global_step == 6:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        stopped.run(on_epoch_end=stop_after_round_2)
    # what the trainer of format 1 wrote, spelled out here rather than taken from the code that writes it now
    p, log = stopped.position, stopped.metrics
    torch.save({
        "format": "fadnet_nas.train/1",
        "state_dict": stopped.network.state_dict(),
        "optimizer": stopped.optimizer.state_dict(),
        "scaler": stopped.scaler.state_dict(),
        "ema": stopped.average.state_dict(),
        "position": {"round": p.round, "epoch": p.epoch, "step": p.step, "global_step": p.global_step},
        "rng": rng_state(),
        "spec": SPEC.to_dict(),
        "schedule": stopped.config.schedule.to_dict(),
        "history": log.history,
        "curve": log.curve,
        "curve_window": log.curve_window,
        "summaries": [dataclasses.asdict(s) for s in log.summaries],
        "skipped": [],
        "init": None,
    }, tmp_path / "run" / "last.pth")

    resumed = Trainer(_config(tmp_path / "run"), _data(), None)
    resumed.resume()
    assert resumed.position.global_step == 6 and len(resumed.metrics.summaries) == 2
    resumed.run()
    got = resumed.network.state_dict()
    assert all(torch.equal(expected[k], got[k]) for k in expected)
    untimed = [[{k: None if v != v else v for k, v in row.items() if k != "time"} for row in t.metrics.history]
               for t in (reference, resumed)]  # (NaN, where there is no validation, as None: NaN != NaN)
    assert untimed[0] == untimed[1]

