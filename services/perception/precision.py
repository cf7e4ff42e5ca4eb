"""Arithmetic precision of the networks on the CPU: bfloat16 where the CPU has it natively.

oneDNN runs convolutions in bfloat16 on CPUs with AMX or AVX-512 BF16 instructions (Intel
Sapphire Rapids and later, AMD Zen 4 and later) at a fraction of the float32 cost. Measured on
the project's 2-core machine (Sapphire Rapids), 2 threads, the demo's base model at 320x240:
inference 20 -> 8 ms, a training step (12 crops of 128x128) 0.37 -> 0.15 s; the same class on
99.93 % of validation pixels, validation IoU within 0.002 for every class (README.md). The
weights stay float32 (torch.autocast), so saved models do not depend on the machine.

Without those instructions bfloat16 is emulated and slower than float32, so ``auto`` (the
default everywhere) uses it only where the CPU reports them.
"""

from __future__ import annotations

import contextlib
import functools
from pathlib import Path

PRECISIONS = ("auto", "float32", "bfloat16")
_NATIVE_FLAGS = ("amx_bf16", "avx512_bf16")


def check_precision(name: str) -> str:
    if name not in PRECISIONS:
        raise ValueError(f"precision {name!r} unknown; known: {', '.join(PRECISIONS)}")
    return name


@functools.cache
def native_bf16() -> bool:
    """Whether this CPU computes bfloat16 natively (and torch's oneDNN can use it)."""
    import torch
    try:
        flags = Path("/proc/cpuinfo").read_text().split()
    except OSError:  # not Linux: no way to tell cheaply, stay with float32
        return False
    return any(f in flags for f in _NATIVE_FLAGS) and bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())


def uses_bf16(precision: str) -> bool:
    check_precision(precision)
    return precision == "bfloat16" or (precision == "auto" and native_bf16())


def compute(precision: str):
    """A context in which the networks' forward passes run at ``precision``."""
    import torch
    if not uses_bf16(precision):
        return contextlib.nullcontext()
    return torch.autocast("cpu", dtype=torch.bfloat16)
