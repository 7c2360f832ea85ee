"""Export a finished study: ``best.yaml``, the feasible Pareto front as named specs, a manifest, a plot.

Each study exports into a folder of its own, ``<out>/<study name>/`` (:func:`study_folder`): the
study's name carries its space, device, budget, resolution and scoring, so two searches with other
budgets or devices sharing one ``--out`` never overwrite each other's files. In that folder:

- ``best.yaml`` — the most accurate feasible spec: a normal spec file (``train --spec`` takes it).
- ``<prefix>-t.yaml, -s, -m, -++`` — four points of the feasible front spread evenly in latency,
  fastest to most accurate (fewer if the front is smaller: the fastest is always ``-t``, the most
  accurate ``-++``), or with ``tiers`` one ``<prefix>-<T>ms.yaml`` per latency tier: the most
  accurate front point within T ms.
- ``<name>.pth`` beside each of those (``best.pth``) when the caller gives ``weights``: a
  checkpoint :func:`fadnet_nas.load_checkpoint` reads, ``{"state_dict", "spec", "source"}``.
- ``variants.json`` — the manifest of what was written (:func:`variants_manifest`), paths relative
  to its folder; other commands read it.
- ``pareto.png`` — the Pareto plot with the budget, the constant guess and the variants' names
  (:mod:`.plot`).

Beside the study folders, ``<out>/best.yaml``, ``<out>/best.pth`` and ``<out>/variants.json`` are
copies of the latest export's (:func:`publish_latest`): the manifest's paths are rewritten to lead
into the study's folder, so ``train --front <out>`` trains the latest study's front and
``train --front <out>/<study name>`` a chosen one. They are replaced under an exclusive ``fcntl``
lock on ``<out>/.latest.lock``, each file atomically, so exports finishing together leave one
study's three files, never a mixture.

Each spec file starts with YAML comments naming the study, trial, EPE, latency and device
(spec files reject unknown keys, so provenance stays in comments and the files stay loadable).
Feasible means every stored constraint <= 0 (``latency_ms <= budget``); specs that appear in
several trials (cache hits) count once.

The study records the export too, so the dashboard shows the names, in study user attributes (what
Optuna lets a caller write once the trials have finished; a finished trial is never changed):
``exported_variants`` maps each name to its trial number and ``exported_variant_files`` each name to
the absolute path of its spec. A re-export replaces both, so only the latest export's names remain.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shutil
import stat
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import optuna
import torch
from optuna.trial import FrozenTrial, TrialState

from ..errors import NoFeasibleCandidate, OutputError, UsageError
from ..files import atomic_open, atomic_save, atomic_write_text
from ..files.names import inside, safe_name
from ..spec import Spec, dumps_spec, spec_from_dict
from .plot import plot_front

DEFAULT_SUFFIXES = ("t", "s", "m", "++")
MANIFEST_NAME = "variants.json"
#: what ``<out>`` holds of the latest export, copied from its study's folder
LATEST_NAMES = ("best.yaml", "best.pth", MANIFEST_NAME)
#: folders of ``<out>`` that are not a study's (the search keeps its trained supernets there)
RESERVED_FOLDERS = ("supernets",)

#: Weights for an exported spec: called with the spec as exported (its exported name), returns a state dict.
WeightsFn = Callable[[Spec], Mapping[str, torch.Tensor]]


@dataclass(frozen=True)
class ExportedSpec:
    """One spec file an export wrote: its name, its path, its trial, and its weights file if any."""

    name: str
    path: Path
    trial: FrozenTrial
    weights: Path | None = None


@dataclass
class ExportResult:
    best: ExportedSpec | None
    variants: list[ExportedSpec] = field(default_factory=list)
    plot: Path | None = None
    manifest: Path | None = None
    front: list[FrozenTrial] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    folder: Path | None = None  # the study's own folder, which holds every file above
    latest: list[Path] = field(default_factory=list)  # the copies in the out folder (best.yaml, variants.json ...)

    def lines(self) -> list[str]:
        """What a command prints about the export: the front, then every file written."""
        out = ["", "feasible Pareto front (fastest first):", front_table(self.front), *self.warnings, ""]
        for entry in ([self.best] if self.best else []) + self.variants:
            t = entry.trial
            out.append(f"wrote {entry.path}  ({entry.name}: trial #{t.number}, EPE {t.values[0]:.3f}, {t.values[1]:.1f} ms)")
            if entry.weights:
                out.append(f"wrote {entry.weights}  (weights of {entry.name})")
        out.extend(f"wrote {path}" for path in (self.plot, self.manifest) if path)
        if self.latest:
            out.append(f"wrote {', '.join(map(str, self.latest))}  (copies of this study's, the latest export in "
                       f"{self.latest[0].parent})")
        return out

    def to_dict(self) -> dict:
        """The export as JSON-able data (``--json``)."""
        def point(t: FrozenTrial) -> dict:
            return {"trial": t.number, "params": dict(t.params), "epe": t.values[0], "latency_ms": t.values[1],
                    "latency_source": t.user_attrs.get("latency_source"), "gmacs": t.user_attrs.get("gmacs"),
                    "params_m": t.user_attrs.get("params_m"), "content_hash": t.user_attrs.get("content_hash")}
        return {"best": _text(self.best and self.best.path), "best_weights": _text(self.best and self.best.weights),
                "front": [point(t) for t in self.front],
                "variants": [{"name": v.name, "path": str(v.path), "weights": _text(v.weights), **point(v.trial)}
                             for v in self.variants],
                "plot": _text(self.plot), "manifest": _text(self.manifest), "warnings": list(self.warnings),
                "folder": _text(self.folder), "latest": [str(path) for path in self.latest]}


def _text(path: Path | None) -> str | None:
    return str(path) if path else None


def feasible(trial: FrozenTrial) -> bool:
    return all(v <= 0 for v in trial.constraints.values())


def pareto_front(study: optuna.Study) -> list[FrozenTrial]:
    """Feasible non-dominated COMPLETE trials, one per spec and precision, fastest first."""
    unique: dict[tuple[str, str], FrozenTrial] = {}
    for trial in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)):
        if feasible(trial) and trial.values is not None:
            key = (trial.user_attrs.get("content_hash", str(trial.number)), trial.user_attrs.get("precision", "fp32"))
            unique.setdefault(key, trial)
    points = list(unique.values())
    front = [t for t in points if not any(
        o.values[0] <= t.values[0] and o.values[1] <= t.values[1] and tuple(o.values) != tuple(t.values)
        for o in points)]
    # equal points: keep the first trial
    seen, result = set(), []
    for t in sorted(front, key=lambda t: (t.values[1], t.values[0], t.number)):
        if tuple(t.values) not in seen:
            seen.add(tuple(t.values))
            result.append(t)
    return result


def _spread(front: Sequence[FrozenTrial], count: int) -> list[FrozenTrial]:
    """``count`` front points evenly spread in latency, endpoints included, fastest first."""
    if len(front) <= count:
        return list(front)
    lo, hi = front[0].values[1], front[-1].values[1]
    chosen: list[FrozenTrial] = []
    for i in range(count):
        target = lo + (hi - lo) * i / (count - 1)
        options = [t for t in front if t not in chosen]
        chosen.append(min(options, key=lambda t: abs(t.values[1] - target)))
    return sorted(chosen, key=lambda t: t.values[1])


def _suffixes(n: int) -> tuple[str, ...]:
    return {1: ("++",), 2: ("t", "++"), 3: ("t", "m", "++")}.get(n, DEFAULT_SUFFIXES)


def spec_of(trial: FrozenTrial, name: str | None = None) -> Spec:
    spec = spec_from_dict(trial.user_attrs["spec"], source=f"trial {trial.number}: spec")
    return spec.replace(name=name) if name else spec


def _provenance(study: optuna.Study, trial: FrozenTrial, role: str) -> str:
    a = trial.user_attrs
    settings = study.user_attrs.get("settings", {})
    lines = [
        f"{role}, exported from Optuna study {study.study_name!r}, trial #{trial.number}",
        f"EPE {trial.values[0]:.4f} (accuracy proxy: {settings.get('proxy', {})})",
        f"latency {a.get('latency_ms', float('nan')):.2f} ms, {a.get('latency_source', '?')} on {a.get('device', '?')} "
        f"at {a.get('resolution', '?')} (budget {settings.get('budget_ms', '?')} ms)",
        f"{a.get('gmacs', float('nan')):.2f} GMACs, {a.get('params_m', float('nan')):.2f} M parameters",
    ]
    return "".join(f"# {line}\n" for line in lines)


def fastest_message(study: optuna.Study) -> str:
    """The 'no candidate meets the budget' message, with the fastest candidate's latency."""
    settings = study.user_attrs.get("settings", {})
    priced = [t for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.PRUNED))
              if "latency_ms" in t.user_attrs]
    budget = settings.get("budget_ms", "?")
    if not priced:
        return f"study {study.study_name!r} has no finished trial yet; nothing to export"
    fastest = min(priced, key=lambda t: t.user_attrs["latency_ms"])
    a = fastest.user_attrs
    takes = (f"needs at least {a['latency_ms']:.1f} ms (FLOP bound)" if a.get("latency_source") == "flop-bound"
             else f"takes {a['latency_ms']:.1f} ms ({a.get('latency_source')})")
    return (f"no candidate meets the {budget} ms budget on {a.get('device')}: the fastest of {len(priced)} trials, "
            f"#{fastest.number} {fastest.params}, {takes} at {a.get('resolution')}; "
            f"raise the budget or search smaller ratios")


def _choose(front: Sequence[FrozenTrial], prefix: str, tiers: Sequence[float] | None,
            warnings: list[str]) -> list[tuple[str, FrozenTrial, str]]:
    """The named variants to export: (name, trial, role for the file's header), fastest first."""
    if not tiers:
        chosen = _spread(front, len(DEFAULT_SUFFIXES))
        return [(f"{prefix}-{s}", t, f"Pareto variant {prefix}-{s}") for s, t in zip(_suffixes(len(chosen)), chosen)]
    variants = []
    for tier in sorted(tiers):
        within = [t for t in front if t.values[1] <= tier]
        if not within:
            warnings.append(f"warning: tier {tier:g} ms: no feasible candidate is that fast; no file written")
            continue
        variants.append((f"{prefix}-{tier:g}ms", min(within, key=lambda t: t.values[0]), f"Latency tier {tier:g} ms"))
    return variants


def _export_one(study: optuna.Study, out: Path, file_stem: str, name: str, trial: FrozenTrial, role: str,
                weights: WeightsFn | None, weights_source: str | None) -> ExportedSpec:
    """Write ``<file_stem>.yaml`` and, with ``weights``, ``<file_stem>.pth`` under ``out``."""
    spec = spec_of(trial, name)
    path = inside(out, f"{file_stem}.yaml")
    atomic_write_text(path, _provenance(study, trial, role) + dumps_spec(spec))
    if weights is None:
        return ExportedSpec(name, path, trial)
    weights_path = inside(out, f"{file_stem}.pth")
    # save_checkpoint's payload ({state_dict, spec, **extra}), so load_checkpoint reads it like any checkpoint
    payload = {"state_dict": dict(weights(spec)), "spec": spec.to_dict(), "source": weights_source}
    atomic_save(weights_path, lambda f: torch.save(payload, f))
    return ExportedSpec(name, path, trial, weights_path)


def variants_manifest(study: optuna.Study, result: ExportResult, folder: Path) -> dict:
    """``variants.json``: what an export wrote, file names relative to ``folder`` (the manifest's own)."""
    def entry(e: ExportedSpec) -> dict:
        return {"name": e.name, "spec": e.path.relative_to(folder).as_posix(),
                "weights": e.weights.relative_to(folder).as_posix() if e.weights else None,
                "trial": e.trial.number, "epe": e.trial.values[0], "latency_ms": e.trial.values[1],
                "backend": e.trial.user_attrs.get("backend", "eager"), "precision": e.trial.user_attrs.get("precision", "fp32")}

    def ratios(e: ExportedSpec) -> dict:
        spec = e.trial.user_attrs.get("spec", {})
        return {"encoder_ratio": spec.get("encoder_ratio"), "decoder_ratio": spec.get("decoder_ratio")}

    return {"study": study.study_name, "storage_hint": None, "best": entry(result.best) if result.best else None,
            "variants": [{**entry(v), **ratios(v)} for v in result.variants]}


def name_trials(study: optuna.Study, variants: Sequence[ExportedSpec]) -> None:
    """Record which trial became which variant, replacing what an earlier export recorded: the study attributes
    ``exported_variants`` ({name: trial number}) and ``exported_variant_files`` ({name: absolute spec path})."""
    study.set_user_attr("exported_variants", {v.name: v.trial.number for v in variants})
    study.set_user_attr("exported_variant_files", {v.name: str(v.path.resolve()) for v in variants})


def study_folder(out: str | Path, study_name: str) -> Path:
    """``<out>/<study name>/``, where a study's export goes (its name made a safe file name).

    Refuses (one line) a name that would be the search's supernet folder, and a path that stands there
    and is not a folder, so that a search can check it before it runs any trial.

    >>> study_folder("studies", "ratio-pairs-agx-66ms-576x960")
    PosixPath('studies/ratio-pairs-agx-66ms-576x960')
    """
    name = safe_name(study_name, "study name")
    if name in RESERVED_FOLDERS:
        raise UsageError(f"study name: {study_name!r}: the study's export folder would be {Path(out) / name}, "
                         "where the search keeps its supernets; pick another name", field="study name")
    folder = inside(out, name)
    if folder.exists() and not folder.is_dir():
        raise UsageError(f"study name: {study_name!r}: the study's export folder {folder} exists and is not a folder",
                         field="study name")
    owner = _folder_owner(folder)
    if owner is not None and owner != study_name:
        # two names that make one file name ("a b", "a-b"): the second study would overwrite the first's front
        raise UsageError(f"study name: {study_name!r}: its export folder {folder} holds the export of study {owner!r}; "
                         "pick a name that differs from it in letters, digits, '+', '.' or '-'", field="study name")
    return folder


def _folder_owner(folder: Path) -> str | None:
    """The study whose export ``folder``'s manifest records (None: no readable manifest there)."""
    try:
        recorded = json.loads((folder / MANIFEST_NAME).read_text()).get("study")
    except (OSError, ValueError, AttributeError):
        return None
    return recorded if isinstance(recorded, str) else None


def export_study(study: optuna.Study, out: str | Path, prefix: str, tiers: Sequence[float] | None = None,
                 plot: bool = True, *, weights: WeightsFn | None = None, weights_source: str | None = None) -> ExportResult:
    """Write best.yaml, the named front, variants.json and the plot under ``<out>/<study name>/``, then copy
    best.yaml, best.pth and variants.json into ``out`` (:func:`publish_latest`); raises if nothing is feasible.

    The study records the names (:func:`name_trials`), which optuna-dashboard shows. ``weights``:
    called with each exported spec, returns its state dict, written as ``<name>.pth`` with
    ``weights_source`` (a short string saying where the weights came from) in the payload.

    >>> export_study(study, "exports", "agx-66ms")  # doctest: +SKIP
    """
    root = Path(out)
    folder = study_folder(root, study.study_name)
    front = pareto_front(study)
    if not front:
        raise NoFeasibleCandidate(f"{fastest_message(study)}; no best.yaml written")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{folder}: cannot create the study's export folder ({exc.strerror or exc})") from None
    out = folder
    result = ExportResult(best=None, front=front, folder=folder)
    best = min(front, key=lambda t: (t.values[0], t.values[1]))
    result.best = _export_one(study, out, "best", f"{prefix}-best", best, "Most accurate feasible spec",
                              weights, weights_source)
    for name, trial, role in _choose(front, prefix, tiers, result.warnings):
        result.variants.append(_export_one(study, out, name, name, trial, role, weights, weights_source))
    if plot:
        result.plot = inside(out, "pareto.png")
        plot_front(study, result.plot, [(v.name, v.trial) for v in result.variants])
    result.manifest = inside(out, MANIFEST_NAME)
    manifest = variants_manifest(study, result, result.manifest.parent)
    atomic_write_text(result.manifest, json.dumps(manifest, indent=2) + "\n")
    name_trials(study, result.variants)
    result.latest = publish_latest(root, folder)
    return result


@contextlib.contextmanager
def _locked(path: Path) -> Iterator[None]:
    """An exclusive ``fcntl`` lock on ``path`` (created if missing), held for the ``with`` block."""
    try:
        handle = open(path, "a")
    except OSError as exc:
        raise OutputError(f"{path.parent}: cannot create the lock {path.name} ({exc.strerror or exc})") from None
    try:
        fcntl.flock(handle, fcntl.LOCK_EX)
        yield
    finally:
        handle.close()  # (closing releases the lock)


def _copy(source: Path, target: Path) -> None:
    with open(source, "rb") as src, atomic_open(target, "wb") as dst:
        shutil.copyfileobj(src, dst, 1 << 20)


def latest_manifest(manifest: Mapping, folder_name: str) -> dict:
    """A study's ``variants.json`` as read from the folder above it: each path prefixed with the study's folder."""
    def moved(entry: Mapping | None) -> dict | None:
        if entry is None:
            return None
        return {**entry, **{key: f"{folder_name}/{entry[key]}" for key in ("spec", "weights") if entry.get(key)}}

    return {**manifest, "folder": folder_name, "best": moved(manifest.get("best")),
            "variants": [moved(v) for v in manifest.get("variants", [])]}


def publish_latest(out: str | Path, folder: Path) -> list[Path]:
    """Make ``<out>/best.yaml``, ``best.pth`` and ``variants.json`` the copies of ``folder``'s (a study's export).

    Under an exclusive lock on ``<out>/.latest.lock``, so that of several exports finishing together the
    last to take it leaves all three of its files; each is replaced atomically. A ``best.pth`` in ``out``
    that the study has none of (an export without weights) is removed, so it never sits beside another
    study's ``best.yaml``. Returns the paths written.
    """
    out = Path(out)
    manifest = json.loads((folder / MANIFEST_NAME).read_text(encoding="utf-8"))
    written = []
    with _locked(out / ".latest.lock"):
        for name in LATEST_NAMES:
            source, target = folder / name, inside(out, name)
            if name == MANIFEST_NAME:
                atomic_write_text(target, json.dumps(latest_manifest(manifest, folder.name), indent=2) + "\n")
            elif source.is_file():
                _copy(source, target)
            else:
                with contextlib.suppress(FileNotFoundError):
                    if stat.S_ISREG(os.lstat(target).st_mode):
                        os.unlink(target)
                continue
            written.append(target)
    return written


def proxy_check(study: optuna.Study) -> str | None:
    """How many trained candidates beat a constant guess on the proxy's validation set.

    A candidate that does not beat it has learned a typical disparity, not matching, and the EPE
    order of such candidates is mostly noise. The line ends with a warning when most are like that.
    """
    constant = study.user_attrs.get("proxy_constant_epe")
    if constant is None:
        return None
    trained = [t for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
               if t.user_attrs.get("trained") and t.values is not None]
    beat = sum(t.values[0] < constant for t in trained)
    supernet = study.user_attrs.get("accuracy_source") == "supernet"
    what = "supernet" if supernet else "proxy"
    line = (f"accuracy {what}: the best constant guess (the validation median) scores EPE {constant:.3f}; "
            f"{beat} of {len(trained)} {'scored' if supernet else 'trained'} candidates beat it")
    if trained and 2 * beat < len(trained):
        more = ("train a longer supernet (more steps; it trains faster on a GPU)" if supernet
                else "train the proxy for more steps (it trains faster on a GPU)")
        line += f"\nwarning: most candidates score no better than a constant guess, so their EPE order is mostly noise; {more}"
    return line


def export_report(study: optuna.Study, result: ExportResult) -> tuple[list[str], dict]:
    """What a command shows after an export: text lines (front, proxy check, files) and the same as data."""
    lines = result.lines()
    check = proxy_check(study)
    if check:
        lines.insert(3, check)
    return lines, {"study": study.study_name, **result.to_dict(), "proxy_check": check}


def front_table(front: Sequence[FrozenTrial]) -> str:
    """The feasible Pareto front as a text table, fastest first."""
    lines = [f"{'trial':>5} {'E':>3} {'D':>3} {'EPE':>8} {'latency ms':>10} {'source':>9} {'GMACs':>8} {'params M':>8}"]
    for t in front:
        a = t.user_attrs
        spec = a.get("spec", {})
        lines.append(f"{t.number:5d} {spec.get('encoder_ratio', '?'):>3} {spec.get('decoder_ratio', '?'):>3} "
                     f"{t.values[0]:8.3f} {t.values[1]:10.2f} {a.get('latency_source', '?'):>9} "
                     f"{a.get('gmacs', float('nan')):8.2f} {a.get('params_m', float('nan')):8.2f}")
    return "\n".join(lines)
