"""Batch helper processes: the same batches to the bit, errors raised where the batch is taken, no hang."""

from __future__ import annotations

import os
import signal
import time

import pytest
import torch
from torch.utils.data import DataLoader, Dataset

import fadnet_nas
from fadnet_nas.cli.flags import command_message
from fadnet_nas.data import SyntheticStereo
from fadnet_nas.data.synthetic import synthetic_stages
from fadnet_nas.errors import TrainingError, UsageError
from fadnet_nas.training import helpers as helpers_module
from fadnet_nas.training.batches import collate_batch, epoch_samples
from fadnet_nas.training.helpers import BatchHelpers, default_helper_count
from fadnet_nas.training.schedule import load_schedule
from fadnet_nas.training.trainer import TrainConfig, Trainer

from ..helpers import run_cli

KEYS = ("left", "right", "disparity", "valid", "nonocc")


def _config(**fields) -> TrainConfig:
    return TrainConfig(spec=fadnet_nas.variant("fadnet-t"), schedule=load_schedule("synthetic").with_length(steps=2),
                       out_dir=None, batch_size=3, crop_size=(64, 128), progress=False, report=False, **fields)


@pytest.fixture
def helpers():
    made = BatchHelpers(2)
    yield made
    made.close()


def test_helpers_make_the_batches_a_data_loader_makes_to_the_bit(helpers):
    data = SyntheticStereo(50, stages=synthetic_stages("default", 64, 128))
    for round_index in (0, 3):  # the easiest scenes and the hardest, with the photometric changes
        samples = epoch_samples(data, _config(), round_index, 0, 5, 1)  # steps 1-4: 12 samples, 3 a batch
        expected = list(DataLoader(samples, batch_size=3, collate_fn=collate_batch))
        got = list(helpers.batches(samples, 3))
        assert len(got) == len(expected) == 4
        for a, b in zip(expected, got):
            assert a["name"] == b["name"] and a["corrupt"] == b["corrupt"] == []
            assert all(a[k].dtype == b[k].dtype and torch.equal(a[k], b[k]) for k in KEYS)
    # a last batch shorter than the others, as a DataLoader gives it
    shorter = list(helpers.batches(samples, 5))
    assert [len(b["name"]) for b in shorter] == [5, 5, 2]


class _Numbers(Dataset):
    """Item i is i; in a helper process, items from ``fail_from`` on raise ``error``; here each item takes ``delay``
    seconds, so the helpers claim some of every batch."""

    def __init__(self, error: str | None = None, fail_from: int = 0, delay: float = 0.05) -> None:
        self.parent, self.error, self.fail_from, self.delay = os.getpid(), error, fail_from, delay

    def __len__(self) -> int:
        return 8

    def __getitem__(self, index: int) -> dict:
        if os.getpid() == self.parent:
            time.sleep(self.delay)
        elif self.error == "local" and index >= self.fail_from:
            local = type("Local", (Exception,), {})  # a class made here cannot be pickled
            raise local(f"odd failure of sample {index}")
        elif self.error is not None and index >= self.fail_from:
            raise ValueError(self.error)
        return {"value": torch.tensor([index]), "name": f"n{index}"}


def test_the_work_is_shared_and_comes_back_in_order(helpers):
    helpers.start_epoch(_Numbers())
    items = helpers.batch([5, 1, 7, 0, 3, 2])
    assert [int(item["value"]) for item in items] == [5, 1, 7, 0, 3, 2]
    assert [item["name"] for item in items] == ["n5", "n1", "n7", "n0", "n3", "n2"]


def test_an_error_in_a_helper_is_raised_where_the_batch_is_taken(helpers):
    helpers.start_epoch(_Numbers("sample 4 is broken"))
    with pytest.raises(ValueError, match="sample 4 is broken"):
        helpers.batch(list(range(8)))
    # the helpers are ready for the next batch
    helpers.start_epoch(_Numbers())
    assert [int(item["value"]) for item in helpers.batch([0, 1, 2, 3])] == [0, 1, 2, 3]


def test_an_error_that_does_not_pickle_comes_back_as_its_message(helpers):
    helpers.start_epoch(_Numbers("local"))
    with pytest.raises(TrainingError, match="a batch helper failed: Local: odd failure of sample"):
        helpers.batch(list(range(8)))


def test_a_helper_that_dies_is_a_clear_error_not_a_hang():
    made = BatchHelpers(1)
    try:
        made.start_epoch(_Numbers())
        process = made._helpers[0][0]
        process.kill()
        process.join()
        with pytest.raises(TrainingError, match=r"^batch helpers: a helper process ended unexpectedly .*; 0 of them") as error:
            made.batch([0, 1, 2, 3])
        assert command_message(error.value).startswith("--batch-helpers: a helper process ended")
    finally:
        made.close()


def test_helpers_ignore_ctrl_c_which_is_the_training_process_s(helpers):
    helpers.start_epoch(_Numbers())
    for process, _ in helpers._helpers:
        os.kill(process.pid, signal.SIGINT)
    time.sleep(0.2)
    assert all(process.is_alive() for process, _ in helpers._helpers)
    assert [int(item["value"]) for item in helpers.batch([0, 1, 2, 3])] == [0, 1, 2, 3]


def test_a_ctrl_c_before_a_helper_has_set_its_handler_does_not_kill_it(monkeypatch):
    """Helpers are started with SIGINT blocked: a Ctrl-C between the fork and the helper's own handler (here made
    long) used to kill it, or to interrupt the fork's clean-up of the interpreter's locks."""
    original = helpers_module._helper_main

    def slow_to_start(*args) -> None:
        time.sleep(0.3)
        original(*args)

    monkeypatch.setattr(helpers_module, "_helper_main", slow_to_start)
    made = BatchHelpers(2)
    try:
        for process, _ in made._helpers:
            os.kill(process.pid, signal.SIGINT)
        made.start_epoch(_Numbers())
        assert [int(item["value"]) for item in made.batch([0, 1, 2, 3])] == [0, 1, 2, 3]
        assert all(process.is_alive() for process, _ in made._helpers)
    finally:
        made.close()


def test_close_ends_the_helpers_and_may_be_called_twice():
    made = BatchHelpers(2)
    processes = [process for process, _ in made._helpers]
    made.close()
    made.close()
    assert not any(process.is_alive() for process in processes)


def test_the_default_count_is_one_fewer_than_the_step_s_threads(monkeypatch):
    monkeypatch.setattr(helpers_module, "available_cores", lambda: 16)
    monkeypatch.setattr(torch, "get_num_threads", lambda: 2)
    assert default_helper_count(batch_size=4, workers=0) == 1
    assert default_helper_count(batch_size=4, workers=2) == 0  # DataLoader workers make the batches instead
    monkeypatch.setattr(torch, "get_num_threads", lambda: 8)
    assert default_helper_count(batch_size=4, workers=0) == 3  # one sample each
    monkeypatch.setattr(helpers_module, "available_cores", lambda: 1)
    assert default_helper_count(batch_size=4, workers=0) == 0


def test_a_run_with_helpers_learns_what_a_run_without_them_learns():
    data = SyntheticStereo(40, stages=synthetic_stages("default", 64, 128))
    weights = []
    for count in (0, 2):
        trainer = Trainer(_config(batch_helpers=count, val_samples=None), data, None)
        assert trainer.batch_helpers == count
        # started before the network exists, so that they do not keep copies of the pages the training writes
        assert (trainer._helpers is not None and trainer._helpers.count) == (count or False)
        trainer.run()
        assert trainer._helpers is None  # ended with the run
        weights.append(trainer.network.state_dict())
    assert all(torch.equal(weights[0][k], weights[1][k]) for k in weights[0])


def test_bad_helper_counts_are_usage_errors(tmp_path):
    data = SyntheticStereo(8, stages=synthetic_stages("default", 64, 128))
    with pytest.raises(UsageError, match="batch helpers: -1 is not a count"):
        Trainer(_config(batch_helpers=-1), data, None)
    with pytest.raises(UsageError, match="batch helpers: 1 helpers need workers=0"):
        Trainer(_config(batch_helpers=1, workers=1), data, None)
    result = run_cli("fadnet_nas.train", "--spec", "fadnet-t", "--batch-helpers", "1", "--workers", "1", "--steps", "1",
                     "--out", str(tmp_path / "run"), cwd=tmp_path)
    assert result.returncode == 2 and "--batch-helpers: 1 helpers need --workers 0" in result.stderr
    assert "Traceback" not in result.stderr and not (tmp_path / "run").exists()


def test_a_supernet_makes_its_batches_in_its_waiting_thread_not_in_helpers():
    from fadnet_nas.supernet.training import SupernetTrainer
    from fadnet_nas.training.trainer import Trainer as Base

    assert Base.helps_batches and not SupernetTrainer.helps_batches
