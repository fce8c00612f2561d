"""What this machine computes with: the CPU's vector extensions, the GPU, and the precision the
dynamics ensemble should use on them.

bf16 is only a speed-up where the hardware runs it natively (AMX); on an AVX2-only CPU it is
far slower than fp32 (the measurements: docs/speed.md). So ``"auto"`` means bf16 exactly where
AMX is present, fp32 everywhere else (CUDA included, until a GPU benchmark says otherwise).
"""

from __future__ import annotations

import platform
from pathlib import Path

import torch


def cpu_name() -> str:
    """The CPU's model name (``/proc/cpuinfo``), or what :mod:`platform` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def cpu_features() -> dict[str, bool]:
    """The vector extensions torch's CPU kernels can use here."""
    cpu = torch.cpu
    return {
        "AVX2": bool(cpu._is_avx2_supported()),
        "AVX-512": bool(cpu._is_avx512_supported()),
        "AVX512-BF16": bool(cpu._is_avx512_bf16_supported()),
        "AMX": bool(cpu._is_amx_tile_supported()),
    }


def feature_names() -> list[str]:
    """The names of the vector extensions present (``["no AVX2"]`` where none is)."""
    return [k for k, v in cpu_features().items() if v] or ["no AVX2"]


def describe(device: str | torch.device = "cpu") -> str:
    """One line naming the hardware a result was measured on."""
    device = torch.device(device)
    if device.type == "cuda":
        return f"{torch.cuda.get_device_name(device)} (CUDA {torch.version.cuda})"
    return f"{cpu_name()} ({', '.join(feature_names())}; torch {torch.__version__})"


def cpu_kind() -> str:
    """The CPU's model and vector extensions as a folder name, e.g. ``amd-epyc-avx2`` (the
    guard keeps one recording per kind: ``results/guard/<kind>/``)."""
    words = f"{cpu_name()} {' '.join(feature_names())}".lower()
    return "-".join("".join(c if c.isalnum() else " " for c in words).split())


def native_bf16(device: str | torch.device = "cpu") -> bool:
    """True where bf16 matmuls are native and measured faster than fp32: a CPU with AMX."""
    device = torch.device(device)
    return device.type == "cpu" and bool(torch.cpu._is_amx_tile_supported())


def resolve_bf16(value: bool | str, device: str | torch.device = "cpu") -> bool:
    """``True``/``False`` as given; ``"auto"``: :func:`native_bf16`."""
    if value == "auto":
        return native_bf16(device)
    if isinstance(value, bool):
        return value
    raise ValueError(f"bf16 must be true, false or 'auto', got {value!r}")
