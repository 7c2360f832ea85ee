"""``python -m fadnet_nas.search``: latency-constrained search over a space of FADNet++ specs.

    python -m fadnet_nas.search --budget-ms 66 --device agx
    python -m fadnet_nas.search --budget-ms 40 --device cuda --trials 60 --storage postgresql+psycopg2://host/db

The library behind it is :mod:`fadnet_nas.search` (objective, proxy, study, export).
"""

from __future__ import annotations

import argparse
import logging
import math
from collections.abc import Callable, Sequence
from pathlib import Path

import optuna

from .. import cli
from ..cost import Target, resolve_device
from ..data import build_dataset
from ..deploy.runtime import check_runtime
from ..errors import EXIT_OK, DataError, UsageError
from ..files.names import output_folder, safe_name
from ..spec import SearchSpace, Spec, check_size, load_space, load_spec
from ..spec.space import DEFAULT_SPACE, resolve_space_path
from ..supernet.store import supernet_amp
from ..supernet.training import Sandwich
from .accuracy import (
    RATIO_KEYS,
    ProxyAccuracy,
    SupernetAccuracy,
    pairs_up_to,
    parse_accuracy,
    ratio_pairs,
    supernet_accuracy,
    supernet_pairs,
)
from .export import export_report, export_study, study_folder
from .objective import SearchObjective
from .plan import (
    DEFAULT_PROXY_STEPS,
    DEFAULT_TRIALS,
    QUICK,
    choose_sampler,
    feasible_grid_trials,
    grid_size,
    proxy_config,
    proxy_steps,
    queue_pairs,
    record_accuracy,
    score_samples,
    study_name,
    supernet_settings,
    trial_count,
)
from .proxy import ProxyConfig, constant_epe
from .study import (
    DEFAULT_STORAGE,
    SAMPLERS,
    SearchSettings,
    enqueue_published,
    make_sampler,
    make_storage,
    open_study,
    requeue_interrupted,
    run_search,
    storage_lock,
)


def build_parser() -> argparse.ArgumentParser:
    p = cli.parser("python -m fadnet_nas.search",
                   "Latency-constrained search over FADNet++ specs: minimises (EPE, latency_ms) with an Optuna\n"
                   "study, latency <= --budget-ms as a constraint, then exports best.yaml, the Pareto front as\n"
                   "named specs and pareto.png into <out>/<study>/. View it live: optuna-dashboard "
                   "sqlite:///studies/fadnet.db")
    p.add_argument("--budget-ms", type=cli.finite_positive_float, required=True, help="latency budget in milliseconds (batch 1)")
    cli.add_common_arguments(p, size=(576, 960), size_help="the resolution latency is priced at (padded to multiples of 64)",
                             device="auto", profiles=True,
                             device_help="where latency comes from (a local device: measured here; a profile: predicted)",
                             out="folder of the studies' exports: <out>/<study>/ holds best.yaml, the named variants "
                                 "and pareto.png; <out>/best.yaml and variants.json are the latest's", out_default="studies",
                             progress=True, json_output=True)
    cli.add_export_arguments(p)
    cli.add_runtime_arguments(p, "candidates run: their latency is that backend's (a --device profile must have been "
                                 "measured the same way; a space's precision choices replace --precision)")
    p.add_argument("--space", default=DEFAULT_SPACE, metavar="FILE",
                   help=f"search-space file, or the name of a bundled one ({DEFAULT_SPACE}: the ratios with a normalised "
                        "correlation; ratio-pairs: with the released one)")
    p.add_argument("--trials", type=cli.positive_int, default=None,
                   help=f"finished trials the study should hold (all workers together; default {DEFAULT_TRIALS}, "
                        f"--quick {QUICK['trials']})")
    p.add_argument("--timeout", type=cli.finite_positive_float, default=None, metavar="S", help="stop starting trials after S seconds")
    p.add_argument("--seed", type=cli.seed, default=0, help="sampler seed (not of grid, whose order every worker shares; the proxy "
                        "training always uses seed 0)")
    p.add_argument("--sampler", choices=("auto", *SAMPLERS), default="auto",
                   help="auto (default): with the supernet, every pair that could meet the budget is scored (a grid over "
                        "the feasible pairs, fastest first: a score costs seconds), then tpe for any further --trials; "
                        "with the proxy, tpe. tpe: multivariate TPE with constant liar (few expensive trials); random; "
                        "grid (every point of the space); nsga2 (population 8)")
    p.add_argument("--accuracy", default="supernet", metavar="supernet|supernet:PATH|proxy",
                   help="how candidates are scored: supernet (default): slices of one weight-sharing supernet, BN "
                        "recalibrated, seconds each; a matching trained one under --supernet-root is reused, else one "
                        "is trained first; supernet:PATH: that trained supernet folder; proxy: train every candidate "
                        "from scratch for --proxy-steps (minutes each)")
    cli.add_supernet_arguments(p, "supernet-")
    p.add_argument("--storage", default=DEFAULT_STORAGE, help="Optuna RDB storage URL (SQLite, PostgreSQL ...)")
    p.add_argument("--study-name", default=None, help="study to create or resume; default: derived from space, "
                                                      "device, budget and resolution")
    p.add_argument("--quick", action="store_true",
                   help="smoke run: 4 trials, 4 proxy steps, 4 training / 2 validation samples")
    p.add_argument("--proxy-steps", type=cli.positive_int, default=None,
                   help=f"training steps of the accuracy proxy, the four-round schedule scaled to them in its own "
                        f"proportions (default {DEFAULT_PROXY_STEPS})")
    p.add_argument("--proxy-device", default="auto", help="torch device the accuracy proxy trains on (auto, cpu, cuda:N)")
    p.add_argument("--proxy-height", type=cli.pixels, default=ProxyConfig.crop[0],
                   help="height of the proxy's training crops and validation pairs (multiple of 64)")
    p.add_argument("--proxy-width", type=cli.pixels, default=ProxyConfig.crop[1],
                   help="width of the proxy's training crops and validation pairs (multiple of 64)")
    p.add_argument("--proxy-data", default="synthetic", metavar="NAME[:PATH][,...]",
                   help="data the accuracy proxy trains and validates on (as train --data; default: the embedded "
                        "synthetic set)")
    p.add_argument("--prune-factor", type=cli.float_range(1.0), default=1.2,
                   help="candidates slower than this x budget are recorded (pruned) without training")
    p.add_argument("--heartbeat-interval", type=cli.positive_int, default=10, help="seconds between a running trial's heartbeats")
    p.add_argument("--grace-period", type=cli.positive_int, default=30,
                   help="a trial without a heartbeat for this long is failed and its parameters retried")
    p.add_argument("--max-failures", type=cli.nonneg_int, default=5,
                   help="stop after this many candidates in a row could not be scored (0: never)")
    p.add_argument("--no-published", action="store_true",
                   help="do not start a new study with the published variants that lie inside the space "
                        "(FADNet-T/S/M/++; never done for --sampler grid, which visits every point anyway)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    check_size(args.height, args.width)
    space = load_space(resolve_space_path(args.space))
    base = load_spec(space.base)
    target = resolve_device(args.device)
    for precision in space.precisions or (args.precision,):
        check_runtime(args.backend, precision, target.torch_device)
    label = target.label
    kind, supernet_path = parse_accuracy(args.accuracy)
    sampler, feasible_grid = choose_sampler(args.sampler, kind)
    trials = trial_count(args.trials, sampler, space, args.quick)
    try:  # a bad --proxy-data fails here, in one line, before the study opens
        build_dataset(args.proxy_data, "train", what="proxy data")
    except DataError as exc:
        raise UsageError(str(exc), field=exc.field) from None
    proxy_device = resolve_device(args.proxy_device, profiles=False, what="proxy device").torch_device
    crop = check_size(args.proxy_height, args.proxy_width, "proxy crop", exact=True)
    proxy = proxy_config(proxy_steps(args.proxy_steps, args.quick), str(proxy_device), args.proxy_data, crop, args.quick)
    resolution = f"{args.height}x{args.width}"
    short = label.split(":", 1)[-1]
    prefix = safe_name(args.names or f"{short}-{args.budget_ms:g}ms", "variant names")
    output_folder(args.out)  # before any trial runs: a file in its place or a read-only folder fails now
    report = cli.Reporter(args.json)
    if kind == "supernet":
        accuracy, covered = _supernet(args, space, base, target, report.say)
        # the sampler draws only what the supernet can score: the pairs within its widths
        space = space.up_to(dict(zip(RATIO_KEYS, accuracy.trained.settings.widest)))
        if sampler == "grid" and not args.trials:
            trials = grid_size(space)
        constant = accuracy.constant_epe()
    else:
        accuracy = ProxyAccuracy(proxy)
        constant = constant_epe(proxy, base.max_disp)
    name = args.study_name or study_name(space, label, args.budget_ms, args.height, args.width, accuracy, args.backend,
                                         args.precision, args.quick)
    study_folder(args.out, name)  # where the export goes: refused now, not after the trials, if it cannot be
    settings = SearchSettings(args.budget_ms, label, resolution, space.name, accuracy.settings(), args.prune_factor)
    if not math.isfinite(constant):
        raise UsageError(f"--proxy-data {args.proxy_data}: a constant guess scores EPE {constant} on its validation "
                         "frames: they have no valid ground truth to score candidates on")
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = make_storage(args.storage, args.heartbeat_interval, args.grace_period)
    with storage_lock(storage, f"queue:{name}"):  # workers starting together queue each candidate once
        study, created = open_study(storage, name, make_sampler(sampler, args.seed, space), settings)
        record_accuracy(study, constant, accuracy)
        if feasible_grid:
            per_pair = len(space.precisions or (None,))
            trials = feasible_grid_trials(args.trials, len(covered), space, args.quick)
            queued = queue_pairs(study, covered[: -(-trials // per_pair)], space.precisions)
            if queued:
                report.say(f"queued the {queued} pairs that could meet the budget, fastest first (every one is scored)")
        elif created and sampler != "grid" and not args.no_published:
            queued = enqueue_published(study, space, base)
            if queued:
                report.say(f"queued the published variants inside the space first: {', '.join(queued)}")
        retried = requeue_interrupted(study)
        if retried:
            report.say(f"resuming: queued the parameters of interrupted trial(s) {', '.join(map(str, retried))} again")
    logging.getLogger("fadnet_nas").setLevel(logging.WARNING)
    scored_by = (f"supernet {accuracy.supernet_hash} on {accuracy.score_samples} validation pairs" if kind == "supernet" else
                 f"proxy {proxy.steps} steps over 4 rounds at {proxy.crop[0]}x{proxy.crop[1]}, batch {proxy.batch_size}")
    runs_as = f"{args.backend}/{'+'.join(space.precisions or (args.precision,))}"
    report.say(f"study {name!r} in {args.storage}: {trials} trials ({sampler}), budget {args.budget_ms:g} ms on {label} ({runs_as}) "
               f"at {resolution}, scored by the {scored_by} (a constant guess scores EPE "
               f"{study.user_attrs['proxy_constant_epe']:.3f})")
    objective = SearchObjective(space, base, args.budget_ms, target, args.height, args.width, proxy, storage,
                                args.prune_factor, prefix, poll_s=min(2.0, float(args.heartbeat_interval)),
                                log=report.say, accuracy=accuracy, backend=args.backend, precision=args.precision)
    run_search(study, objective, trials, args.timeout, progress=not args.no_progress, max_failures=args.max_failures)
    weights = accuracy.weights if kind == "supernet" else None
    source = f"supernet {accuracy.supernet_hash}" if kind == "supernet" else None
    report.report(*export_report(study, export_study(study, args.out, prefix, args.tiers, weights=weights,
                                                     weights_source=source)))
    return EXIT_OK


def _supernet(args: argparse.Namespace, space: SearchSpace, base: Spec, target: Target,
              log: Callable[[str], None]) -> tuple[SupernetAccuracy, list[tuple[int, int]]]:
    """The search's supernet and the pairs it covers: found, given or trained."""
    if args.supernet_max_ratios:
        pairs = pairs_up_to(space, base, args.supernet_max_ratios, "supernet max ratios")
    else:
        pairs = supernet_pairs(space, base, target, args.budget_ms, args.height, args.width, args.backend, args.precision)
    if not pairs:
        pairs = [min(ratio_pairs(space, base), key=lambda p: (p[0] * p[1], p))]  # nothing can meet it: the export says so
    sandwich = Sandwich(args.supernet_random_subnets, args.supernet_distill, args.supernet_warmup, args.supernet_upper)
    device = str(resolve_device(args.supernet_device, profiles=False, what="supernet device").torch_device)
    settings = supernet_settings(base, pairs, args.proxy_data, args.supernet_steps, sandwich, args.supernet_input_scaling,
                                 supernet_amp(args.supernet_amp, device), args.supernet_grad_clip, args.quick,
                                 args.supernet_schedule, args.supernet_seed)
    root = args.supernet_root or Path(args.out) / "supernets"
    accuracy = supernet_accuracy(settings, args.accuracy.partition(":")[2] or None, root, device, not args.no_progress, log,
                                 score_samples(args.supernet_score_samples, args.quick))
    return accuracy, [p for p in pairs if accuracy.covers(base.replace(encoder_ratio=p[0], decoder_ratio=p[1]))]


console = cli.console(main)

if __name__ == "__main__":
    console()
