"""``python -m fadnet_nas.search`` and ``python -m fadnet_nas.export``."""

from __future__ import annotations

import argparse
import logging
import re
from pathlib import Path
from typing import Sequence

import optuna

from .. import cli
from ..data import build_dataset
from ..errors import DataError, FadnetError
from ..space import load_space
from ..spec import load_spec
from ..variants import spaces_dir
from .export import NoFeasibleCandidate, export_study, front_table, proxy_check
from .latency import device_label
from .objective import SearchObjective
from .proxy import ProxyConfig, constant_epe
from .study import (SAMPLERS, SearchSettings, enqueue_published, make_sampler, make_storage, open_study,
                    requeue_interrupted, run_search)

DEFAULT_STORAGE = "sqlite:///studies/fadnet.db"
DEFAULT_TRIALS, DEFAULT_PROXY_STEPS = 40, ProxyConfig.steps  # about 9 min on 2 CPU cores at --device agx (README)
QUICK = dict(trials=4, proxy_steps=1, train_samples=4, val_samples=2, crop=(64, 128))


def _tiers(value: str) -> list[float]:
    try:
        tiers = [float(v) for v in value.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated milliseconds, got {value!r}") from None
    if not tiers or any(t <= 0 for t in tiers):
        raise argparse.ArgumentTypeError(f"expected positive milliseconds, got {value!r}")
    return tiers


def _add_export_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="studies", help="folder for best.yaml, the named variants and pareto.png")
    p.add_argument("--names", metavar="PREFIX", default=None,
                   help="prefix of the exported variants (PREFIX-t, -s, -m, -++); default: derived from device and budget")
    p.add_argument("--tiers", type=_tiers, default=None, metavar="MS,MS,...",
                   help="export one variant per latency tier (most accurate within each) instead of four spread points")


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9+.-]+", "-", text).strip("-")


def _export(study: optuna.Study, args: argparse.Namespace, prefix: str) -> int:
    try:
        result = export_study(study, args.out, prefix, args.tiers)
    except NoFeasibleCandidate as exc:
        print(f"error: {exc}; no best.yaml written")
        return cli.EXIT_FAILURE
    print("\nfeasible Pareto front (fastest first):")
    print(front_table(result.front))
    check = proxy_check(study)
    if check:
        print(check)
    print(f"\nwrote {result.best}")
    for name, path, trial in result.variants:
        print(f"wrote {path}  ({name}: trial #{trial.number}, EPE {trial.values[0]:.3f}, {trial.values[1]:.1f} ms)")
    if result.plot:
        print(f"wrote {result.plot}")
    return cli.EXIT_OK


def search_parser() -> argparse.ArgumentParser:
    p = cli.parser("python -m fadnet_nas.search", __doc__ and
                   "Latency-constrained search over FADNet++ specs: minimises (EPE, latency_ms) with an Optuna\n"
                   "study, latency <= --budget-ms as a constraint, then exports best.yaml, the Pareto front as\n"
                   "named specs and pareto.png. View it live: optuna-dashboard sqlite:///studies/fadnet.db")
    p.add_argument("--budget-ms", type=float, required=True, help="latency budget in milliseconds (batch 1)")
    p.add_argument("--device", default="cpu",
                   help="where latency comes from: a local torch device (cpu, cuda, cuda:N: measured here) or a "
                        "device profile (rtx2070, p40, t4, v100, tx2, agx, or a profile YAML: predicted)")
    p.add_argument("--space", default=str(spaces_dir() / "ratio-pairs.yaml"), metavar="FILE", help="search-space file")
    cli.add_size_arguments(p)
    p.add_argument("--trials", type=int, default=None,
                   help=f"finished trials the study should hold (all workers together; default {DEFAULT_TRIALS}, "
                        f"--quick {QUICK['trials']})")
    p.add_argument("--timeout", type=float, default=None, metavar="S", help="stop starting trials after S seconds")
    p.add_argument("--seed", type=int, default=0, help="sampler seed (the proxy training always uses seed 0)")
    p.add_argument("--sampler", choices=SAMPLERS, default="tpe",
                   help="tpe: multivariate TPE with constant liar (small integer space, few expensive trials); "
                        "random; grid (exhaustive); nsga2 (population 8)")
    p.add_argument("--storage", default=DEFAULT_STORAGE, help="Optuna RDB storage URL (SQLite, PostgreSQL ...)")
    p.add_argument("--study-name", default=None, help="study to create or resume; default: derived from space, "
                                                      "device, budget and resolution")
    p.add_argument("--quick", action="store_true",
                   help="smoke run: 4 trials, 1 proxy step per round, 4 training / 2 validation samples")
    p.add_argument("--proxy-steps", type=int, default=None,
                   help=f"training steps per round of the accuracy proxy (four rounds; default {DEFAULT_PROXY_STEPS})")
    p.add_argument("--proxy-device", default="cpu", help="torch device the accuracy proxy trains on")
    p.add_argument("--proxy-data", default="synthetic", metavar="NAME[:PATH][,...]",
                   help="data the accuracy proxy trains and validates on (as train --data; default: the embedded "
                        "synthetic set)")
    p.add_argument("--prune-factor", type=float, default=1.2,
                   help="candidates slower than this x budget are recorded (pruned) without training")
    p.add_argument("--heartbeat-interval", type=int, default=10, help="seconds between a running trial's heartbeats")
    p.add_argument("--grace-period", type=int, default=30,
                   help="a trial without a heartbeat for this long is failed and its parameters retried")
    p.add_argument("--no-published", action="store_true",
                   help="do not start a new study with the published variants that lie inside the space "
                        "(FADNet-T/S/M/++; never done for --sampler grid, which visits every point anyway)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_export_arguments(p)
    return p


def search_main(argv: Sequence[str] | None = None) -> int:
    args = search_parser().parse_args(argv)
    if args.budget_ms <= 0:
        raise FadnetError(f"--budget-ms: must be positive, got {args.budget_ms:g}")
    cli.check_size(args.height, args.width)
    space = load_space(args.space)
    base = load_spec(space.base)
    label = device_label(args.device)
    trials = args.trials or (QUICK["trials"] if args.quick else DEFAULT_TRIALS)
    steps = args.proxy_steps or (QUICK["proxy_steps"] if args.quick else DEFAULT_PROXY_STEPS)
    if trials < 1 or steps < 1:
        raise FadnetError("--trials and --proxy-steps must be >= 1")
    try:  # a bad --proxy-data fails here, in one line, before the study opens
        build_dataset(args.proxy_data, "train")
    except DataError as exc:
        raise FadnetError("--proxy-data: " + re.sub(r"^--data:? ", "", str(exc))) from None
    proxy = ProxyConfig(steps=steps, device=str(cli.torch_device(args.proxy_device)), data=args.proxy_data,
                        **({k: QUICK[k] for k in ("train_samples", "val_samples", "crop")} if args.quick else {}))
    resolution = f"{args.height}x{args.width}"
    short = label.split(":", 1)[-1]
    name = args.study_name or _slug(f"{space.name}-{short}-{args.budget_ms:g}ms-{resolution}" + ("-quick" if args.quick else ""))
    prefix = args.names or _slug(f"{short}-{args.budget_ms:g}ms")
    settings = SearchSettings(args.budget_ms, label, resolution, space.name,
                              {"steps_per_round": proxy.steps, "crop": list(proxy.crop), "batch_size": proxy.batch_size,
                               "train_samples": proxy.train_samples, "val_samples": proxy.val_samples,
                               "data": proxy.data}, args.prune_factor)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = make_storage(args.storage, args.heartbeat_interval, args.grace_period)
    study = open_study(storage, name, make_sampler(args.sampler, args.seed, space), settings)
    if "proxy_constant_epe" not in study.user_attrs:
        study.set_user_attr("proxy_constant_epe", constant_epe(proxy, base.max_disp))
    if args.sampler != "grid" and not args.no_published and not study.get_trials(deepcopy=False):
        queued = enqueue_published(study, space, base)
        if queued:
            print(f"queued the published variants inside the space first: {', '.join(queued)}")
    retried = requeue_interrupted(study)
    if retried:
        print(f"resuming: queued the parameters of interrupted trial(s) {', '.join(map(str, retried))} again")
    logging.getLogger("fadnet_nas").setLevel(logging.WARNING)
    print(f"study {name!r} in {args.storage}: {trials} trials, budget {args.budget_ms:g} ms on {label} at {resolution}, "
          f"proxy {proxy.steps} steps x 4 rounds at {proxy.crop[0]}x{proxy.crop[1]}, batch {proxy.batch_size} "
          f"(a constant guess scores EPE {study.user_attrs['proxy_constant_epe']:.3f})")
    objective = SearchObjective(space, base, args.budget_ms, args.device, args.height, args.width, proxy,
                                args.prune_factor, prefix, poll_s=min(2.0, float(args.heartbeat_interval)))
    run_search(study, objective, trials, args.timeout, progress=not args.no_progress)
    return _export(study, args, prefix)


def export_parser() -> argparse.ArgumentParser:
    p = cli.parser("python -m fadnet_nas.export",
                   "Re-export best.yaml, the named Pareto variants and pareto.png from an existing study.")
    p.add_argument("--storage", default=DEFAULT_STORAGE, help="Optuna storage URL")
    p.add_argument("--study-name", required=True, help="the study to export")
    _add_export_arguments(p)
    return p


def export_main(argv: Sequence[str] | None = None) -> int:
    args = export_parser().parse_args(argv)
    storage = make_storage(args.storage)
    try:
        study = optuna.load_study(study_name=args.study_name, storage=storage)
    except KeyError:
        names = [s.study_name for s in optuna.get_all_study_summaries(storage)]
        raise FadnetError(f"--study-name: no study {args.study_name!r} in {args.storage} "
                          f"(studies: {', '.join(names) or 'none'})") from None
    settings = study.user_attrs.get("settings", {})
    prefix = args.names or _slug(f"{str(settings.get('device', 'search')).split(':', 1)[-1]}-{settings.get('budget_ms', 0):g}ms")
    return _export(study, args, prefix)


def main_search() -> None:
    raise SystemExit(cli.run(search_main))


def main_export() -> None:
    raise SystemExit(cli.run(export_main))
