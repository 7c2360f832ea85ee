"""Training every variant a study exported: the ``variants.json`` manifest and the loop over it.

The search's export writes ``variants.json`` beside the spec files it exports::

    {"study": "agx-66ms", "storage_hint": null,
     "best": {"name": "agx-66ms-best", "spec": "best.yaml", "weights": null, "trial": 3, "epe": 4.1, "latency_ms": 47.8},
     "variants": [{"name": "agx-66ms-t", "spec": "agx-66ms-t.yaml", "weights": "agx-66ms-t.pth", "trial": 1,
                   "epe": 4.2, "latency_ms": 39.3, "encoder_ratio": 1, "decoder_ratio": 1}, ...]}

Paths are relative to the folder of ``variants.json`` and must stay inside it (``../`` and absolute paths, or
links that lead out, are refused without reading the file); ``weights`` (or null) are the proxy-trained
weights a variant starts from; ``epe`` is the search's accuracy estimate. Keys the reader does not
use are ignored, so the writer may add some.

:func:`train_front` trains each variant in order, then ``best`` unless it is the network of a listed
variant, each into ``<root>/<name>/`` with the same options. It resumes by itself: a variant whose
folder holds ``summary.json`` is done and skipped, one with ``last.pth`` is resumed, the others are
started. Ctrl-C stops the current variant with its checkpoint saved (as a single run does).

>>> # front = load_front("studies/agx-66ms")
>>> # runs = train_front(plan_front(front, Path("runs/agx-66ms")), template, train_data, val_data)
>>> # print(front_table(runs))
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from torch.utils.data import Dataset

from ..errors import SpecError, UsageError
from ..files import Fields
from ..files.names import safe_name
from ..model.checkpoint import check_recorded_spec, read_checkpoint
from ..spec import Spec, load_spec
from .schedule import dump_schedule
from .trainer import TrainConfig, Trainer

MANIFEST = "variants.json"


@dataclass(frozen=True)
class FrontVariant:
    """One exported spec: its files and what the search measured of it."""

    name: str  # also the name of its run folder
    spec: Spec
    spec_path: Path
    weights: Path | None  # the weights it starts from; None: the seed's random ones
    trial: int | None = None
    search_epe: float | None = None
    latency_ms: float | None = None
    best: bool = False  # the manifest's "best" entry


@dataclass(frozen=True)
class Front:
    """A study's exported variants, in the order they are trained."""

    study: str
    manifest: Path
    variants: tuple[FrontVariant, ...]


def _optional(entry: Mapping, key: str, check: Callable[[str, Any], Any]) -> Any:
    """``check(key, value)`` of an entry's optional key; None where it is absent or null."""
    value = entry.get(key)
    return None if value is None else check(key, value)


def _existing_file(fields: Fields, folder: Path, key: str, value: Any) -> Path:
    """A file the manifest lists: inside its folder (links resolved), never read when outside it."""
    path = folder / fields.string(key, value)
    if not path.resolve().is_relative_to(folder.resolve()):
        raise fields.fail(key, f"{value!r} lies outside {folder}; a study's files stay in its folder")
    if not path.is_file():
        raise fields.fail(key, f"{path}: no such file")
    return path


def _variant(fields: Fields, entry: Any, folder: Path, best: bool) -> FrontVariant:
    if not isinstance(entry, Mapping):
        raise SpecError(f"{fields.where()}: expected a mapping with name, spec and weights, got {entry!r}")
    name = fields.string("name", fields.present(entry, "name"))
    spec_path = _existing_file(fields, folder, "spec", fields.present(entry, "spec"))
    spec = load_spec(spec_path)
    weights = _optional(entry, "weights", lambda key, value: _existing_file(fields, folder, key, value))
    for key, actual in (("encoder_ratio", spec.encoder_ratio), ("decoder_ratio", spec.decoder_ratio)):
        listed = _optional(entry, key, fields.integer)
        if listed is not None and listed != actual:
            raise fields.fail(key, f"{listed}, but {spec_path} has {key} {actual}")
    return FrontVariant(
        name=name, spec=spec, spec_path=spec_path, weights=weights,
        trial=_optional(entry, "trial", lambda key, value: fields.integer(key, value, minimum=0)),
        search_epe=_optional(entry, "epe", lambda key, value: fields.number(key, value, minimum=0)),
        latency_ms=_optional(entry, "latency_ms", lambda key, value: fields.number(key, value, positive=True)),
        best=best,
    )


def load_front(folder: str | Path) -> Front:
    """Read and check ``<folder>/variants.json``: every listed spec and weights file must exist.

    A missing or malformed manifest, or a listed file that is missing, is a one-line
    :class:`~fadnet_nas.errors.SpecError` naming the file and the field
    (``studies/variants.json: variants[1].weights: studies/x.pth: no such file``).
    """
    folder = Path(folder)
    path = folder / MANIFEST
    if not path.is_file():
        problem = "is not a folder" if folder.exists() and not folder.is_dir() else f"holds no {MANIFEST}"
        raise SpecError(f"{folder}: {problem} (a study's export writes one beside the variants' spec files)")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError(f"{path}: cannot read it ({exc})") from None
    except json.JSONDecodeError as exc:
        raise SpecError(f"{path}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})") from None
    fields = Fields(str(path), error=SpecError)
    if not isinstance(data, Mapping):
        raise SpecError(f"{path}: expected a JSON object with study, best and variants")
    study = fields.string("study", fields.present(data, "study"))
    listed = fields.sequence("variants", fields.present(data, "variants"))
    variants = [_variant(fields.at(f"variants[{i}]"), entry, folder, best=False) for i, entry in enumerate(listed)]
    if data.get("best") is not None:
        best = _variant(fields.at("best"), data["best"], folder, best=True)
        if best.spec.content_hash not in {v.spec.content_hash for v in variants}:
            variants.append(best)
    if not variants:
        raise fields.fail("variants", "lists no variant: nothing to train")
    seen: dict[str, str] = {}
    for i, variant in enumerate(variants):
        key = "best.name" if variant.best else f"variants[{i}].name"
        try:
            folder_name = safe_name(variant.name)
        except UsageError:
            raise SpecError(f"{path}: {key}: {variant.name!r} has no characters usable in a folder name") from None
        if folder_name in seen:
            raise SpecError(f"{path}: {key}: {variant.name!r} would train into the run folder of {seen[folder_name]}")
        seen[folder_name] = key
    return Front(study=study, manifest=path, variants=tuple(variants))


@dataclass
class VariantRun:
    """One variant's run folder, how it stood before this command, and its summary once trained."""

    variant: FrontVariant
    run_dir: Path
    status: str  # "done" (summary.json: skipped), "resume" (last.pth) or "new"
    summary: dict[str, Any] | None = None  # summary.json's content

    @property
    def val_epe(self) -> float | None:
        rounds = (self.summary or {}).get("rounds") or []
        return rounds[-1].get("val_epe") if rounds else None

    @property
    def constant_epe(self) -> float | None:
        constant = (self.summary or {}).get("constant_guess")
        return constant.get("epe") if constant else None

    @property
    def ratio_to_constant(self) -> float | None:
        """Trained validation EPE over the best constant guess's (below ~0.75: it has learnt to match)."""
        if self.val_epe is None or not self.constant_epe:
            return None
        return self.val_epe / self.constant_epe

    def to_dict(self) -> dict[str, Any]:
        v = self.variant
        return {
            "name": v.name, "best": v.best, "spec": str(v.spec_path), "content_hash": v.spec.content_hash,
            "encoder_ratio": v.spec.encoder_ratio, "decoder_ratio": v.spec.decoder_ratio,
            "weights": str(v.weights) if v.weights else None, "trial": v.trial, "latency_ms": v.latency_ms,
            "search_epe": v.search_epe, "val_epe": self.val_epe, "constant_epe": self.constant_epe,
            "ratio_to_constant": self.ratio_to_constant, "status": self.status, "run_dir": str(self.run_dir),
        }


def plan_front(front: Front, root: str | Path) -> list[VariantRun]:
    """Each variant's run folder under ``root`` and whether it is done, to resume or new."""
    runs = []
    for variant in front.variants:
        run_dir = Path(root) / safe_name(variant.name)
        summary = run_dir / "summary.json"
        if summary.is_file():
            try:
                content = json.loads(summary.read_text(encoding="utf-8"))
            except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
                raise SpecError(f"{summary}: unreadable ({exc}); delete it to train {variant.name} again") from None
            runs.append(VariantRun(variant, run_dir, "done", content))
        else:
            runs.append(VariantRun(variant, run_dir, "resume" if (run_dir / "last.pth").is_file() else "new"))
    return runs


def check_front_weights(runs: list[VariantRun], trust: bool = False) -> None:
    """Before any training: every weights file a variant still to train starts from is readable and, if it
    records a spec, records that variant's network (a one-line CheckpointError naming the file)."""
    for run in runs:
        if run.status != "done" and run.variant.weights is not None:
            check_recorded_spec(read_checkpoint(run.variant.weights, trust), run.variant.spec, str(run.variant.weights))


def train_front(runs: list[VariantRun], template: TrainConfig, train_data: Dataset, val_data: Dataset | None,
                on_trainer: Callable[[Trainer | None], None] | None = None,
                say: Callable[[str], None] | None = None) -> list[VariantRun]:
    """Train every run of :func:`plan_front` that is not done, in order; returns ``runs`` with summaries.

    Each variant trains with ``template``'s options; its ``spec``, ``out_dir`` and ``init`` are the
    variant's. ``on_trainer`` is told the trainer of the current variant (None between variants: a
    SIGINT handler asks it to stop); ``say`` is told what happens. A stop request (Ctrl-C) ends
    the command with ``KeyboardInterrupt`` after the current variant's checkpoint is saved.
    """
    say = say or (lambda text: None)
    notify = on_trainer or (lambda trainer: None)
    check_front_weights(runs, template.trust_checkpoint)
    for i, run in enumerate(runs, 1):
        v = run.variant
        where = f"[{i}/{len(runs)}] {v.name}"
        if run.status == "done":
            say(f"{where}: done, skipped ({run.run_dir / 'summary.json'} exists)")
            continue
        config = dataclasses.replace(template, spec=v.spec, out_dir=run.run_dir, init=v.weights)
        trainer = Trainer(config, train_data, val_data)
        if run.status == "resume":
            trainer.resume()
        if trainer.writes:
            run.run_dir.mkdir(parents=True, exist_ok=True)
            dump_schedule(template.schedule, run.run_dir / "schedule.yaml")
        start = f"from {v.weights}" if v.weights else "from random weights"
        say(f"{where}: {'resuming' if run.status == 'resume' else 'training'} {v.spec.name} ({v.spec.content_hash}, "
            f"E{v.spec.encoder_ratio} D{v.spec.decoder_ratio}) {start}; run folder {run.run_dir}")
        notify(trainer)
        trainer.run()
        run.summary = trainer.finish()
        notify(None)
        ratio = run.ratio_to_constant
        if run.val_epe is not None:
            versus = f" ({ratio:.2f}x the constant guess {run.constant_epe:.3f})" if ratio is not None else ""
            say(f"{where}: val EPE {run.val_epe:.3f}{versus}")
        if trainer.stop_requested:  # Ctrl-C after the last step: this variant is done, the rest waits
            raise KeyboardInterrupt
    return runs


def _cell(value: float | None, digits: int) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def front_table(runs: list[VariantRun]) -> str:
    """The table printed at the end: the search's figures beside the trained ones."""
    header = ("name", "E", "D", "latency ms", "search EPE", "val EPE", "constant EPE", "x constant", "run folder")
    rows = [header]
    for run in runs:
        v = run.variant
        rows.append((v.name + (" (best)" if v.best else ""), str(v.spec.encoder_ratio), str(v.spec.decoder_ratio),
                     _cell(v.latency_ms, 1), _cell(v.search_epe, 3), _cell(run.val_epe, 3), _cell(run.constant_epe, 3),
                     _cell(run.ratio_to_constant, 2), str(run.run_dir)))
    widths = [max(len(row[c]) for row in rows) for c in range(len(header))]
    lines = []
    for row in rows:
        cells = [row[0].ljust(widths[0])] + [cell.rjust(w) for cell, w in zip(row[1:-1], widths[1:-1])] + [row[-1]]
        lines.append("  ".join(cells))
    return "\n".join(lines)
