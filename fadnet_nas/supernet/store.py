"""Where trained supernets live and how a search finds one: ``studies/supernets/<hash>/``.

A supernet is identified by the content hash of everything that determines its weights: the
base spec's network, the covered (E, D) pairs, the training data, schedule, length, crop, batch,
seed and sandwich setting. Its folder is a normal run folder (``last.pth``, ``final.pth``,
``metrics.csv``, ``curve.csv``, ``learning_curve.png``) plus ``supernet.json``, written last and
atomically: a folder without it holds an unfinished (resumable) training.

A search that needs pairs up to (E, D) reuses any finished supernet trained the same way whose
widths cover (E, D), the narrowest such one, so a search for another budget or device does not
train again unless it needs wider subnets.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import torch

from ..data import train_and_val
from ..errors import CheckpointError, SpecError, TrainingError, UsageError
from ..files import Fields, atomic_write_text
from ..model.checkpoint import read_checkpoint
from ..spec import SIZE_MULTIPLE, Spec, spec_from_dict
from ..spec.space import MAX_RATIO
from ..spec.spec import MAX_INPUT_SIZE
from ..training import TRAINING_REVISION, TrainConfig, load_schedule
from ..training.schedule import Schedule, scaled_schedule
from .scorer import CachedDataset, SupernetScorer, calibration_batches
from .slicing import Pair, Supernet
from .training import Sandwich, SupernetTrainer

DEFAULT_ROOT = Path("studies") / "supernets"
MANIFEST = "supernet.json"
#: learning-curve points of a supernet's training: each scores the widest subnet on the validation pairs,
#: 2.2 s on an E6/D6 supernet at 128x256 on a 2-core VM, so the trainer's 40 took about 8 % of the training
CURVE_POINTS = 12
#: ``--amp`` of the supernet and search commands -> :attr:`SupernetSettings.amp` (``auto``: see :func:`supernet_amp`)
AMP_CHOICES = {"auto": None, "on": True, "off": False}


def native_bf16_cpu() -> bool:
    """Whether this CPU has bf16 arithmetic of its own (AVX-512 BF16 or AMX) rather than oneDNN's emulation."""
    try:
        return bool(torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported())
    except AttributeError:  # a torch without the probes: take the safe side
        return False


def supernet_amp(choice: str, device: str) -> bool | None:
    """:attr:`SupernetSettings.amp` of ``--amp choice`` for a supernet trained on ``device``.

    ``auto`` is fp16 autocast on CUDA (None), **bf16 autocast on a CPU with bf16 arithmetic of its own** (True)
    and fp32 on any other CPU (None): on an AVX-512 BF16 CPU the main job's supernet trained 1.12x faster a step
    and its front ended at least as accurate over three seeds (``benchmarks/README.md``, "The default run"),
    while emulated bf16 (AVX2) is several times slower than fp32. The choice is resolved here, so a supernet's
    settings (and its hash) say which precision trained it.
    """
    value = AMP_CHOICES[choice]
    if value is None and not str(device).startswith("cuda") and native_bf16_cpu():
        return True
    return value


@dataclass(frozen=True)
class SupernetSettings:
    """How a supernet is trained (and scored): its identity is the hash of these."""

    base: Spec
    pairs: tuple[Pair, ...]
    data: str = "synthetic"
    #: a built-in schedule or a schedule file; the default, the synthetic schedule at a sandwich's stable rate
    schedule: str = "synthetic-supernet"
    #: steps in all, the schedule scaled to them in its own proportions (None: the schedule's own length); the
    #: default 560: the main job's front at 0.73-0.77x the constant guess over three supernet seeds, against
    #: 0.80-0.89x at 450, for about a third more training time (``benchmarks/bench_main_job_seeds.py``)
    steps: int | None = 560
    crop: tuple[int, int] = (128, 256)
    batch_size: int = 4
    train_samples: int = 4096
    val_samples: int = 16
    calibration_batches: int = 4
    seed: int = 0
    sandwich: Sandwich = field(default_factory=Sandwich)
    #: exponent of the width-scaled slices (:class:`~fadnet_nas.supernet.slicing.Supernet`; 0: plain slices)
    input_scaling: float = 0.0
    #: the training code's revision (:data:`~fadnet_nas.training.TRAINING_REVISION`); a manifest without one is 1
    training_revision: int = TRAINING_REVISION
    #: mixed precision of the training (``TrainConfig.amp``): None, fp16 autocast with loss scaling on CUDA and
    #: fp32 on the CPU; True, also bf16 autocast on the CPU; False, fp32 everywhere (the commands' ``--amp auto``
    #: is True on a CPU with bf16 arithmetic of its own: :func:`supernet_amp`). Scoring is fp32 whatever this is.
    amp: bool | None = None
    #: clip the summed gradients of a step to this total norm (``TrainConfig.grad_clip``; None: no clipping)
    grad_clip: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "pairs", tuple(sorted({(int(e), int(d)) for e, d in self.pairs})))
        object.__setattr__(self, "crop", tuple(self.crop))
        if self.grad_clip is not None and not self.grad_clip > 0:
            raise TrainingError(f"a supernet's grad_clip must be > 0 (or None), not {self.grad_clip}")

    def training_key(self) -> dict[str, Any]:
        """Everything but the covered pairs: supernets with equal keys are interchangeable where they overlap."""
        # the schedule by content as well as by name: a built-in schedule that changes retrains its supernets
        return {"training_revision": self.training_revision, "base": self.base.content_hash, "data": self.data, "schedule": self.schedule,
                "schedule_content": self.resolved_schedule().to_dict(), "steps": self.steps,
                "crop": list(self.crop), "batch_size": self.batch_size, "train_samples": self.train_samples,
                "val_samples": self.val_samples, "calibration_batches": self.calibration_batches, "seed": self.seed,
                "sandwich": self.sandwich.to_dict(), "input_scaling": self.input_scaling,
                # only when set, so that the supernets trained before the field existed keep their hashes
                **{k: v for k, v in (("amp", self.amp), ("grad_clip", self.grad_clip)) if v is not None}}

    @property
    def content_hash(self) -> str:
        blob = json.dumps({**self.training_key(), "pairs": [list(p) for p in self.pairs]}, sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]

    @property
    def widest(self) -> Pair:
        return max(e for e, _ in self.pairs), max(d for _, d in self.pairs)

    def resolved_schedule(self) -> Schedule:
        schedule = load_schedule(self.schedule)
        if self.steps is None:
            return schedule
        return scaled_schedule(schedule, self.steps) if schedule.rounds[0].steps else schedule.with_length(steps=self.steps)

    def to_dict(self) -> dict[str, Any]:
        return {**self.training_key(), "base": self.base.to_dict(), "pairs": [list(p) for p in self.pairs],
                "hash": self.content_hash}


def settings_from_dict(data: Any, source: str) -> SupernetSettings:
    """The settings a manifest records, every field checked (a :class:`CheckpointError` naming ``source``, the
    manifest, and the field: ``settings.pairs``, ``settings.crop`` ...)."""
    fields = Fields(source, "settings.", error=CheckpointError)
    if not isinstance(data, dict):
        raise CheckpointError(f"{source}: settings: expected a mapping, got {type(data).__name__}")
    for key in ("base", "pairs", "data", "schedule", "steps", "crop", "batch_size", "train_samples", "val_samples",
                "calibration_batches", "seed", "sandwich"):
        fields.present(data, key)
    try:
        base = spec_from_dict(data["base"], source=f"{source}: settings.base")
    except SpecError as exc:
        raise CheckpointError(str(exc)) from None
    raw_pairs = fields.sequence("pairs", data["pairs"], what="a list of [encoder_ratio, decoder_ratio] pairs")
    if not raw_pairs:
        raise fields.fail("pairs", "covers no (encoder_ratio, decoder_ratio) pair")
    pairs = []
    for i, pair in enumerate(raw_pairs):
        e, d = fields.sequence(f"pairs[{i}]", pair, length=2, what="[encoder_ratio, decoder_ratio]")
        pairs.append((fields.integer(f"pairs[{i}][0]", e, maximum=MAX_RATIO),
                      fields.integer(f"pairs[{i}][1]", d, maximum=MAX_RATIO)))
    crop = tuple(fields.integer(f"crop[{i}]", v, maximum=MAX_INPUT_SIZE)
                 for i, v in enumerate(fields.sequence("crop", data["crop"], length=2, what="[height, width]")))
    if any(v % SIZE_MULTIPLE for v in crop):
        raise fields.fail("crop", f"must be multiples of {SIZE_MULTIPLE}, got {list(crop)}")
    steps = None if data["steps"] is None else fields.integer("steps", data["steps"])
    at = fields.at("sandwich")
    sandwich = at.mapping(data["sandwich"], ("random_subnets", "distill", "warmup", "upper"))
    try:  # written before the sandwich had an upper: full width
        sandwich = Sandwich(**{"upper": "widest", **sandwich})
    except (TrainingError, TypeError) as exc:
        raise fields.fail("sandwich", str(exc)) from None
    grad_clip = data.get("grad_clip")
    amp = data.get("amp")
    if amp is not None:
        fields.boolean("amp", amp)
    return SupernetSettings(
        base=base, pairs=tuple(pairs), data=fields.string("data", data["data"]),
        schedule=fields.string("schedule", data["schedule"]), steps=steps, crop=crop,
        batch_size=fields.integer("batch_size", data["batch_size"]),
        train_samples=fields.integer("train_samples", data["train_samples"]),
        val_samples=fields.integer("val_samples", data["val_samples"]),
        calibration_batches=fields.integer("calibration_batches", data["calibration_batches"], minimum=0),
        seed=fields.integer("seed", data["seed"], minimum=0), sandwich=sandwich,
        training_revision=fields.integer("training_revision", data.get("training_revision", 1)),
        input_scaling=fields.number("input_scaling", data.get("input_scaling", 0.0), minimum=0.0), amp=amp,
        grad_clip=None if grad_clip is None else fields.number("grad_clip", grad_clip, positive=True))


def datasets(settings: SupernetSettings, val_samples: int | None = None):  # noqa: ANN201 - (train, val) torch data sets
    """The training and validation sets of a supernet (generated data: sized by ``crop``); the validation set holds
    ``val_samples`` pairs (default: the settings' own), whose first ones are the same whatever the count."""
    count = settings.val_samples if val_samples is None else val_samples
    return train_and_val(settings.data, settings.crop, settings.train_samples, count, settings.seed)


@dataclass
class TrainedSupernet:
    """A finished supernet on disk: its folder, settings and (loaded lazily) weights."""

    folder: Path
    settings: SupernetSettings
    manifest: dict[str, Any]

    @property
    def content_hash(self) -> str:
        return self.settings.content_hash

    def load(self, device: str = "cpu") -> Supernet:
        state = read_checkpoint(self.folder / "final.pth")
        net = Supernet(self.settings.base, self.settings.pairs, self.settings.input_scaling)
        try:
            net.load_state_dict(state["state_dict"], strict=True)
        except (KeyError, RuntimeError) as exc:
            raise CheckpointError(f"{self.folder / 'final.pth'}: does not hold this supernet's weights "
                                  f"({str(exc).splitlines()[0]})") from None
        for name, tensor in net.state_dict().items():  # every subnet slices these: a NaN would fail every trial
            if tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
                raise CheckpointError(f"{self.folder / 'final.pth'}: state_dict.{name}: holds NaN or infinite values, so "
                                      f"no subnet of this supernet can be scored; delete {self.folder} to train it again")
        return net.to(device).eval()

    def scorer(self, device: str = "cpu", val_samples: int | None = None) -> SupernetScorer:
        """A scorer of this supernet's subnets, validated on its first ``val_samples`` validation pairs (default: the
        :attr:`SupernetSettings.val_samples` its training validated on; a generated pair is the same whatever the count)."""
        s = self.settings
        count = s.val_samples if val_samples is None else val_samples
        if count < 1:
            raise UsageError(f"a supernet's scores need >= 1 validation pair, not {count}")
        net = self.load(device)  # first: broken weights fail before any data is made
        train, val = datasets(s, count)
        calibration = calibration_batches(train, s.crop, s.calibration_batches, s.batch_size, s.seed)
        return SupernetScorer(net, CachedDataset(val), calibration, s.data.split(":")[0], device, count)


def open_trained(folder: str | Path) -> TrainedSupernet:
    """The finished supernet in ``folder`` (a CheckpointError if it is not one)."""
    folder = Path(folder)
    path = folder / MANIFEST
    if not path.is_file():
        raise CheckpointError(f"{folder}: not a finished supernet (no {MANIFEST}; train one with python -m fadnet_nas.supernet)")
    try:
        manifest = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise CheckpointError(f"{path}: not a supernet manifest ({type(exc).__name__}: {exc})") from None
    if not isinstance(manifest, dict) or "settings" not in manifest:
        raise CheckpointError(f"{path}: settings: missing (not a supernet manifest)")
    settings = settings_from_dict(manifest["settings"], str(path))
    return TrainedSupernet(folder, settings, manifest)


def find_supernet(settings: SupernetSettings, root: str | Path = DEFAULT_ROOT) -> TrainedSupernet | None:
    """The narrowest finished supernet under ``root`` trained like ``settings`` whose widths cover its pairs."""
    root = Path(root)
    need_e, need_d = settings.widest
    found = []
    for path in sorted(root.glob(f"*/{MANIFEST}")) if root.is_dir() else []:
        try:
            trained = open_trained(path.parent)
        except CheckpointError:
            continue
        s = trained.settings
        if s.training_key() == settings.training_key() and s.widest[0] >= need_e and s.widest[1] >= need_d:
            found.append(trained)
    return min(found, key=lambda t: (t.settings.widest[0] * t.settings.widest[1], str(t.folder))) if found else None


def train_supernet(settings: SupernetSettings, root: str | Path = DEFAULT_ROOT, device: str = "cpu",
                   progress: bool = True, report: bool = True, workers: int = 0, rank: int = 0, world_size: int = 1,
                   on_trainer: Callable[[SupernetTrainer], None] | None = None) -> TrainedSupernet | None:
    """Train (or resume, or just open) the supernet of ``settings`` in ``root/<hash>``.

    Under DDP (``world_size > 1``) every rank trains its shard of each batch and rank 0 writes;
    ranks other than 0 return None.
    """
    folder = Path(root) / settings.content_hash
    if (folder / MANIFEST).is_file():
        return open_trained(folder)
    if rank != 0 or world_size > 1:
        return _train(settings, folder, device, progress, report, workers, rank, world_size, on_trainer)
    folder.mkdir(parents=True, exist_ok=True)
    # search workers started together train one supernet: the others wait here, then open it
    with open(folder / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if (folder / MANIFEST).is_file():
            return open_trained(folder)
        return _train(settings, folder, device, progress, report, workers, rank, world_size, on_trainer)


def _train(settings: SupernetSettings, folder: Path, device: str, progress: bool, report: bool, workers: int, rank: int,
           world_size: int, on_trainer: Callable[[SupernetTrainer], None] | None) -> TrainedSupernet | None:
    train, val = datasets(settings)
    widest = Supernet(settings.base, settings.pairs).spec
    config = TrainConfig(spec=widest, schedule=settings.resolved_schedule(), out_dir=folder,
                         batch_size=settings.batch_size, crop_size=settings.crop, device=device, seed=settings.seed,
                         workers=workers, val_samples=settings.val_samples, progress=progress, report=report,
                         data_name=settings.data.split(":")[0], rank=rank, world_size=world_size,
                         curve_points=CURVE_POINTS, amp=settings.amp, grad_clip=settings.grad_clip)
    trainer = SupernetTrainer(config, train, val, settings.base, list(settings.pairs), settings.sandwich,
                              settings.input_scaling, settings.calibration_batches)
    if (folder / "last.pth").is_file():
        try:
            trainer.resume()
        except TrainingError as exc:
            raise TrainingError(f"{exc} (or delete {folder} to start it again)") from None
    if on_trainer is not None:
        on_trainer(trainer)
    started, cpu_started = time.time(), time.process_time()
    trainer.run()
    summary = trainer.finish()
    if rank != 0:
        return None
    manifest = {"format": "fadnet_nas.supernet/1", "settings": settings.to_dict(), "widest": widest.to_dict(),
                "summary": summary, "train_seconds_this_session": time.time() - started,
                "train_cpu_seconds_this_session": time.process_time() - cpu_started,
                "constant_guess": asdict(trainer.constant) if trainer.constant else None}
    atomic_write_text(folder / MANIFEST, json.dumps(manifest, indent=2) + "\n")
    return open_trained(folder)


def with_pairs(settings: SupernetSettings, pairs: tuple[Pair, ...]) -> SupernetSettings:
    return replace(settings, pairs=tuple(pairs))
