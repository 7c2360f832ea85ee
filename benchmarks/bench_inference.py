"""Eval-mode inference speed of the published variants on this machine's CPU.

For each variant: median forward time at 576x960 (batch 1, ``torch.inference_mode``), the
achieved GMAC/s (fvcore MACs / time) and that as a fraction of this machine's fp32 matmul
throughput measured in the same run. The baseline is the same model with the same weights
computed as the released code does: NCHW tensors and the stride-1 transposed convolutions
through PyTorch's ConvTranspose2d. Ours and the baseline are timed alternately in one process
and their outputs compared.

    python benchmarks/bench_inference.py [--variants fadnet-t,fadnet-s] [--repeats 5]

The README's "Benchmarks" section keeps the figures of the last run on this class of machine.
"""

from __future__ import annotations

import argparse
import copy
import statistics
import time
import types

import torch
from torch import nn

import fadnet_nas
from fadnet_nas.cost.macs import fvcore_macs
from fadnet_nas.model.blocks import StrideOneTransposedConv

RELEASED_MS = {"fadnet-t": 191.0, "fadnet-s": 221.0, "fadnet-m": 511.0, "fadnet++": 1321.0}


def matmul_gflops(n: int = 2048, repeats: int = 10) -> float:
    a, b = torch.randn(n, n), torch.randn(n, n)
    for _ in range(3):
        a @ b
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        a @ b
        times.append(time.perf_counter() - start)
    return 2 * n**3 / statistics.median(times) / 1e9


def released_computation(model: fadnet_nas.FADNet) -> fadnet_nas.FADNet:
    """A copy of ``model`` that computes as the released code: NCHW, ConvTranspose2d iconvs."""
    baseline = copy.deepcopy(model)
    baseline.inference_memory_format = torch.contiguous_format
    baseline.set_memory_format(torch.contiguous_format)
    for layer in baseline.modules():
        if isinstance(layer, StrideOneTransposedConv):
            layer.forward = types.MethodType(nn.ConvTranspose2d.forward, layer)
    return baseline


def timed(model: nn.Module, left: torch.Tensor, right: torch.Tensor) -> tuple[float, torch.Tensor]:
    start = time.perf_counter()
    out = model(left, right)
    return (time.perf_counter() - start) * 1e3, out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--variants", default="fadnet-t,fadnet-s,fadnet-m,fadnet++")
    p.add_argument("--height", type=int, default=576)
    p.add_argument("--width", type=int, default=960)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--warmup", type=int, default=2)
    args = p.parse_args()

    torch.manual_seed(0)
    peak = matmul_gflops()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads; fp32 matmul 2048^3: {peak:.1f} GFLOP/s")
    header = (f"{'variant':9} {'ours ms':>8} {'baseline ms':>11} {'ours/base':>9} {'released ms':>11} {'ours/rel':>8} "
              f"{'GMAC':>7} {'GMAC/s':>7} {'%peak':>6} {'max|diff|':>9}")
    print(header)
    for name in args.variants.split(","):
        model = fadnet_nas.build_model(fadnet_nas.variant(name)).eval()
        baseline = released_computation(model)
        macs = fvcore_macs(model, args.height, args.width).macs
        left, right = torch.randn(1, 3, args.height, args.width), torch.randn(1, 3, args.height, args.width)
        ours, base = [], []
        with torch.inference_mode():
            for i in range(args.warmup + args.repeats):
                t_ours, out_ours = timed(model, left, right)
                t_base, out_base = timed(baseline, left, right)
                if i >= args.warmup:
                    ours.append(t_ours)
                    base.append(t_base)
        del baseline
        ms, base_ms = statistics.median(ours), statistics.median(base)
        diff = (out_ours - out_base).abs().max().item() / max(out_base.abs().max().item(), 1e-12)
        rel = RELEASED_MS.get(name)
        gmacs_per_s = macs / 1e9 / (ms / 1e3)
        print(f"{name:9} {ms:8.1f} {base_ms:11.1f} {ms / base_ms:9.2f} {rel or float('nan'):11.0f} "
              f"{ms / rel if rel else float('nan'):8.2f} {macs / 1e9:7.2f} {gmacs_per_s:7.1f} "
              f"{100 * 2 * gmacs_per_s / peak:5.1f}% {diff:9.1e}")
    print("max|diff| is relative to the output's largest magnitude; %peak counts a MAC as 2 FLOPs.")


if __name__ == "__main__":
    main()
