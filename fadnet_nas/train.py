"""``python -m fadnet_nas.train``: train a spec with the four-round FADNet++ schedule.

``--spec S`` trains one network; ``--front FOLDER`` trains every variant a study exported (listed
in ``FOLDER/variants.json``), one run folder each, starting each from its search weights, and
continues where it stopped when run again.

Examples::

    python -m fadnet_nas.train --spec spaces/fadnet-t.yaml                 # synthetic data, ~9 min on 2 cores
    python -m fadnet_nas.train --spec studies/best.yaml --data sceneflow:/data/sceneflow --height 384 --width 768
    python -m fadnet_nas.train --spec fadnet-t -o runs/t --resume          # continue a stopped run
    python -m fadnet_nas.train --spec studies/best.yaml --init studies/best.pth   # start from trained weights
    python -m fadnet_nas.train --front studies/ --data sceneflow:/data/sceneflow  # the latest search's variants
    python -m fadnet_nas.train --front studies/NAME --data sceneflow:/data/sceneflow  # those of study NAME
    torchrun --nproc_per_node 2 -m fadnet_nas.train --spec fadnet-t --steps 20   # DDP
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import os
import signal
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import torch
import torch.distributed as dist
from torch.utils.data import Dataset

from . import cli
from .cost import resolve_device
from .cost.memory import memory_problem
from .data import DATA_HELP, EvalTransform, SyntheticConfig, build_dataset, dataset_entry, parse_data_spec
from .errors import EXIT_INTERRUPTED, EXIT_OK, UsageError
from .files.names import output_folder, safe_name
from .spec import check_size, resolve_spec
from .supernet.store import AMP_CHOICES
from .training import (
    BUILTIN,
    TRAIN_BACKENDS,
    Front,
    TrainConfig,
    Trainer,
    dump_schedule,
    front_table,
    load_front,
    load_schedule,
    plan_front,
    summary_table,
    train_front,
)

#: DataLoader worker processes: more than a machine has cores only thrashes it
WORKERS = cli.int_range(0, 256)


def build_parser() -> argparse.ArgumentParser:
    p = cli.parser("python -m fadnet_nas.train", __doc__)
    what = p.add_mutually_exclusive_group(required=True)
    cli.add_spec_argument(what)
    what.add_argument("--front", metavar="FOLDER", default=None,
                      help="instead of --spec: train every variant of FOLDER/variants.json (written by the search's "
                           "export: studies/NAME for study NAME, studies/ for the latest search) with these options, "
                           "in order, each into <out>/<variant name>/ and from its listed weights (as --init) where it "
                           "has any; rerun to continue: finished variants are skipped, stopped ones resumed. Ends with a "
                           "table of search and trained EPE")
    cli.add_common_arguments(p, size=(None, None),
                             size_help="the training crop, multiples of 64; default 128x256 on synthetic data, else 384x768",
                             device="auto", device_help="where to train (under torchrun, auto is the process's local GPU)",
                             out="run folder for checkpoints and metrics; default runs/<spec name>; with --front the "
                                 "folder of the variants' run folders, default runs/<study>",
                             progress=True, json_output=True)
    p.add_argument("--data", default="synthetic", help=DATA_HELP)
    p.add_argument("--val-data", default=None, help="validation data (same syntax); default: the val split of --data")
    p.add_argument("--schedule", default=None,
                   help=f"schedule YAML file or built-in ({', '.join(BUILTIN)}); default: synthetic for synthetic data, else sceneflow")
    length = p.add_mutually_exclusive_group()
    length.add_argument("--epochs", type=cli.positive_int, default=None,
                        help="set every round to this many epochs (the lr decay is compressed in proportion)")
    length.add_argument("--steps", type=cli.positive_int, default=None,
                        help="set every round to this many optimizer steps (the lr decay is compressed in proportion)")
    p.add_argument("--batch-size", type=cli.positive_int, default=4, help="samples per step per process")
    p.add_argument("--resume", action="store_true",
                   help="continue from <out>/last.pth exactly where it stopped (--front always does)")
    p.add_argument("--init", metavar="FILE", default=None,
                   help="start from the weights in FILE instead of random ones: a final.pth or last.pth of a run, a "
                        "save_checkpoint file or a released FADNet++ .pth; a file that records a spec must record "
                        "--spec's network. Recorded in last.pth, so --resume needs it no more (and refuses it); "
                        "not with --front (variants.json names each variant's weights)")
    p.add_argument("--trust-checkpoint", action="store_true",
                   help="UNSAFE: let --resume and --init load a checkpoint that holds arbitrary Python objects "
                        "(loading such a file can run code); only for files whose source you trust")
    p.add_argument("--seed", type=cli.seed, default=0, help="seed of data order, augmentation and initial weights")
    p.add_argument("--workers", type=WORKERS, default=0, help="DataLoader worker processes (0: load in the training process)")
    p.add_argument("--batch-helpers", type=cli.nonneg_int, default=None,
                   help="with --workers 0: processes that make each batch's samples together with the training process "
                        "when the step needs them (the same batches to the bit); default: one fewer than the intra-op "
                        "threads (torch.get_num_threads()), at most one fewer than the batch size; 0: none")
    p.add_argument("--val-samples", type=cli.nonneg_int, default=50, help="validation pairs scored after every epoch (0 = none)")
    p.add_argument("--amp", choices=tuple(AMP_CHOICES), default="auto",
                   help="mixed precision: auto (fp16 on CUDA, fp32 on the CPU), on (also bf16 on the CPU), off")
    cli.add_deprecated_alias(p, "--no-amp", "--amp off", "amp", value="off")
    p.add_argument("--independent-jitter", action="store_true", help="colour-jitter the two views independently")
    p.add_argument("--train-backend", choices=TRAIN_BACKENDS, default="eager",
                   help="eager, or compiled: forward and backward through torch.compile (fuses the elementwise work; "
                        "compiles on the first steps, which takes minutes on a few CPU cores)")
    return p


def _device(value: str, local_rank: int) -> str:
    device = resolve_device(value, profiles=False).torch_device
    if value == "auto" and device.type == "cuda":
        return f"cuda:{local_rank}"
    return str(device)


def _check_init(args: argparse.Namespace) -> None:
    if args.init is None:
        return
    if args.front is not None:
        raise UsageError("--init: not with --front; variants.json names the weights each variant starts from")
    if args.resume:
        raise UsageError("--init: not with --resume; the run's last.pth already holds its weights and records "
                         "the file it started from")
    if not Path(args.init).is_file():
        raise UsageError(f"--init {args.init}: no such file")


def _stop_on_sigint(current: list[Trainer | None], rank: int) -> Callable[..., object] | int | None:
    """Ctrl-C asks the current trainer to stop after its step (a second one at once); returns the old handler."""
    def on_sigint(signum: int, frame: object) -> None:
        trainer = current[0]
        if trainer is None:
            raise KeyboardInterrupt
        first = not trainer.stop_requested
        if trainer.request_stop():
            raise KeyboardInterrupt
        if rank == 0:
            print("stopping after this step (Ctrl-C again to stop at once) ..." if first else
                  "finishing this step's update first, then stopping ...", file=sys.stderr, flush=True)

    return signal.signal(signal.SIGINT, on_sigint)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    _check_init(args)
    if args.batch_helpers and args.workers:  # before anything is written
        raise UsageError(f"--batch-helpers: {args.batch_helpers} helpers need --workers 0 (DataLoader workers make the "
                         "batches ahead instead)")
    front = load_front(args.front) if args.front is not None else None
    spec = front.variants[0].spec if front else resolve_spec(args.spec)
    synthetic_only = all(dataset_entry(s.name).preset is not None for s in parse_data_spec(args.data))
    schedule = load_schedule(args.schedule or ("synthetic" if synthetic_only else "sceneflow"))
    if args.epochs is not None or args.steps is not None:
        schedule = schedule.with_length(epochs=args.epochs, steps=args.steps)
    default_h, default_w = (128, 256) if synthetic_only else (384, 768)
    size = check_size(default_h if args.height is None else args.height, default_w if args.width is None else args.width,
                      exact=True)
    if front:
        out = Path(args.out) if args.out else Path("runs") / safe_name(front.study, "the front's study name")
    else:
        out = Path(args.out) if args.out else Path("runs") / safe_name(spec.name, "spec name")
        if (out / "last.pth").exists() and not args.resume:
            raise UsageError(f"--out: {out} already holds a run; pass --resume to continue it or choose another --out")
        if args.resume and not (out / "last.pth").exists():
            raise UsageError(f"--resume: {out / 'last.pth'} does not exist")

    world_size = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    device = _device(args.device, local_rank)
    for checked in [v.spec for v in front.variants] if front else [spec]:
        problem = memory_problem(checked, *size, args.batch_size, device, "training")
        if problem:
            raise UsageError(f"--height/--width/--batch-size: {problem}; train on smaller crops or batches")
    if world_size > 1:
        if device.startswith("cuda"):
            torch.cuda.set_device(torch.device(device))
        dist.init_process_group("nccl" if device.startswith("cuda") else "gloo")

    synthetic = SyntheticConfig(height=size[0], width=size[1])
    train_data = build_dataset(args.data, "train", synthetic=synthetic, seed=args.seed)
    val_data = None
    if args.val_samples > 0:
        val_data = build_dataset(args.val_data or args.data, "val" if args.val_data is None else "all",
                                 EvalTransform(), synthetic=synthetic, seed=args.seed)
    if rank == 0:  # a file in its place or an unwritable folder fails now, not after the first epoch
        output_folder(out)
    config = TrainConfig(
        spec=spec, schedule=schedule, out_dir=out, batch_size=args.batch_size, crop_size=size, device=device,
        seed=args.seed, workers=args.workers, amp=AMP_CHOICES[args.amp],
        val_samples=args.val_samples or None, independent_jitter=args.independent_jitter, rank=rank,
        world_size=world_size, progress=not args.no_progress, data_name=parse_data_spec(args.data)[0].name,
        init=Path(args.init) if args.init else None, trust_checkpoint=args.trust_checkpoint,
        train_backend=args.train_backend, batch_helpers=args.batch_helpers,
    )
    report = cli.Reporter(args.json)
    say = report.say if rank == 0 else (lambda text="": None)
    current: list[Trainer | None] = [None]
    previous = _stop_on_sigint(current, rank)
    try:  # with --json, stdout holds only the result: the trainer's epoch lines go to stderr
        with contextlib.redirect_stdout(sys.stderr) if args.json else contextlib.nullcontext():
            if front:
                status, result = _train_front(args, front, config, train_data, val_data, current, say)
            else:
                status, result = _train_one(args, config, train_data, val_data, current, say)
    finally:  # main(argv) called in a process (a test, a notebook) leaves its Ctrl-C handling as it was
        signal.signal(signal.SIGINT, previous)
        if world_size > 1:  # also after an error, which would otherwise leave the group to the interpreter's exit
            _leave_process_group(current)
    if result is not None and rank == 0:
        report.result(result)
    return status


def _leave_process_group(current: list[Trainer | None]) -> None:
    """End the run's process group without the teardown deadlock of Gloo under DDP.

    The last trainer's DistributedDataParallel wrapper holds the process group. Freed after
    ``destroy_process_group`` (when ``main`` returns), it would destroy the group from the
    Reducer's destructor, which keeps the GIL while it joins Gloo's worker threads, and a worker
    still releasing the tensors of the last collective waits for that GIL: the rank hangs after
    its last line (seen every time with torch 2.13 on a 2-core VM). Freed first, the wrapper only
    drops a reference, and ``destroy_process_group`` destroys the group with the GIL released.
    """
    current[0] = None
    gc.collect()  # the trainer and its wrapper, whatever reference cycle holds them
    dist.destroy_process_group()


def _train_one(args: argparse.Namespace, config: TrainConfig, train_data: Dataset, val_data: Dataset | None,
               current: list[Trainer | None], say: Callable[[str], None]) -> tuple[int, dict | None]:
    spec, schedule, out, size = config.spec, config.schedule, config.out_dir, config.crop_size
    trainer = Trainer(config, train_data, val_data)
    if args.resume:
        trainer.resume()
    if trainer.writes:
        out.mkdir(parents=True, exist_ok=True)
        dump_schedule(schedule, out / "schedule.yaml")
    say(f"training {spec.name} ({spec.content_hash}) on {args.data} with the {schedule.name} schedule "
        f"({len(schedule.rounds)} rounds), crop {size[0]}x{size[1]}, batch {config.batch_size}x{config.world_size}, "
        f"{config.device}{', AMP' if trainer.amp else ''}; run folder {out}")
    if trainer.init is not None:
        say(f"started from the weights in {trainer.init['path']} (sha256 {trainer.init['sha256']})")
    current[0] = trainer
    try:
        summaries = trainer.run()
    except KeyboardInterrupt:
        if trainer.main:
            print(f"interrupted: checkpoint saved to {trainer.checkpoint_path}; continue with --resume --out {out}",
                  file=sys.stderr)
        return EXIT_INTERRUPTED, None
    summary = trainer.finish()
    if trainer.main:
        say(summary_table(summaries))
        constant = trainer.constant
        if constant is not None and summaries and summaries[-1].val_epe is not None:
            ratio = summaries[-1].val_epe / constant.epe
            verdict = "it has learnt to match" if ratio < 0.75 else "it predicts little more than a typical disparity"
            say(f"best constant guess ({constant.value:.2f} px everywhere): val EPE {constant.epe:.3f}; "
                f"the model scores {ratio:.2f}x that: {verdict}")
        if len(trainer.skipped):
            say(f"skipped {len(trainer.skipped)} corrupt sample(s); see the warnings above")
        say(f"weights: {out / 'final.pth'}; metrics: {out / 'metrics.csv'}; learning curve: {out / 'learning_curve.png'}")
        if config.world_size > 1:
            say(f"ranks hold identical weights: {'yes' if summary['ranks_identical'] else 'NO'}")
    return EXIT_OK, summary


def _train_front(args: argparse.Namespace, front: Front, template: TrainConfig, train_data: Dataset,
                 val_data: Dataset | None, current: list[Trainer | None],
                 say: Callable[[str], None]) -> tuple[int, dict | None]:
    runs = plan_front(front, template.out_dir)
    counts = {status: sum(r.status == status for r in runs) for status in ("done", "resume", "new")}
    say(f"training the {len(runs)} variants of study {front.study!r} ({front.manifest}) on {args.data} with the "
        f"{template.schedule.name} schedule, crop {template.crop_size[0]}x{template.crop_size[1]}, batch "
        f"{template.batch_size}x{template.world_size}, {template.device}: {counts['done']} done, {counts['resume']} "
        f"to resume, {counts['new']} to start; run folders under {template.out_dir}")

    def on_trainer(trainer: Trainer | None) -> None:
        current[0] = trainer

    try:
        train_front(runs, template, train_data, val_data, on_trainer=on_trainer, say=say)
    except KeyboardInterrupt:
        stopped = current[0]
        if template.rank == 0:
            saved = f"{stopped.checkpoint_path} saved; " if stopped is not None else ""
            print(f"interrupted: {saved}run the same command again to continue (finished variants are skipped)",
                  file=sys.stderr)
        return EXIT_INTERRUPTED, None
    say(front_table(runs))
    return EXIT_OK, {"study": front.study, "manifest": str(front.manifest), "out": str(template.out_dir),
                     "variants": [r.to_dict() for r in runs]}


console = cli.console(main)

if __name__ == "__main__":
    console()
