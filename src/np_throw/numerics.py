"""Which numerics the networks run in on this machine: ``train.matmul_dtype: auto`` times the inner
layers' matrix products of the networks' shapes in float32 and in bfloat16 and picks the faster
(networks too small for the dtype to matter stay in float32).

bfloat16 is fast only where the CPU has bfloat16 matrix units (AVX512-BF16, AMX) or on a GPU;
on an AVX2-only CPU it is emulated and can be 20 times slower than float32. The probe takes about
a second; its figures, the CPU model and its relevant features go into the run's
``numerics.json`` and are printed.
"""

from __future__ import annotations

import functools
import platform
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch

from np_throw.modules import MATMUL_DTYPES

CPU_FEATURES = ("avx2", "avx512f", "avx512_bf16", "amx_bf16", "amx_tile")  # what decides bfloat16's speed
SLOW_RATIO = 1.5  # an explicit bfloat16 this many times slower than float32 is warned about
FAST_RATIO = 0.8  # auto picks bfloat16 only when the probe times it below this fraction of float32 (a
# margin over timing noise, so that small networks, where the two are alike, stay in float32)
PROBE_ROWS = 4096  # rows of the probe's batch (at most): the update's minibatches are of this order
MIN_WORK_S = 1e-3  # networks whose float32 probe pass is faster than this stay in float32: the dtype
# cannot matter to their speed, and sub-millisecond timings are mostly noise
PROBE_BUDGET_S = 0.1  # each dtype's passes are repeated for about this long (at least ``repeats``)


@dataclass
class Numerics:
    """The probe's outcome: the dtype chosen, why, and the machine it was measured on."""

    requested: str  # auto | float32 | bfloat16
    chosen: str  # float32 | bfloat16
    seconds: dict[str, float] = field(default_factory=dict)  # fastest probe pass per dtype
    device: str = "cpu"
    cpu: str = ""
    features: dict[str, bool] = field(default_factory=dict)

    @property
    def ratio(self) -> float:
        """bfloat16's time over float32's (above 1: bfloat16 is slower); nan when not measured."""
        s = self.seconds
        return s["bfloat16"] / s["float32"] if {"float32", "bfloat16"} <= set(s) else float("nan")

    def line(self) -> str:
        """One line for a human."""
        feats = ", ".join(f for f, on in self.features.items() if on) or "none of " + "/".join(CPU_FEATURES)
        timing = (f"; probe: float32 {1e3 * self.seconds['float32']:.1f} ms, bfloat16 "
                  f"{1e3 * self.seconds['bfloat16']:.1f} ms ({self.ratio:.1f}x)" if self.seconds else "")
        return (f"numerics: train.matmul_dtype {self.requested} -> {self.chosen} on {self.device} "
                f"({self.cpu or 'unknown CPU'}; {feats}){timing}")

    def warning(self) -> str | None:
        """A warning when bfloat16 was asked for explicitly and measured much slower."""
        if self.requested == "bfloat16" and self.ratio > SLOW_RATIO:
            return (f"warning: train.matmul_dtype bfloat16 is {self.ratio:.1f}x slower than float32 on this machine "
                    f"(no bfloat16 matrix units); train.matmul_dtype=auto or float32 would be faster")
        return None

    def write(self, path: str | Path) -> Path:
        """Save as JSON (the run's ``numerics.json``)."""
        import json

        p = Path(path)
        p.write_text(json.dumps({**asdict(self), "ratio_bf16_over_fp32": self.ratio}, indent=2))
        return p


def cpu_info() -> tuple[str, dict[str, bool]]:
    """The CPU's model name and which of ``CPU_FEATURES`` it has (from /proc/cpuinfo on Linux)."""
    model, flags = platform.processor() or platform.machine(), set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name" and value.strip():
                model = value.strip()
            elif key.strip() == "flags":
                flags = set(value.split())
    except OSError:
        pass
    return model, {f: f in flags for f in CPU_FEATURES}


def probe(hidden: Sequence[int], batch: int, device: torch.device | str = "cpu", repeats: int = 3,
          budget_s: float = PROBE_BUDGET_S) -> dict[str, float]:
    """Fastest seconds of a forward and backward pass through linear layers of widths ``hidden``
    on ``batch`` rows, the inner layers under autocast in each dtype of ``MATMUL_DTYPES``; each
    dtype runs at least ``repeats`` passes and goes on for about ``budget_s`` seconds."""
    device = torch.device(device)
    gen = torch.Generator().manual_seed(0)
    widths = list(hidden)
    layers = [torch.nn.Linear(a, b).to(device) for a, b in zip(widths[:-1], widths[1:], strict=True)]
    x0 = torch.randn(batch, widths[0], generator=gen).to(device)
    out = {}
    for name, low in MATMUL_DTYPES.items():
        def once(low: torch.dtype | None = low) -> None:
            x = x0.requires_grad_(False)
            with torch.autocast(device_type=device.type, dtype=low or torch.float32, enabled=low is not None):
                for layer in layers:
                    x = torch.nn.functional.gelu(layer(x))
            x.float().sum().backward()
            if device.type == "cuda":
                torch.cuda.synchronize()

        once()  # warm-up
        times: list[float] = []
        while len(times) < repeats or sum(times) < budget_s:
            t0 = time.perf_counter()
            once()
            times.append(time.perf_counter() - t0)
        out[name] = min(times)  # the least disturbed pass: noise only ever adds time
    return out


@functools.lru_cache(maxsize=16)
def _cached_probe(hidden: tuple[int, ...], batch: int, device: str) -> tuple[tuple[str, float], ...]:
    return tuple(probe(hidden, batch, device).items())


def inference_dtype(trained: str, hidden: Sequence[int], batch: int, device: str = "cpu") -> str:
    """The dtype to run a policy trained in ``trained`` for inference on ``batch`` rows: its own,
    unless that is bfloat16 and more than ``SLOW_RATIO`` times slower than float32 here (probed
    once per process), as on a CPU without bfloat16 units: then float32."""
    if trained != "bfloat16" or len(hidden) < 2:
        return "float32"
    seconds = dict(_cached_probe(tuple(int(h) for h in hidden), int(batch), str(device)))
    return "float32" if seconds["bfloat16"] > SLOW_RATIO * seconds["float32"] else "bfloat16"


def resolve(requested: str, hidden: Sequence[int], batch: int, device: torch.device | str = "cpu") -> Numerics:
    """The dtype to run: ``requested`` unless it is ``auto`` (then the faster of the probe); the
    probe also runs for an explicit bfloat16, so that a slow one can be warned about."""
    model, feats = cpu_info()
    device = torch.device(device)
    if requested == "float32" or len(hidden) < 2:  # fewer than two hidden layers: no inner layer to cast
        return Numerics(requested, "float32", device=str(device), cpu=model, features=feats)
    seconds = probe(hidden, batch, device)
    fast = seconds["float32"] >= MIN_WORK_S and seconds["bfloat16"] < FAST_RATIO * seconds["float32"]
    chosen = requested if requested != "auto" else ("bfloat16" if fast else "float32")
    return Numerics(requested, chosen, seconds, str(device), model, feats)
