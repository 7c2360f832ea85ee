"""What the benchmarks share: writing their results where ``--json`` says."""

from __future__ import annotations

import json
import platform
from pathlib import Path
from typing import Any


def write_json(path: Path | None, results: Any) -> None:
    """Write ``results`` as indented JSON to ``path`` (its folder made first); nothing when ``path`` is None."""
    if path is None:
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(results, indent=2, default=list) + "\n")
    print(f"wrote {path}")


def cpu_description() -> str:
    """The CPU's model name and the vector/matrix extensions that decide conv speed (Linux: /proc/cpuinfo).

    Speed-ups are only comparable on the same CPU: with AMX, bf16 convolutions run on matrix units;
    without it, bf16 is emulated and slower than fp32.
    """
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return platform.processor() or platform.machine()
    fields = {key.strip(): value.strip() for key, value in (line.split(":", 1) for line in text.splitlines() if ":" in line)}
    flags = set(fields.get("flags", "").split())
    found = [f for f in ("avx2", "avx512f", "avx512_vnni", "avx512_bf16", "amx_bf16") if f in flags]
    return f"{fields.get('model name', platform.machine())} ({' '.join(found) or 'no AVX2, AVX-512 or AMX'})"
