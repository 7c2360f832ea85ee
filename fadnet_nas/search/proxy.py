"""The accuracy proxy: the four-round schedule scaled down to a few hundred steps, then validation EPE.

Every candidate is trained from the same seed on the same batches (the trainer's batches are a
function of seed, round and step), so the proxy EPE is a deterministic function of the spec:
that is what makes caching by content hash sound. No checkpoints are written.
"""

from __future__ import annotations

from dataclasses import dataclass

from torch import nn

from ..data import train_and_val
from ..deploy.runtime import Runtime, prepare
from ..evaluation import constant_guess, evaluate
from ..spec import Spec
from ..training import TrainConfig, Trainer, load_schedule
from ..training.schedule import scaled_schedule


@dataclass(frozen=True)
class ProxyConfig:
    """How candidates are trained for the proxy (defaults: the ``python -m fadnet_nas.search`` ones)."""

    #: steps in all: the synthetic schedule scaled to them in its own proportions (21/21/21/96). As short
    #: as a 10-minute CPU search allows; too short to learn matching (benchmarks/bench_learning_curves.py:
    #: FADNet-T needs about 500 steps at 128x256, and learns nothing in 600 at 64x128): see README
    steps: int = 160
    crop: tuple[int, int] = (64, 128)
    batch_size: int = 4
    train_samples: int = 4096  # generated on the fly: every step sees new scenes
    val_samples: int = 16
    data: str = "synthetic"
    schedule: str = "synthetic"
    device: str = "cpu"
    seed: int = 0


def _datasets(config: ProxyConfig):  # noqa: ANN202 - (train, val) torch data sets
    return train_and_val(config.data, config.crop, config.train_samples, config.val_samples, config.seed)


def constant_epe(config: ProxyConfig, max_disp: float = 192.0) -> float:
    """EPE of the best constant guess (the validation set's median disparity) on the proxy's val set.

    A proxy EPE at or above this number means the candidate has not yet learned to match, only
    to predict a typical disparity: its rank among candidates says little. The search prints it
    beside the front.
    """
    _, val = _datasets(config)
    return constant_guess(val, config.data.split(":")[0], max_disp, config.val_samples).epe


def proxy_datasets(config: ProxyConfig):  # noqa: ANN201 - (train, val) torch data sets
    """The (train, val) sets the proxy trains and validates on."""
    return _datasets(config)


def proxy_model(spec: Spec, config: ProxyConfig, train=None, progress: bool = False) -> nn.Module:  # noqa: ANN001
    """``spec`` trained in fp32 for ``config.steps`` steps (the schedule scaled to them), in memory, in eval mode."""
    if train is None:
        train, _ = _datasets(config)
    schedule = load_schedule(config.schedule)
    schedule = scaled_schedule(schedule, config.steps) if schedule.rounds[0].steps else schedule.with_length(steps=config.steps)
    # in memory (no out_dir: nothing written) and by default quiet: the search prints its own table
    train_config = TrainConfig(spec=spec, schedule=schedule, out_dir=None, batch_size=config.batch_size,
                               crop_size=config.crop, device=config.device, seed=config.seed,
                               val_samples=config.val_samples, progress=progress, report=False,
                               data_name=config.data.split(":")[0])
    trainer = Trainer(train_config, train, None)
    trainer.run()
    return trainer.final_network.eval()


def proxy_epe(spec: Spec, config: ProxyConfig, precision: str = "fp32") -> float:
    """Validation EPE of ``spec`` after ``config.steps`` training steps (the schedule scaled to them).

    Training is in fp32; the validation forward runs in ``precision``.

    >>> import fadnet_nas
    >>> proxy_epe(fadnet_nas.variant("fadnet-t"), ProxyConfig(steps=1))  # doctest: +SKIP
    """
    train, val = _datasets(config)
    model = proxy_model(spec, config, train)
    device = next(model.parameters()).device
    if precision != "fp32":
        model = prepare(model, Runtime("eager", precision), device)
    result = evaluate(model, val, config.data.split(":")[0], device, spec.max_disp, max_samples=config.val_samples)
    return float(result.all.epe)
