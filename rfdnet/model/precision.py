"""Numeric precision of the occupancy decoder during mesh extraction.

MISE spends most of a prediction in the decoder's matrix products. On CPUs with AMX (Intel Xeon
4th generation and later) bfloat16 products run several times faster than float32 ones; elsewhere
on CPU they are emulated and slower. "auto" therefore takes bfloat16 only on an AMX CPU, and float32
on other CPUs and on CUDA. What bfloat16 changes in the meshes and the metrics is measured in
`docs/results/mesh.md` and `docs/results/shape.md`.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import TYPE_CHECKING

from rfdnet.errors import InputError

if TYPE_CHECKING:  # the CLI reads PRECISIONS without paying for torch
    import torch

PRECISIONS = ("auto", "fp32", "bf16")


@functools.lru_cache(maxsize=1)
def _cpuinfo() -> tuple[str, ...]:
    """The lines of Linux's /proc/cpuinfo; none where it is unreadable."""
    try:
        return tuple(Path("/proc/cpuinfo").read_text().splitlines())
    except OSError:
        return ()


def cpu_flags() -> frozenset[str]:
    """The instruction-set flags this CPU reports (/proc/cpuinfo); empty where unreadable."""
    return frozenset(next((line.split(":", 1)[1].split() for line in _cpuinfo() if line.startswith("flags")), []))


def cpu_has_amx_bf16() -> bool:
    """Whether this CPU reports AMX bfloat16 tiles (False where /proc/cpuinfo is unreadable)."""
    return "amx_bf16" in cpu_flags()


def cpu_description() -> str:
    """The CPU as a timing must name it: its model and the instruction sets that change the
    decoder's speed (AMX, AVX-512, AVX-512 bfloat16), from /proc/cpuinfo; the machine type where
    that is unreadable."""
    import platform

    if not _cpuinfo():
        return platform.machine()
    model = next((line.split(":", 1)[1].strip() for line in _cpuinfo() if line.startswith("model name")),
                 platform.machine())
    flags = cpu_flags()
    extensions = ["AMX" if "amx_bf16" in flags else "no AMX"]
    if "avx512f" in flags:
        extensions.append("AVX-512 with bf16" if "avx512_bf16" in flags else "AVX-512")
    return f"{model} ({', '.join(extensions)})"


def resolve_precision(precision: str, device: torch.device) -> str:
    """"auto" | "fp32" | "bf16" -> "fp32" | "bf16" for a decoder on `device`."""
    if precision not in PRECISIONS:
        raise InputError(f"unknown precision {precision!r}; use one of {', '.join(PRECISIONS)}")
    if precision == "auto":
        return "bf16" if device.type == "cpu" and cpu_has_amx_bf16() else "fp32"
    return precision


def decoder_dtype(precision: str, device: torch.device) -> torch.dtype:
    """The dtype the decoder's blocks compute in for `precision` on `device`."""
    import torch

    return torch.bfloat16 if resolve_precision(precision, device) == "bf16" else torch.float32
