"""The supernet under DDP: two processes (gloo, CPU) end with identical weights, and with the one-process run's
weights bit for bit where the maths says they must (issue 28).

On two samples each rank trains on its own, and only the averaged gradients keep the ranks equal. Where every
rank's shard of a step is the same sample (a one-sample data set, crops the size of the image, no colour jitter),
each rank computes the one-process gradient g, and DDP's average (g/2 + g/2) is g exactly in floating point; the
subnets of a step depend on the position only. So the same steps give the one-process weights.
"""

from __future__ import annotations

import torch
import torch.distributed as dist
import torch.multiprocessing as mp

import fadnet_nas
from fadnet_nas.data import SyntheticConfig, build_dataset
from fadnet_nas.supernet import Supernet
from fadnet_nas.supernet.training import Sandwich, SupernetTrainer
from fadnet_nas.training import TrainConfig, load_schedule
from fadnet_nas.training.schedule import scaled_schedule

BASE = fadnet_nas.variant("fadnet-t")
PAIRS = [(1, 1), (2, 1), (1, 2)]
CROP = (64, 128)
STEPS = 2  # (the scaled schedule gives each of its four rounds a step at least)


def _trainer(rank: int, world_size: int, samples: int = 1) -> SupernetTrainer:
    train = build_dataset(f"synthetic:{samples}", "train", synthetic=SyntheticConfig(*CROP))
    config = TrainConfig(spec=Supernet(BASE, PAIRS).spec, schedule=scaled_schedule(load_schedule("synthetic"), STEPS),
                         out_dir=None, batch_size=1, crop_size=CROP, progress=False, report=False, jitter=False,
                         rank=rank, world_size=world_size)
    return SupernetTrainer(config, train, None, BASE, PAIRS, Sandwich(random_subnets=1))


def _rank(rank: int, folder: str) -> None:
    torch.set_num_threads(1)  # the same reduction order as the one-process run
    dist.init_process_group("gloo", init_method=f"file://{folder}/rendezvous", rank=rank, world_size=2)
    try:
        for samples in (2, 1):
            trainer = _trainer(rank, 2, samples)
            shard = [index for index, _ in trainer._loader(0, 0, 1, 0).dataset.items]  # the first step's samples
            trainer.run()
            summary = trainer.finish()
            torch.save({"state_dict": trainer.network.state_dict(), "ranks_identical": summary["ranks_identical"],
                        "steps": trainer.position.global_step, "shard": shard}, f"{folder}/rank{rank}-{samples}.pt")
    finally:
        dist.destroy_process_group()


def test_two_ranks_end_identical_and_equal_to_one_process(tmp_path):
    mp.spawn(_rank, args=(str(tmp_path),), nprocs=2, join=True)
    apart = [torch.load(tmp_path / f"rank{r}-2.pt") for r in range(2)]
    assert apart[0]["shard"] != apart[1]["shard"] and all(r["ranks_identical"] for r in apart)
    for name, value in apart[0]["state_dict"].items():
        assert torch.equal(value, apart[1]["state_dict"][name]), name
    ranks = [torch.load(tmp_path / f"rank{r}-1.pt") for r in range(2)]
    assert all(r["ranks_identical"] for r in ranks)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        alone = _trainer(0, 1)
        initial = {k: v.clone() for k, v in alone.network.state_dict().items()}
        alone.run()
        reference = alone.network.state_dict()
    finally:
        torch.set_num_threads(threads)
    assert ranks[0]["steps"] == ranks[1]["steps"] == alone.position.global_step >= 2
    for name, value in reference.items():
        assert torch.equal(ranks[0]["state_dict"][name], ranks[1]["state_dict"][name]), name
        assert torch.equal(ranks[0]["state_dict"][name], value), name
    assert any(not torch.equal(initial[k], reference[k]) for k in reference)  # it trained
