"""``python -m fadnet_nas.export``: re-export a study's best.yaml, Pareto variants and plot into ``<out>/<study>/``.

    python -m fadnet_nas.export --study-name NAME --tiers 25,40,66
    python -m fadnet_nas.export --storage sqlite:///studies/fadnet.db --study-name NAME --names my-agx -o exports
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

import optuna

from .. import cli
from ..errors import EXIT_OK, CheckpointError, UsageError
from ..files.names import output_folder, safe_name
from ..search.accuracy import SupernetAccuracy
from ..search.export import export_report, export_study
from ..search.study import DEFAULT_STORAGE, make_storage
from ..supernet.store import open_trained


def build_parser() -> argparse.ArgumentParser:
    p = cli.parser("python -m fadnet_nas.export", __doc__.split("\n\n")[0])
    p.add_argument("--storage", default=DEFAULT_STORAGE, help="Optuna storage URL")
    p.add_argument("--study-name", required=True, help="the study to export")
    cli.add_common_arguments(p, out="folder of the studies' exports: the study's go to <out>/<study>/ (best.yaml, the "
                                    "named variants, pareto.png), and <out>/best.yaml and variants.json become copies "
                                    "of them", out_default="studies", json_output=True)
    cli.add_export_arguments(p)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    storage = make_storage(args.storage, create=False)
    try:
        study = optuna.load_study(study_name=args.study_name, storage=storage)
    except KeyError:
        names = [s.study_name for s in optuna.get_all_study_summaries(storage)]
        raise UsageError(f"--study-name: no study {args.study_name!r} in {args.storage} "
                         f"(studies: {', '.join(names) or 'none'})") from None
    settings = study.user_attrs.get("settings", {})
    default = f"{str(settings.get('device', 'search')).split(':', 1)[-1]}-{settings.get('budget_ms', 0):g}ms"
    prefix = safe_name(args.names or default, "variant names")
    output_folder(args.out)
    report = cli.Reporter(args.json)
    weights, source = None, None
    folder = study.user_attrs.get("supernet_folder")
    if study.user_attrs.get("accuracy_source") == "supernet" and folder:
        try:  # the variants inherit their weights from the study's supernet, as the search exported them
            accuracy = SupernetAccuracy(open_trained(folder))
            weights, source = accuracy.weights, f"supernet {accuracy.trained.content_hash}"
        except CheckpointError as exc:
            report.say(f"warning: the study's supernet is not readable ({exc}); exporting specs without weights")
    report.report(*export_report(study, export_study(study, args.out, prefix, args.tiers, weights=weights,
                                                     weights_source=source)))
    return EXIT_OK


console = cli.console(main)

if __name__ == "__main__":
    console()
