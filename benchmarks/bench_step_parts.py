"""Parts of a training step, each against the plain version of it, alternating in one process (medians).

A whole step varies by 20-30 % from one process to the next on the shared VMs, more than most of these
parts change it; each part is timed here on its own, the two versions taking turns in the same process:

- ``optimizer``: torch's fused Adam against :class:`fadnet_nas.training.config.Adam` (one-dimensional views of
  channels_last tensors), on FADNet-T's parameters and on the main job's supernet's (17.5 M);
- ``average``: the weights' moving average (:class:`~fadnet_nas.training.average.WeightAverage`) of FADNet-T, with
  BN's integer counters one at a time (as before) and joined;
- ``faults``: a sandwich step's page faults and system time with glibc's malloc defaults and with
  :func:`fadnet_nas.cli.runner.keep_freed_memory` (two processes: the setting is the process's).

    python benchmarks/bench_step_parts.py [--parts optimizer,average,faults] [--repeats 30]
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
PARTS = ("optimizer", "average", "faults")


def _alternate(runs: dict, repeats: int, skip: int = 3) -> dict:
    """Each of ``runs`` (name -> callable) ``repeats`` times, taking turns; the median seconds of each after ``skip``."""
    times = {name: [] for name in runs}
    names = list(runs)
    for i in range(repeats + skip):
        for name in names[i % len(names):] + names[:i % len(names)]:
            start = time.perf_counter()
            runs[name]()
            if i >= skip:
                times[name].append(time.perf_counter() - start)
    return {name: statistics.median(t) for name, t in times.items()}


def _optimizer(repeats: int) -> dict:
    import torch

    import fadnet_nas
    from fadnet_nas.supernet.slicing import Supernet
    from fadnet_nas.training.config import Adam

    out = {}
    for label, build in (("fadnet-t", lambda: fadnet_nas.build_model(fadnet_nas.variant("fadnet-t"))),
                         ("supernet E6/D6 of fadnet++", lambda: Supernet(fadnet_nas.variant("fadnet++"), [(1, 1), (6, 6)]))):
        net = build().to(memory_format=torch.channels_last)
        twin = copy.deepcopy(net)
        settings = dict(lr=1e-3, amsgrad=True, fused=True)
        plain, ours = torch.optim.Adam(net.parameters(), **settings), Adam(twin.parameters(), **settings)
        for a, b in zip(net.parameters(), twin.parameters()):
            a.grad = torch.randn_like(a)
            b.grad = a.grad.clone()
        times = _alternate({"torch.optim.Adam": plain.step, "fadnet_nas Adam": ours.step}, repeats)
        same = all(torch.equal(a, b) for a, b in zip(net.parameters(), twin.parameters()))
        out[label] = {**{k: v * 1e3 for k, v in times.items()}, "unit": "ms", "same_to_the_bit": same,
                      "parameters_M": sum(p.numel() for p in net.parameters()) / 1e6}
    return out


def _average(repeats: int) -> dict:
    import torch

    import fadnet_nas
    from fadnet_nas.training import average as module

    net = fadnet_nas.build_model(fadnet_nas.variant("fadnet-t")).train().to(memory_format=torch.channels_last)
    joined, one_by_one = module.WeightAverage(net, 0.99, True), module.WeightAverage(net, 0.99, True)
    joined.update_parameters(net)
    one_by_one.update_parameters(net)

    def each(mine, theirs, decay):
        for a, b in zip(mine, theirs):
            a.copy_(a * decay + b * (1.0 - decay))

    def plain():
        real = module._average_integers
        module._average_integers = each
        try:
            one_by_one.update_parameters(net)
        finally:
            module._average_integers = real

    times = _alternate({"integers one by one": plain, "integers joined": lambda: joined.update_parameters(net)}, repeats)
    same = all(torch.equal(a, b) for a, b in zip(joined.state_dict().values(), one_by_one.state_dict().values()))
    return {**{k: v * 1e3 for k, v in times.items()}, "unit": "ms", "same_to_the_bit": same}


def _faults_child(steps: int) -> dict:
    """In a process of its own: the sandwich step's page faults, system and wall time (medians over ``steps``)."""
    import torch

    sys.path.insert(0, str(HERE))
    import bench_train_step

    import fadnet_nas.training.trainer as trainer_module

    torch.set_num_threads(2)
    marks = []
    run = trainer_module.Trainer.run

    def counted(self, *args, **kwargs):
        step = self._train_step

        def each(batch, weights):
            usage = resource.getrusage(resource.RUSAGE_SELF)
            marks.append((time.perf_counter(), usage.ru_minflt, usage.ru_stime))
            if len(marks) > steps + 8:
                raise KeyboardInterrupt
            return step(batch, weights)

        self._train_step = each
        try:
            return run(self, *args, **kwargs)
        except KeyboardInterrupt:
            return None

    trainer_module.Trainer.run = counted
    bench_train_step._child("sandwich", 10**6, 0, 2, "", 1)
    # after 8 steps: the first ones build each new pair's template (once per pair)
    deltas = [[b[i] - a[i] for i in range(3)] for a, b in zip(marks[8:], marks[9:])]
    return {"wall_s": statistics.median(d[0] for d in deltas), "faults": statistics.median(d[1] for d in deltas),
            "system_s": statistics.median(d[2] for d in deltas)}


def _faults(repeats: int) -> dict:
    out: dict = {"glibc defaults": [], "keep_freed_memory": []}
    for name in list(out) * 2:  # two processes each, alternating
        env = dict(os.environ)
        env.pop("MALLOC_MMAP_THRESHOLD_", None)
        env.pop("MALLOC_TRIM_THRESHOLD_", None)
        env.pop("GLIBC_TUNABLES", None)
        if name == "glibc defaults":
            env["GLIBC_TUNABLES"] = "glibc.malloc.check=0"  # any tunable: keep_freed_memory leaves malloc alone
        done = subprocess.run([sys.executable, __file__, "--faults-child", str(max(6, repeats // 2))], env=env,
                              capture_output=True, text=True, cwd=HERE.parent)
        if done.returncode:
            raise SystemExit(f"the sandwich process failed:\n{done.stderr[-2000:]}")
        out[name].append(json.loads(done.stdout.strip().splitlines()[-1]))
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--parts", default=",".join(PARTS), help=f"comma-separated, of {', '.join(PARTS)}")
    p.add_argument("--repeats", type=int, default=30)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--results", default="benchmarks/results/step_parts.json")
    p.add_argument("--faults-child", type=int, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.faults_child:  # bench_train_step's child prepares the process as a command does
        print(json.dumps(_faults_child(args.faults_child)))
        return
    import torch

    from fadnet_nas.cli.runner import prepare_process

    sys.path.insert(0, str(HERE))
    from _report import cpu_description, write_json

    torch.set_num_threads(args.threads)
    results: dict = {"cpu": cpu_description(), "threads": args.threads, "repeats": args.repeats}
    prepare_process()
    parts = {"optimizer": lambda: _optimizer(args.repeats), "average": lambda: _average(args.repeats),
             "faults": lambda: _faults(args.repeats)}
    for part in args.parts.split(","):
        if part not in parts:
            raise SystemExit(f"--parts: {part!r} is not one of {', '.join(PARTS)}")
        results[part] = parts[part]()
        print(part, json.dumps(results[part]), flush=True)
    write_json(Path(args.results), results)


if __name__ == "__main__":
    main()
