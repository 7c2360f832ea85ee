"""The four-round training schedule of FADNet++, as a YAML-able object.

Each round has its own multi-scale loss weights (paper Table 5: early rounds spread the
weight over coarse scales, the last trains full resolution only), a length in epochs or
optimizer steps, and a learning-rate policy. The learning rate restarts at ``lr`` at the
start of every round and is multiplied by ``lr_decay`` every ``lr_decay_every`` epochs (or
steps, for step-based rounds) — FADNet++'s SceneFlow policy halves it every 10 epochs.

``ema`` (optional, the decay per optimizer step) keeps an exponential moving average of the
weights and BN statistics beside the trained ones; validation, the learning curve and
``final.pth`` then use the average. The paper has none; the synthetic schedule uses 0.99,
because on batches of 4 the validation EPE of the raw weights swings by ±15 % from one
learning-curve point to the next (``benchmarks/bench_learning_curves.py``).

A schedule file::

    optimizer: {betas: [0.9, 0.999], amsgrad: true, ema: 0.99}
    rounds:
      - {weights: [0.32, 0.16, 0.08, 0.04, 0.02, 0.01, 0.005], epochs: 20, lr: 1.0e-4}
      - ...
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from ..errors import SpecError
from ..files import Fields, atomic_write_text, read_yaml

#: Paper Table 5: loss weights of the seven scales (full resolution first) per round.
PAPER_WEIGHTS = (
    (0.32, 0.16, 0.08, 0.04, 0.02, 0.01, 0.005),
    (0.6, 0.32, 0.08, 0.04, 0.02, 0.01, 0.005),
    (0.8, 0.16, 0.04, 0.02, 0.01, 0.005, 0.0025),
    (1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
)


@dataclass(frozen=True)
class Round:
    """One round: loss weights, a length (epochs or steps) and its learning-rate policy."""

    weights: tuple[float, ...]
    epochs: int | None = None
    steps: int | None = None
    lr: float = 1e-4
    lr_decay: float = 0.5
    lr_decay_every: int = 10
    warmup: int = 0  # steps of linear learning-rate warm-up at the start of the round
    #: weight of the matching loss on RB-NetC's correlation volume (:func:`.losses.matching_loss`; 0: none)
    matching: float = 0.0

    def length(self, steps_per_epoch: int) -> tuple[int, int]:
        """(epochs, steps per epoch) of this round; a step-based round is one epoch long."""
        if self.steps is not None:
            return 1, self.steps
        return int(self.epochs or 0), steps_per_epoch

    def lr_at(self, epoch: int, step: int) -> float:
        """Learning rate at ``epoch`` (0-based, within the round), or at ``step`` for step rounds."""
        position = step if self.steps is not None else epoch
        rate = self.lr * self.lr_decay ** (position // max(self.lr_decay_every, 1))
        if self.warmup and epoch == 0 and step < self.warmup:
            rate *= (step + 1) / (self.warmup + 1)
        return rate


@dataclass(frozen=True)
class Schedule:
    """The rounds in order, plus the optimizer settings (Adam with AMSGrad, as released)."""

    rounds: tuple[Round, ...]
    betas: tuple[float, float] = (0.9, 0.999)
    amsgrad: bool = True
    weight_decay: float = 0.0
    name: str = "custom"
    #: decay per step of the weights' moving average (None: none)
    ema: float | None = None
    #: the average's decay warms up as ``min(ema, (1 + n) / (10 + n))`` at update n (see training.average)
    ema_warmup: bool = False
    #: each round after the first starts with a fresh optimizer state (Adam's moments, AMSGrad's maximum),
    #: as the released code's one run per round, which loads only the previous round's weights
    reset_each_round: bool = False

    def to_dict(self) -> dict[str, Any]:
        optimizer = {"betas": list(self.betas), "amsgrad": self.amsgrad, "weight_decay": self.weight_decay}
        if self.ema is not None:
            optimizer["ema"] = self.ema
            if self.ema_warmup:
                optimizer["ema_warmup"] = True
        if self.reset_each_round:
            optimizer["reset_each_round"] = True
        return {
            "name": self.name,
            "optimizer": optimizer,
            "rounds": [{k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(r).items() if v is not None}
                       for r in self.rounds],
        }

    def with_length(self, epochs: int | None = None, steps: int | None = None) -> Schedule:
        """Every round set to ``epochs`` epochs or ``steps`` steps (for ``--epochs``/``--steps``).

        The learning-rate decay is compressed with the round: a round that halved its rate
        every 150 of 300 steps halves it every 5 of 10 steps, so a short run still ends each
        round at the lower rate instead of stopping mid-way through the first plateau.

        >>> synthetic_schedule().with_length(steps=10).rounds[0].lr_decay_every
        5
        """
        new_length = steps if steps is not None else epochs

        def shortened(r: Round) -> Round:
            old_length = r.steps if r.steps is not None else r.epochs
            every = r.lr_decay_every
            if new_length is not None and old_length:
                every = max(1, round(r.lr_decay_every * new_length / old_length))
            return dataclasses.replace(r, epochs=epochs if steps is None else None, steps=steps, lr_decay_every=every)

        last = self.rounds[-1]
        old = last.steps if last.steps is not None else last.epochs
        factor = new_length / old if (new_length is not None and old and (steps is None) == (last.steps is None)) else 1.0
        return dataclasses.replace(self, rounds=tuple(shortened(r) for r in self.rounds), ema=_scaled_ema(self.ema, factor))


def scaled_schedule(schedule: Schedule, total_steps: int) -> Schedule:
    """``schedule`` (step-based) shortened or stretched to ``total_steps`` in its own proportions.

    Each round keeps its share of the steps (at least one), its learning-rate decay keeps its
    place within the round, and the weights' moving average keeps its horizon in proportion;
    the search's proxy is the synthetic schedule scaled this way.

    >>> [r.steps for r in scaled_schedule(synthetic_schedule(), 260).rounds]
    [35, 35, 35, 156]
    """
    lengths = [r.steps for r in schedule.rounds]
    if None in lengths:
        raise ValueError("only a step-based schedule can be scaled to a number of steps")
    total = sum(lengths)

    def scaled(r: Round) -> Round:
        steps = max(1, round(total_steps * r.steps / total))
        return dataclasses.replace(r, steps=steps, lr_decay_every=max(1, round(r.lr_decay_every * steps / r.steps)),
                                   warmup=round(r.warmup * steps / r.steps))

    return dataclasses.replace(schedule, rounds=tuple(scaled(r) for r in schedule.rounds),
                               ema=_scaled_ema(schedule.ema, total_steps / total))


def _scaled_ema(ema: float | None, factor: float) -> float | None:
    """The decay whose horizon, ``1 / (1 - ema)`` steps, is ``factor`` times as long (at least one step)."""
    if ema is None or factor == 1.0:
        return ema
    return 1.0 - min(1.0, (1.0 - ema) / factor)


def sceneflow_schedule() -> Schedule:
    """The paper's SceneFlow schedule: 20/20/20/30 epochs, lr 1e-4 halved every 10 epochs."""
    epochs = (20, 20, 20, 30)
    return Schedule(tuple(Round(w, epochs=e) for w, e in zip(PAPER_WEIGHTS, epochs)), name="sceneflow")


#: the synthetic schedule's rate: one network's (:func:`synthetic_schedule`) and a supernet's
#: (:func:`synthetic_supernet_schedule`)
SYNTHETIC_LR = 4e-3
SUPERNET_LR = 2e-3


def synthetic_schedule(lr: float = SYNTHETIC_LR, name: str = "synthetic") -> Schedule:
    """The embedded default: the same four rounds, compressed to finish in minutes on a CPU.

    Step-based rounds with a larger learning rate (small models on small crops tolerate it),
    halved once in the middle of rounds 1-3 and twice in round 4 (the paper's three rates in its
    last round), and a moving average of the weights (``ema``) for validation and the weights a
    run ends with. The last round is 4.5 times as long as the others: the first three
    (whose loss weights spread over the coarse scales) teach the network to match, and on the
    embedded data most of the full-resolution accuracy comes in round 4, whose weight is all
    there (``benchmarks/bench_learning_curves.py``). Each round starts with a fresh optimizer state,
    as a round run on its own from the previous round's weights would: Adam's moments and AMSGrad's
    maximum of rounds 1-3, whose loss spreads over the coarse scales, no longer hold back round 4
    (three seeds, ``benchmarks/bench_train_seeds.py``: 0.47x the constant guess against 0.53x).
    The rate, 4e-3 (2e-3 before): with the normalised correlation of the ``*-ncc`` twins, FADNet-T's
    validation is below 0.9x the constant guess by step 300 on three seeds of three at 4e-3, two of three
    at 2e-3 (``benchmarks/bench_train_screens.py``).
    """
    steps = (200, 200, 200, 900)
    decays = (1, 1, 1, 2)  # as the paper's 20/20/20/30 epochs halved every 10: three rates in the last round
    return Schedule(tuple(Round(w, steps=s, lr=lr, lr_decay_every=s // (n + 1))
                          for w, s, n in zip(PAPER_WEIGHTS, steps, decays)), name=name, ema=0.99,
                    ema_warmup=True, reset_each_round=True)


def synthetic_supernet_schedule() -> Schedule:
    """The synthetic schedule at a supernet's rate, 2e-3: a supernet's default (``SupernetSettings.schedule``).

    A sandwich step sums the gradients of three subnets; at the single network's 4e-3 the main job's
    supernet diverged in round 4, just after the optimizer's reset (its training EPE past 900 px), and with
    its gradients clipped to a norm of 250 it learnt nothing; at 2e-3 it learns to match
    (``benchmarks/README.md``, the default run).
    """
    return synthetic_schedule(SUPERNET_LR, "synthetic-supernet")


BUILTIN = {"sceneflow": sceneflow_schedule, "synthetic": synthetic_schedule,
           "synthetic-supernet": synthetic_supernet_schedule}


def schedule_from_dict(data: Any, source: str = "<schedule>") -> Schedule:
    """Build and validate a schedule from parsed YAML; errors name ``source`` and the key."""
    fields = Fields(source, error=SpecError)
    fields.mapping(data, ("name", "optimizer", "rounds"), required=("rounds",), what="a mapping with 'rounds'")
    opt = data.get("optimizer") or {}
    opt_fields = fields.at("optimizer")
    opt_fields.mapping(opt, ("betas", "amsgrad", "weight_decay", "ema", "ema_warmup", "reset_each_round"))
    betas = tuple(opt_fields.sequence("betas", opt.get("betas", (0.9, 0.999)), length=2))
    for i, beta in enumerate(betas):
        opt_fields.number(f"betas[{i}]", beta, minimum=0.0, maximum=0.999999)
    amsgrad = opt_fields.boolean("amsgrad", opt.get("amsgrad", True))
    weight_decay = opt_fields.number("weight_decay", opt.get("weight_decay", 0.0), minimum=0.0)
    ema = opt.get("ema")
    if ema is not None:
        ema = float(opt_fields.number("ema", ema, minimum=0.0, maximum=0.999999))
    ema_warmup = opt_fields.boolean("ema_warmup", opt.get("ema_warmup", False))
    reset_each_round = opt_fields.boolean("reset_each_round", opt.get("reset_each_round", False))
    raw_rounds = data["rounds"]
    if not isinstance(raw_rounds, list) or not raw_rounds:
        raise fields.fail("rounds", "expected a non-empty list")
    rounds = []
    round_keys = [f.name for f in dataclasses.fields(Round)]
    for i, raw in enumerate(raw_rounds):
        where = fields.at(f"rounds[{i}]")
        where.mapping(raw, round_keys)
        weights = raw.get("weights")
        if not isinstance(weights, list) or len(weights) != 7 or not all(
                isinstance(w, (int, float)) and not isinstance(w, bool) and 0 <= w < float("inf") for w in weights):
            raise where.fail("weights", "expected 7 non-negative numbers (full resolution first)")
        if ("epochs" in raw) == ("steps" in raw):
            raise fields.fail(f"rounds[{i}]", "give exactly one of epochs or steps")
        length = {k: where.integer(k, raw[k]) for k in ("epochs", "steps") if k in raw}
        rate = {k: where.number(k, raw[k], positive=True) for k in ("lr", "lr_decay") if k in raw}
        if "matching" in raw:
            rate["matching"] = float(where.number("matching", raw["matching"], minimum=0.0))
        for key in ("lr_decay_every", "warmup"):
            if key in raw:
                rate[key] = where.integer(key, raw[key], minimum=0) if key == "warmup" else where.integer(key, raw[key])
        rounds.append(Round(weights=tuple(float(w) for w in weights), **length, **rate))
    return Schedule(tuple(rounds), betas=(float(betas[0]), float(betas[1])), amsgrad=amsgrad,
                    weight_decay=weight_decay, name=str(data.get("name", Path(source).stem)), ema=ema,
                    ema_warmup=ema_warmup, reset_each_round=reset_each_round)


def load_schedule(name_or_path: str) -> Schedule:
    """A built-in schedule (``sceneflow``, ``synthetic``, ``synthetic-supernet``) or a schedule YAML file."""
    if name_or_path in BUILTIN:
        return BUILTIN[name_or_path]()
    path = Path(name_or_path)
    if not path.is_file() and path.suffix not in (".yaml", ".yml"):
        raise SpecError(f"{name_or_path!r} is neither a file nor a built-in schedule ({', '.join(BUILTIN)})",
                        field="schedule")
    return schedule_from_dict(read_yaml(path, "schedule"), str(path))


def dump_schedule(schedule: Schedule, path: str | Path) -> None:
    atomic_write_text(path, yaml.safe_dump(schedule.to_dict(), sort_keys=False, default_flow_style=None))
