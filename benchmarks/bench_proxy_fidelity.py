"""Fidelity of the search's accuracy proxy: does a short proxy training rank specs like a longer one?

Trains each spec twice from the same seed on the same synthetic stream: with the proxy
(``--steps`` in all, the four-round synthetic schedule scaled to them) and with a run ``--factor`` times longer,
then reports both validation EPEs and Kendall's tau between them. Results are appended to
``--results`` (JSON) as they finish, so a stopped run resumes where it was.

    python benchmarks/bench_proxy_fidelity.py [--specs 1:1,1:3,...] [--steps 40] [--factor 4] [--crop 64x128]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

import torch
from _fidelity import kendall_tau
from tqdm import tqdm

import fadnet_nas
from fadnet_nas.cost.calibration import parse_ratio_pairs
from fadnet_nas.cost.profiles import device_profile
from fadnet_nas.files import atomic_write_text
from fadnet_nas.search.proxy import ProxyConfig, constant_epe, proxy_epe

#: Twelve ratio pairs spread over what fits the default 66 ms AGX budget (39 to 64 ms predicted).
DEFAULT_SPECS = "1:1,1:3,1:5,2:1,2:2,2:3,2:4,3:1,3:3,4:1,4:2,6:1"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--specs", default=DEFAULT_SPECS, help="E:D ratio pairs over the FADNet++ backbone")
    p.add_argument("--steps", type=int, default=ProxyConfig.steps, help="proxy steps in all (the synthetic schedule scaled to them)")
    p.add_argument("--factor", type=int, default=4, help="the reference run is this many times longer")
    p.add_argument("--crop", default="x".join(map(str, ProxyConfig.crop)), help="training and validation size HxW")
    p.add_argument("--batch-size", type=int, default=ProxyConfig.batch_size)
    p.add_argument("--train-samples", type=int, default=ProxyConfig.train_samples)
    p.add_argument("--val-samples", type=int, default=ProxyConfig.val_samples)
    p.add_argument("--threads", type=int, default=min(2, os.cpu_count() or 1))
    p.add_argument("--results", default="/tmp/bench-proxy-fidelity.json", help="JSON file of finished runs (resumed)")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    h, w = (int(v) for v in args.crop.lower().split("x"))
    base = fadnet_nas.variant("fadnet++")
    agx = device_profile("agx")
    pairs = parse_ratio_pairs(args.specs)
    path = Path(args.results)
    done = json.loads(path.read_text()) if path.is_file() else {}

    def config(steps: int) -> ProxyConfig:
        return ProxyConfig(steps=steps, crop=(h, w), batch_size=args.batch_size, train_samples=args.train_samples,
                           val_samples=args.val_samples)

    jobs = [(e, d, steps) for e, d in pairs for steps in (args.steps, args.steps * args.factor)]
    for e, d, steps in tqdm(jobs, desc="proxy fidelity", unit="run"):
        key = f"scaled:{e}:{d}:{steps}:{h}x{w}:{args.batch_size}:{args.train_samples}:{args.val_samples}"
        if key in done:
            continue
        start = time.perf_counter()
        epe = proxy_epe(base.replace(encoder_ratio=e, decoder_ratio=d), config(steps))
        done[key] = {"epe": epe, "seconds": time.perf_counter() - start}
        atomic_write_text(path, json.dumps(done, indent=1))

    rows = []
    for e, d in pairs:
        tail = f"{h}x{w}:{args.batch_size}:{args.train_samples}:{args.val_samples}"
        short, long = done[f"scaled:{e}:{d}:{args.steps}:{tail}"], done[f"scaled:{e}:{d}:{args.steps * args.factor}:{tail}"]
        ms = agx.predict_ms(base.replace(encoder_ratio=e, decoder_ratio=d), 576, 960)
        rows.append((e, d, ms, short, long))
    print(f"\n| E | D | AGX ms | proxy EPE ({args.steps} steps) | reference EPE ({args.steps * args.factor} steps) "
          f"| proxy s | reference s |")
    print("|---|---|---|---|---|---|---|")
    for e, d, ms, short, long in rows:
        print(f"| {e} | {d} | {ms:.1f} | {short['epe']:.3f} | {long['epe']:.3f} | {short['seconds']:.1f} "
              f"| {long['seconds']:.1f} |")
    tau = kendall_tau([r[3]["epe"] for r in rows], [r[4]["epe"] for r in rows])
    constant = constant_epe(config(args.steps))
    beat = [sum(r[k]["epe"] < constant for r in rows) for k in (3, 4)]
    print(f"\n{len(rows)} specs at {h}x{w}, batch {args.batch_size}, {args.train_samples} training / "
          f"{args.val_samples} validation samples, {torch.get_num_threads()} threads: "
          f"Kendall tau(proxy, {args.factor}x longer) = {tau:.3f}; "
          f"median proxy {statistics.median(r[3]['seconds'] for r in rows):.1f} s per spec")
    print(f"the best constant guess (val median disparity) scores EPE {constant:.3f}; it is beaten by "
          f"{beat[0]}/{len(rows)} proxy runs and {beat[1]}/{len(rows)} reference runs")


if __name__ == "__main__":
    main()
