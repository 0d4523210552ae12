"""The pinned numerical set-up: the CPU code paths and thread counts the committed results were
made with, whatever the host's environment says, on any x86-64 machine with AVX2.

Applied once, when ``pernn`` is imported (``pernn/__init__.py``), so every stage, test,
benchmark and worker process shares it (spawned workers inherit the environment and import
``pernn`` again). It sets, before numpy and torch load their libraries:

- ``ATEN_CPU_CAPABILITY=avx2``: torch's own kernels (elementwise maths, reductions) use their
  AVX2 versions, also on AVX-512 processors, which would otherwise pick AVX-512 ones;
- ``NPY_DISABLE_CPU_FEATURES`` = numpy's dispatch targets above AVX2 (:data:`NUMPY_ABOVE_AVX2`):
  numpy's own SIMD loops use their AVX2 (X86_V3) versions, also on AVX-512 processors. Its
  AVX-512 ``exp``, ``log`` and ``power`` give other last bits than the AVX2 ones, and the
  daytime partitioning's loose fits turn those into other parameters: on an AVX-512 AMD EPYC
  the unpinned US-Tw3 daytime sums moved by up to 0.2 gC m-2 (2014 GPP 2416.31 -> 2416.49)
  against the committed ones from AVX2 machines; pinned, its report came out identical;
- ``OPENBLAS_CORETYPE=Haswell`` (numpy's and scipy's OpenBLAS kernels), only where the host
  leaves it unset and the processor has AVX2 and FMA (:data:`DEFAULT_IF_UNSET`): the kernels of
  the machines the committed results come from (OpenBLAS picks them itself on AMD Zen; on an
  Intel AVX-512 Xeon it would pick SkylakeX ones). A value the host sets is kept: on some
  processors the environment sets it because older OpenBLAS builds compute wrong results
  there. What another kernel changes, the flux stages absorb (tables written at a stated
  precision, ``pernn.io.stable``) except the daytime partitioning, whose loose BFGS fits turn
  last-bit differences into other parameters (measured with ``OPENBLAS_CORETYPE=Sandybridge``:
  annual sums up to 0.8 %, docs/partitioning.md);
- ``MKL_CBWR`` removed: MKL (torch's BLAS) uses its default dispatch, the one the committed
  models were trained with (see below);
- ``OMP_NUM_THREADS``, ``OPENBLAS_NUM_THREADS`` and ``MKL_NUM_THREADS`` = 2: thread counts
  fixed instead of taken from the machine (the default is its core count; this project's
  machines have 2). torch's training threads are set per stage (``train.threads``), and the
  live-evaluation workers run with 1 (``pernn.steering.live``).

On this project's first machines (AMD EPYC, AVX2, no AVX-512) these values give bit-identical
results to the unpinned defaults (an NEE model's five seeds retrained: every validation metric
equal), so pinning changed no committed result; on a later AVX-512 EPYC the pinned set-up
reproduced the committed daytime partitioning report exactly and the NEE networks' validation
metrics to the last digit.

Not pinned, and why:
- **MKL's kernels.** ``MKL_CBWR`` (MKL's conditional numerical reproducibility) would make MKL
  take the same branch on Intel and AMD processors, but *any* value of it, ``AUTO`` included,
  changes float32 results here in the 5th digit (tests/unit/steering/test_models.py's numpy
  twin sees it), i.e. it is not the branch the committed models came from. Pinning it means
  retraining every network; until then a processor whose MKL dispatch differs (an AVX-512
  Xeon) gives other last digits in the trained networks, and from there in the steering
  evaluation (its live episodes amplify them), while NEE training (1 thread) has matched
  across the machines tried.
- ``OPENBLAS_CORETYPE`` when the host sets it (see above); the steering live policy does not
  call BLAS at all (``pernn.steering.policy.matmul``): with ``OPENBLAS_CORETYPE=Sandybridge``
  its float32 outputs through BLAS differed in the 7th digit, and a fresh clone's live
  evaluation then drove other laps (FCNN-medium's empty-road distance 321 -> 276 m) from
  networks trained to the same validation metrics.
- A processor without AVX2 runs torch's SSE paths and gives different last digits.

``PERNN_NUMERICS=host`` keeps the host's values (for a benchmark of the unpinned defaults).
``pernn numerics`` prints what is in effect.
"""

from __future__ import annotations

import os
import sys
import warnings
from typing import Any

# numpy's own SIMD loops (exp, log, sums, ...) dispatched above AVX2 (the X86_V3 group): the
# names of the pinned numpy (2.4); a test checks that no such target stays active
NUMPY_ABOVE_AVX2 = "X86_V4 AVX512_ICL AVX512_SPR"

PINNED: dict[str, str] = {
    "ATEN_CPU_CAPABILITY": "avx2",
    "NPY_DISABLE_CPU_FEATURES": NUMPY_ABOVE_AVX2,
    "OMP_NUM_THREADS": "2",
    "OPENBLAS_NUM_THREADS": "2",
    "MKL_NUM_THREADS": "2",
}
UNSET = ("MKL_CBWR",)
SWITCH = "PERNN_NUMERICS"
# set only where the host leaves it unset, and only on a processor with AVX2 and FMA (forced
# Haswell kernels would stop a processor without them with an illegal instruction)
DEFAULT_IF_UNSET: dict[str, str] = {"OPENBLAS_CORETYPE": "Haswell"}


def _has_avx2_fma(cpuinfo: str = "/proc/cpuinfo") -> bool:
    try:
        with open(cpuinfo) as f:
            for line in f:
                if line.startswith("flags"):
                    flags = set(line.split(":", 1)[1].split())
                    return {"avx2", "fma"} <= flags
    except OSError:
        pass
    return False


def pinned() -> bool:
    return os.environ.get(SWITCH, "pinned") != "host"


def pin_environment() -> list[str]:
    """Set :data:`PINNED` in ``os.environ`` (overriding the host's values unless
    ``PERNN_NUMERICS=host``). numpy's BLAS threads are also limited at run time when numpy was
    loaded first; torch's kernel choice cannot be changed once torch is loaded: the names that
    came too late are returned, and a warning says so."""
    if not pinned():
        return []
    late = []
    for name, value in PINNED.items():
        if os.environ.get(name) == value:
            continue
        os.environ[name] = value
        if "torch" in sys.modules and name == "ATEN_CPU_CAPABILITY":
            late.append(name)
        if "numpy" in sys.modules and name == "NPY_DISABLE_CPU_FEATURES":
            late.append(name)
    for name in UNSET:
        if os.environ.pop(name, None) is not None and "torch" in sys.modules:
            late.append(name)
    for name, value in DEFAULT_IF_UNSET.items():
        if name not in os.environ and _has_avx2_fma():
            os.environ[name] = value
            if "numpy" in sys.modules:
                late.append(name)
    if "numpy" in sys.modules:
        from threadpoolctl import threadpool_limits

        threadpool_limits(int(PINNED["OPENBLAS_NUM_THREADS"]), user_api="blas")
    if late:
        warnings.warn(
            f"pernn: torch or numpy was imported before pernn, so {', '.join(late)} could not "
            "pin its CPU code path; import pernn first (see pernn.numerics)",
            RuntimeWarning,
            stacklevel=3,
        )
    return late


def numpy_simd() -> list[str]:
    """numpy's dispatched SIMD targets in effect on this CPU (pinned: none above X86_V3)."""
    from numpy._core._multiarray_umath import (
        __cpu_dispatch__,
        __cpu_features__,
    )

    return [f for f in __cpu_dispatch__ if __cpu_features__.get(f)]


def describe() -> dict[str, Any]:
    """What is in effect: the environment, torch's kernels and thread counts, the BLAS
    libraries loaded (threadpoolctl)."""
    import numpy  # (also so that its BLAS shows up)
    import torch
    from threadpoolctl import threadpool_info

    return {
        "pinned": pinned(),
        "env": {k: os.environ.get(k) for k in (*PINNED, *UNSET, "OPENBLAS_CORETYPE")},
        "numpy": {"version": numpy.__version__, "simd": numpy_simd()},
        "torch": {
            "version": torch.__version__,
            "cpu_capability": torch.backends.cpu.get_cpu_capability(),
            "threads": torch.get_num_threads(),
            "deterministic": torch.are_deterministic_algorithms_enabled(),
        },
        "blas": [
            {k: lib.get(k) for k in ("internal_api", "version", "architecture", "num_threads")}
            for lib in threadpool_info()
        ],
    }
