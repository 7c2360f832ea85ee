"""Fidelity of the supernet as the search's accuracy estimate, beside the old per-candidate proxy.

For each spec it measures, on the embedded synthetic data:
- the **reference**: a standalone run of the spec from scratch (the synthetic four-round schedule scaled
  to ``--ref-steps``) at the supernet's crop, validated on the supernet's validation pairs;
- the **supernet score**: the spec sliced out of one supernet (the search's default settings, or
  ``--supernet-steps``), BN recalibrated, validated on the same pairs. The supernet covers the pairs
  the default search's would (those that could meet 66 ms on AGX) and the scored specs outside them
  (FADNet-S), so that every score is of a path the sandwich trains;
- the **proxy score**: the search's old estimate, a 160-step training at 64x128;
- with ``--ref-seeds 1,...``, the references again from other training seeds (initial weights and
  batch order; the same data): how well two standalone runs of the same length agree bounds what any
  estimate can reach against one of them.

With ``--val-samples N`` the references and the supernet are validated on N pairs instead of the supernet's 16
(the same trainings), and each pair's EPE is kept. ``--table`` also fits a noise model to the seeds' references
(:func:`_fidelity.reference_noise`): what a noiseless estimate could reach against their mean.

It reports Kendall's tau of each estimate against the references, the CPU-seconds of each approach,
how often a wider subnet (E' >= E, D' >= D) scores worse than a narrower one, and whether the
published variants among the specs come out in the paper's order. Finished runs are kept in
``--results`` (JSON) as they finish, so a stopped benchmark resumes where it was. ``--shard I/N`` runs
every N-th standalone run only (from the I-th): N processes of one thread each share the CPU's cores
and one results file (each save merges, under a lock, what the others have written).

    python benchmarks/bench_supernet_fidelity.py [--specs 1:1,2:1,...] [--ref-steps 800] [--table]
    python benchmarks/bench_supernet_fidelity.py --keep-supernet --threads 1 --shard 0/2 &  # and --shard 1/2
"""

from __future__ import annotations

import argparse
import fcntl
import json
import os
import time
from collections.abc import Callable
from pathlib import Path

import torch
from _fidelity import disattenuated_correlation, kendall_tau, reference_noise
from torch.utils.data import Dataset, Subset
from tqdm import tqdm

import fadnet_nas
from fadnet_nas.cost import resolve_device
from fadnet_nas.cost.calibration import parse_ratio_pairs
from fadnet_nas.evaluation import constant_guess, evaluate
from fadnet_nas.files import atomic_write_text
from fadnet_nas.search.accuracy import supernet_pairs
from fadnet_nas.search.proxy import ProxyConfig, proxy_datasets, proxy_epe, proxy_model
from fadnet_nas.spec import Spec, load_space
from fadnet_nas.spec.space import resolve_space_path
from fadnet_nas.supernet.store import AMP_CHOICES, SupernetSettings, datasets, train_supernet
from fadnet_nas.supernet.training import UPPERS, Sandwich
from fadnet_nas.training import TRAINING_REVISION

#: Twelve pairs over the supernet of the default search (66 ms on AGX: E, D up to 6), with FADNet-T (2, 1)
#: and FADNet-S (4, 4) among them.
DEFAULT_SPECS = "1:1,1:3,1:6,2:1,2:2,2:4,3:1,3:3,4:1,4:4,5:2,6:1"
#: (E, D) of the published variants, in the paper's order of EPE (most accurate first)
PUBLISHED = {(16, 16): "fadnet++", (8, 8): "fadnet-m", (4, 4): "fadnet-s", (2, 1): "fadnet-t"}


def _wider_worse(scores: dict[tuple[int, int], float], tolerance: float) -> tuple[int, int]:
    """(pairs where a wider subnet scores worse by more than ``tolerance`` (relative), comparable pairs)."""
    worse = total = 0
    for a, sa in scores.items():
        for b, sb in scores.items():
            if a != b and a[0] >= b[0] and a[1] >= b[1]:
                total += 1
                worse += sa > sb * (1 + tolerance)
    return worse, total


def _in_paper_order(published: list[tuple[tuple[int, int], float]]) -> bool:
    """Whether (pair, EPE) of published variants, listed in the paper's order, have rising EPEs."""
    return all(a[1] < b[1] for a, b in zip(published, published[1:]))


def _seed_runs(results: dict) -> dict[str, dict]:
    """Every training seed's references, seed 0 (``reference``) first."""
    return {"0": results["reference"], **results.get("reference_seeds", {})}


def table(results: dict, pairs: list[tuple[int, int]]) -> str:
    seeds = sorted(results.get("reference_seeds", {}), key=int)
    rows = ["| E | D | reference EPE | x constant | " + "".join(f"seed {k} | " for k in seeds) + "supernet EPE | proxy EPE |",
            "|---|---|---|---|" + "---|" * len(seeds) + "---|---|"]
    constant = results.get("constant_epe")
    for e, d in pairs:
        ref = results["reference"].get(f"{e}:{d}")
        again = [results["reference_seeds"][k].get(f"{e}:{d}") for k in seeds]
        sn = results["supernet"]["scores"].get(f"{e}:{d}") if results.get("supernet") else None
        px = results["proxy"].get(f"{e}:{d}")
        name = f" ({PUBLISHED[(e, d)]})" if (e, d) in PUBLISHED else ""

        def fmt(r: dict | float | None) -> str:
            value = r["epe"] if isinstance(r, dict) else r
            return "-" if value is None else f"{value:.3f}"
        ratio = f"{ref['epe'] / constant:.2f}" if ref and constant else "-"
        rows.append(f"| {e} | {d}{name} | {fmt(ref)} | {ratio} | " + "".join(f"{fmt(r)} | " for r in again)
                    + f"{fmt(sn)} | {fmt(px)} |")
    return "\n".join(rows)


def summary(results: dict, pairs: list[tuple[int, int]]) -> list[str]:
    keys = [f"{e}:{d}" for e, d in pairs]
    have = [k for k in keys if k in results["reference"]]
    ref = [results["reference"][k]["epe"] for k in have]
    lines = []
    constant = results.get("constant_epe")
    if constant:
        beat = sum(r <= 0.75 * constant for r in ref)
        lines.append(f"constant guess EPE {constant:.3f}; {beat} of {len(ref)} references beat it by >= 25 %")
    sn_scores = results.get("supernet", {}).get("scores", {})
    sn = results.get("supernet", {})
    if sn:
        lines.append(f"supernet: trained in {sn.get('train_wall_s') or float('nan'):.0f} s wall"
                     + (f" ({sn['train_cpu_s']:.0f} CPU-s)" if sn.get("train_cpu_s") else "")
                     + f", {len(sn_scores)} scores in {sn['score_cpu_s']:.0f} CPU-s")
    for label, scores, seconds in (("supernet", sn_scores, sn.get("cpu_s")),
                                   ("proxy", {k: v["epe"] for k, v in results["proxy"].items()},
                                    sum(v["cpu_s"] for v in results["proxy"].values()) or None)):
        both = [k for k in have if k in scores]
        if len(both) >= 3:
            tau = kendall_tau([scores[k] for k in both], [results["reference"][k]["epe"] for k in both])
            lines.append(f"{label}: Kendall tau {tau:.2f} against the references on {len(both)} specs"
                         + (f", {seconds:.0f} CPU-s in all" if seconds else ""))
        # the yardstick: references trained long enough to beat the constant guess by >= 25 %
        learnt = [k for k in both if constant and results["reference"][k]["epe"] <= 0.75 * constant]
        if 3 <= len(learnt) < len(both):
            tau = kendall_tau([scores[k] for k in learnt], [results["reference"][k]["epe"] for k in learnt])
            lines.append(f"{label}: Kendall tau {tau:.2f} against the {len(learnt)} references that beat the constant "
                         "guess by >= 25 %")
    if sn_scores:
        by_pair = {tuple(map(int, k.split(":"))): v for k, v in sn_scores.items()}
        for tol in (0.0, 0.02):
            worse, total = _wider_worse(by_pair, tol)
            lines.append(f"supernet: a wider subnet scores worse than a narrower one in {worse} of {total} comparable "
                         f"pairs (tolerance {tol:.0%})")
        published = [(p, by_pair[p]) for p in PUBLISHED if p in by_pair]
        if len(published) >= 2:
            in_order = _in_paper_order(published)
            names = ", ".join(f"{PUBLISHED[p]} {s:.3f}" for p, s in published)
            lines.append(f"published variants by the supernet: {names}: {'in' if in_order else 'NOT in'} the paper's order")
    by_ref = {tuple(map(int, k.split(":"))): results["reference"][k]["epe"] for k in have}
    worse, total = _wider_worse(by_ref, 0.0)
    lines.append(f"references: a wider spec scores worse than a narrower one in {worse} of {total} comparable pairs")
    published = [(p, by_ref[p]) for p in PUBLISHED if p in by_ref]
    if len(published) >= 2:
        in_order = _in_paper_order(published)
        names = ", ".join(f"{PUBLISHED[p]} {s:.3f}" for p, s in published)
        lines.append(f"published variants by the references: {names}: {'in' if in_order else 'NOT in'} the paper's order")
    for seed, runs in sorted(results.get("reference_seeds", {}).items(), key=lambda kv: int(kv[0])):
        both = [k for k in have if k in runs]
        if len(both) >= 3:
            tau = kendall_tau([runs[k]["epe"] for k in both], [results["reference"][k]["epe"] for k in both])
            lines.append(f"references of training seed {seed}: Kendall tau {tau:.2f} against seed 0's on {len(both)} specs "
                         "(two standalone runs of the same spec and length: a ceiling for any estimate)")
            by_seed = {tuple(map(int, k.split(":"))): runs[k]["epe"] for k in both}
            worse, total = _wider_worse(by_seed, 0.0)
            published = [(p, by_seed[p]) for p in PUBLISHED if p in by_seed]
            order = ""
            if len(published) >= 2:
                in_order = _in_paper_order(published)
                order = "; " + ", ".join(f"{PUBLISHED[p]} {v:.3f}" for p, v in published) + (" in" if in_order else " NOT in")
                order += " the paper's order"
            lines.append(f"references of training seed {seed}: a wider spec scores worse in {worse} of {total} comparable pairs{order}")
            for label, scores in (("supernet", sn_scores), ("proxy", {k: v["epe"] for k, v in results["proxy"].items()})):
                with_score = [k for k in both if k in scores]
                if len(with_score) >= 3:
                    mean = [(runs[k]["epe"] + results["reference"][k]["epe"]) / 2 for k in with_score]
                    tau_seed = kendall_tau([scores[k] for k in with_score], [runs[k]["epe"] for k in with_score])
                    tau_mean = kendall_tau([scores[k] for k in with_score], mean)
                    lines.append(f"{label}: Kendall tau {tau_seed:.2f} against seed {seed}'s references, {tau_mean:.2f} against "
                                 f"the mean of seeds 0 and {seed}")
    ref_s = sum(results["reference"][k]["cpu_s"] for k in have)
    lines.append(f"references: {ref_s:.0f} CPU-s for {len(have)} runs")
    return lines


def reference_sets(results: dict, keys: list[str]) -> dict[str, dict[str, float]]:
    """The references to rank against: each seed's, and (with two or more seeds) their mean, over the specs all seeds have."""
    seeds = _seed_runs(results)
    common = [k for k in keys if all(k in runs for runs in seeds.values())]
    sets = {f"seed {s}": {k: runs[k]["epe"] for k in keys if k in runs} for s, runs in sorted(seeds.items(), key=lambda kv: int(kv[0]))}
    if len(seeds) >= 2:
        label = "mean of seeds " + ", ".join(sorted(seeds, key=int))
        sets[label] = {k: sum(runs[k]["epe"] for runs in seeds.values()) / len(seeds) for k in common}
    return sets


def comparison(results: dict, estimates: dict[str, dict[str, float]], pairs: list[tuple[int, int]]) -> str:
    """Kendall tau of each estimate (a column) against each reference set (a row), and the published order.

    A seed's references as an estimate are not ranked against themselves, and against the mean of the
    *other* seeds in the mean's row: how well one more standalone run agrees, the ceiling for any estimate.
    """
    keys = [f"{e}:{d}" for e, d in pairs]
    sets = reference_sets(results, keys)
    seeds = _seed_runs(results)
    rows = ["| Kendall tau against | " + " | ".join(estimates) + " |", "|---|" + "---|" * len(estimates)]
    for label, ref in sets.items():
        cells = []
        for name, scores in estimates.items():
            seed = name.removeprefix("references, seed ") if name.startswith("references, seed ") else None
            if seed is not None and label == f"seed {seed}":
                cells.append("-")
                continue
            against = ref
            if seed is not None and label.startswith("mean"):  # a seed against the mean of the *other* seeds
                rest = [runs for s, runs in seeds.items() if s != seed]
                against = {k: sum(r[k]["epe"] for r in rest) / len(rest) for k in ref}
            both = [k for k in keys if k in against and k in scores]
            cells.append(f"{kendall_tau([scores[k] for k in both], [against[k] for k in both]):.2f}" if len(both) >= 3 else "-")
        rows.append(f"| {label} ({len(ref)} specs) | " + " | ".join(cells) + " |")
    cells = []
    for scores in estimates.values():
        published = [(p, scores[f"{p[0]}:{p[1]}"]) for p in PUBLISHED if f"{p[0]}:{p[1]}" in scores]
        cells.append("-" if len(published) < 2 else
                     "yes" if _in_paper_order(published) else "no")
    rows.append("| published variants in the paper's order | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def noise_lines(results: dict, estimates: dict[str, dict[str, float]], pairs: list[tuple[int, int]]) -> list[str]:
    """What the references' seed-to-seed noise allows (:func:`_fidelity.reference_noise`), and each
    estimate's correlation with the references' mean before and after correcting for that noise."""
    seeds = _seed_runs(results)
    keys = [f"{e}:{d}" for e, d in pairs if all(f"{e}:{d}" in runs for runs in seeds.values())]
    if len(seeds) < 2 or len(keys) < 3:
        return []
    order = sorted(seeds, key=int)
    epes = [[seeds[s][k]["epe"] for s in order] for k in keys]
    model = reference_noise(epes)
    sim = model.simulate()
    mean = [sum(row) / len(row) for row in epes]
    others = "run vs others' mean"  # a key of ReferenceNoise.simulate

    def fmt(name: str) -> str:
        m, lo, hi = sim[name]
        return f"{m:.2f} (10-90 %: {lo:.2f}-{hi:.2f})"
    lines = [f"references' noise ({len(keys)} specs, {len(order)} seeds, log EPE): spread over specs {model.spread:.3f}, "
             f"one run's noise {model.noise:.3f}; reliability of one run {model.reliability(1):.2f}, "
             f"of the {len(order)}-seed mean {model.reliability(len(order)):.2f}",
             f"the fitted model, simulated: one run against another tau {fmt('run vs run')}, one run against the other "
             f"seeds' mean {fmt(others)}, a noiseless estimate against the {len(order)}-seed mean "
             f"{fmt('truth vs mean')} (the ceiling of any estimate)",
             f"one more standalone run of each spec: correlation {model.reliability(1) ** 0.5:.2f} with noiseless references "
             "(the square root of one run's reliability)"]
    for name, scores in estimates.items():
        if name.startswith("references, seed ") or not all(k in scores for k in keys):
            continue
        r, corrected = disattenuated_correlation([scores[k] for k in keys], mean, model)
        lines.append(f"{name}: Pearson r {r:.2f} of log EPE against the {len(order)}-seed mean; {corrected:.2f} corrected for "
                     "the references' noise (the estimate's correlation with noiseless references)")
    return lines


def estimates_of(results: dict, label: str, others: list[str]) -> dict[str, dict[str, float]]:
    """The supernet scores of ``results`` and of each other results file, the proxy's, and each reference seed's."""
    estimates = {label: results.get("supernet", {}).get("scores", {})}
    for other in others:
        estimates[Path(other).stem.removeprefix("supernet_fidelity_")] = json.loads(Path(other).read_text())["supernet"]["scores"]
    estimates["proxy"] = {k: v["epe"] for k, v in results["proxy"].items()}
    seeds = _seed_runs(results) if results.get("reference_seeds") else {}
    for seed, runs in sorted(seeds.items(), key=lambda kv: int(kv[0])):  # each seed's references as an estimate: the ceiling
        estimates[f"references, seed {seed}"] = {k: v["epe"] for k, v in runs.items()}
    return estimates


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--specs", default=DEFAULT_SPECS, help="E:D ratio pairs over the FADNet++ backbone")
    p.add_argument("--data", default="synthetic-sanity",
                   help="training and validation data of every run (default synthetic-sanity: the only embedded set on "
                        "which 12 standalone references learn to beat the constant guess by 25 %% within an hour on 2 cores)")
    p.add_argument("--ref-steps", type=int, default=600, help="steps of each standalone reference run")
    p.add_argument("--supernet-steps", type=int, default=600, help="steps of the supernet")
    p.add_argument("--ref-seeds", default="", metavar="S[,S...]",
                   help="train the references again from these training seeds (same data), to measure their own agreement")
    p.add_argument("--budget-ms", type=float, default=66.0,
                   help="the supernet covers the pairs that could meet this budget on --target, as the search's (66)")
    p.add_argument("--target", default="agx", help="device profile of --budget-ms (agx)")
    p.add_argument("--random-subnets", type=int, default=Sandwich.random_subnets)
    p.add_argument("--distill", type=float, default=Sandwich.distill)
    p.add_argument("--warmup", type=float, default=Sandwich.warmup)
    p.add_argument("--upper", choices=UPPERS, default=Sandwich.upper)
    p.add_argument("--budget-pairs-only", action="store_true",
                   help="cover only the budget's pairs, not also the scored specs outside them (FADNet-S at 66 ms)")
    p.add_argument("--input-scaling", type=float, default=SupernetSettings.input_scaling)
    p.add_argument("--amp", choices=tuple(AMP_CHOICES), default="auto", help="the supernet's mixed precision (on: bf16 on the CPU)")
    p.add_argument("--grad-clip", type=float, default=SupernetSettings.grad_clip, help="the supernet's gradient-norm clip")
    p.add_argument("--val-samples", type=int, default=None, metavar="N",
                   help="validate the references and the supernet's scores on the first N validation pairs (default: the "
                        "supernet's own, 16), each pair's EPE kept in --results; the training is the same whatever N")
    p.add_argument("--supernet-root", default="studies/supernets", help="where the supernet is trained or found")
    p.add_argument("--threads", type=int, default=min(2, os.cpu_count() or 1))
    p.add_argument("--device", default="cpu", help="torch device of every training and score (cpu, cuda)")
    p.add_argument("--results", default="benchmarks/results/supernet_fidelity.json", help="JSON of finished runs (resumed)")
    p.add_argument("--keep-supernet", action="store_true",
                   help="keep the supernet scores already in --results (train only the standalone runs still missing)")
    p.add_argument("--shard", default=None, metavar="I/N",
                   help="run only the standalone runs whose place in the job list is I modulo N (N processes share one "
                        "--results; needs its supernet scores already there: --keep-supernet)")
    p.add_argument("--table", action="store_true", help="print the table and summary of --results, run nothing")
    p.add_argument("--compare", nargs="*", default=[], metavar="RESULTS",
                   help="with --table: rank these results files' supernet scores too, against --results' references")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    pairs = parse_ratio_pairs(args.specs)
    path = Path(args.results)
    results = json.loads(path.read_text()) if path.is_file() else {"reference": {}, "proxy": {}}
    revision = results.get("settings", {}).get("training_revision", 1) if results["reference"] else TRAINING_REVISION
    if args.table:
        print(table(results, pairs))
        print("\n".join(summary(results, pairs)))
        estimates = estimates_of(results, "supernet", args.compare)
        print(comparison(results, estimates, pairs))
        print("\n".join(noise_lines(results, estimates, pairs)))
        return

    shard = _parse_shard(p, args.shard)
    if shard is not None and not (args.keep_supernet and results.get("supernet")):
        p.error(f"--shard needs the supernet's scores already in {path} and --keep-supernet (score it first, unsharded)")

    def save() -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path.with_name(path.name + ".lock"), "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)  # other shards' runs, written since this one read the file, are kept
            if path.is_file():
                _merge_runs(results, json.loads(path.read_text()))
            atomic_write_text(path, json.dumps(results, indent=2) + "\n")

    if revision != TRAINING_REVISION:  # its finished runs were trained by other code: resuming would mix the two
        raise SystemExit(f"{path}: holds runs of training revision {revision}, this code is {TRAINING_REVISION}; "
                         "give another --results")
    base = fadnet_nas.variant("fadnet++")
    space = load_space(resolve_space_path("ratio-pairs"))
    covered = tuple(supernet_pairs(space, base, resolve_device(args.target), args.budget_ms, 576, 960))
    if not args.budget_pairs_only:  # every scored spec is a trained path, not only a slice of wider ones
        covered = tuple(sorted(set(covered) | set(pairs)))
    settings = SupernetSettings(base, covered, data=args.data, steps=args.supernet_steps,
                                sandwich=Sandwich(args.random_subnets, args.distill, args.warmup, args.upper),
                                input_scaling=args.input_scaling, amp=AMP_CHOICES[args.amp], grad_clip=args.grad_clip)
    val_samples = args.val_samples or settings.val_samples
    if results["reference"] and results.get("settings", {}).get("val_samples", settings.val_samples) != val_samples:
        raise SystemExit(f"{path}: its runs were validated on {results['settings'].get('val_samples', settings.val_samples)} "
                         f"pairs, not --val-samples {val_samples}; give another --results")
    if results["reference"] and results.get("settings", {}).get("ref_steps", args.ref_steps) != args.ref_steps:
        raise SystemExit(f"{path}: its references were trained for {results['settings']['ref_steps']} steps, not "
                         f"--ref-steps {args.ref_steps}; give another --results")
    _, val = datasets(settings, val_samples)
    results["constant_epe"] = constant_guess(val, args.data, base.max_disp, val_samples).epe
    results["settings"] = {"training_revision": TRAINING_REVISION, "val_samples": val_samples,
                           "data": args.data, "ref_steps": args.ref_steps, "supernet": settings.to_dict(), "threads": args.threads,
                           "device": args.device, "proxy": {"steps": ProxyConfig.steps, "crop": list(ProxyConfig.crop)}}

    # the supernet (trained once, or found: its manifest holds what its training cost) and its scores
    if not (args.keep_supernet and results.get("supernet")):
        _supernet_scores(results, settings, pairs, args, val_samples)
        save()
    _standalone_runs(results, settings, pairs, base, args, save, val, val_samples, shard)
    print(table(results, pairs))
    print("\n".join(summary(results, pairs)))
    estimates = estimates_of(results, "supernet", [])
    print(comparison(results, estimates, pairs))
    print("\n".join(noise_lines(results, estimates, pairs)))


def _parse_shard(parser: argparse.ArgumentParser, text: str | None) -> tuple[int, int] | None:
    if text is None:
        return None
    try:
        index, count = (int(part) for part in text.split("/"))
    except ValueError:
        parser.error(f"--shard {text!r}: give I/N, e.g. 0/2")
    if not 0 <= index < count:
        parser.error(f"--shard {text!r}: I must be in 0..N-1")
    return index, count


def _merge_runs(results: dict, on_disk: dict) -> None:
    """Add to ``results`` the standalone runs that ``on_disk`` holds and it has not (another shard's)."""
    for kind in ("reference", "proxy"):
        for key, run in on_disk.get(kind, {}).items():
            results.setdefault(kind, {}).setdefault(key, run)
    for seed, runs in on_disk.get("reference_seeds", {}).items():
        for key, run in runs.items():
            results.setdefault("reference_seeds", {}).setdefault(seed, {}).setdefault(key, run)


def per_pair_epe(model: torch.nn.Module, val: Dataset, data: str, device: str, max_disp: float, count: int) -> list[float]:
    """EPE of each of the first ``count`` pairs of ``val``; their mean is :func:`evaluate`'s (per-image reduction)."""
    return [float(evaluate(model, Subset(val, [i]), data, device, max_disp).all.epe) for i in range(min(count, len(val)))]


def _supernet_scores(results: dict, settings: SupernetSettings, pairs: list[tuple[int, int]], args: argparse.Namespace,
                     val_samples: int) -> None:
    trained = train_supernet(settings, args.supernet_root, args.device, progress=True, report=True)
    train_cpu = trained.manifest.get("train_cpu_seconds_this_session")
    train_wall = trained.manifest.get("train_seconds_this_session")
    scorer = trained.scorer(args.device, val_samples)
    started = time.process_time()
    scores, per_pair = {}, {}
    for e, d in tqdm(pairs, desc="supernet scores"):
        per_pair[f"{e}:{d}"] = per_pair_epe(scorer.subnet(e, d), scorer.val_data, scorer.data_name, args.device,
                                           settings.base.max_disp, val_samples)
        scores[f"{e}:{d}"] = sum(per_pair[f"{e}:{d}"]) / len(per_pair[f"{e}:{d}"])
    score_cpu = time.process_time() - started
    results["supernet"] = {"hash": trained.content_hash, "scores": scores, "per_pair": per_pair, "train_cpu_s": train_cpu,
                           "train_wall_s": train_wall, "score_cpu_s": score_cpu,
                           "cpu_s": None if train_cpu is None else train_cpu + score_cpu}


def _standalone_runs(results: dict, settings: SupernetSettings, pairs: list[tuple[int, int]], base: Spec, args: argparse.Namespace,
                     save: Callable[[], None], val: Dataset, val_samples: int, shard: tuple[int, int] | None = None) -> None:
    seeds = [int(s) for s in args.ref_seeds.split(",") if s.strip()]
    jobs = ([("proxy", 0, e, d) for e, d in pairs] + [("reference", 0, e, d) for e, d in pairs]
            + [("reference", s, e, d) for s in seeds for e, d in pairs])
    if shard is not None:
        jobs = jobs[shard[0]::shard[1]]
    for kind, seed, e, d in tqdm(jobs, desc="standalone runs", unit="run"):
        key = f"{e}:{d}"
        done = results[kind] if seed == 0 else results.setdefault("reference_seeds", {}).setdefault(str(seed), {})
        if key in done:
            continue
        spec = base.replace(name=f"e{e}d{d}", encoder_ratio=e, decoder_ratio=d)
        config = (ProxyConfig(data=args.data) if kind == "proxy" else
                  ProxyConfig(steps=args.ref_steps, crop=settings.crop, batch_size=settings.batch_size,
                              train_samples=settings.train_samples, val_samples=settings.val_samples, data=args.data))
        config = ProxyConfig(**{**config.__dict__, "device": args.device})
        started = time.process_time()
        if kind == "proxy":  # the search's old estimate, validated as the search did
            done[key] = {"epe": proxy_epe(spec, config), "cpu_s": time.process_time() - started, "steps": config.steps, "seed": seed}
        else:  # the same data (seed 0's), the seed's initialisation and batch order
            train, _ = proxy_datasets(config)
            model = proxy_model(spec, ProxyConfig(**{**config.__dict__, "seed": seed}), train)
            per_pair = per_pair_epe(model, val, args.data.split(":")[0], args.device, spec.max_disp, val_samples)
            done[key] = {"epe": sum(per_pair) / len(per_pair), "cpu_s": time.process_time() - started, "steps": config.steps,
                         "seed": seed, "per_pair": per_pair}
        save()
        tqdm.write(f"{kind} E={e} D={d} seed {seed}: EPE {done[key]['epe']:.3f}")


if __name__ == "__main__":
    main()
