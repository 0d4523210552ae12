"""The pinned numerical set-up (pernn.numerics): a host environment that would change torch's or
numpy's CPU code path or the thread counts is neutralised by importing pernn, in worker
processes too, and the numbers then come out the same."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest

from pernn import numerics
from pernn.numerics import PINNED, SWITCH, UNSET

# a host that asks for torch's generic kernels, numpy's baseline (SSE) loops, MKL's SSE2 path
# and 7 threads
HOSTILE = {
    "ATEN_CPU_CAPABILITY": "default",
    "NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4 AVX512_ICL AVX512_SPR",
    "MKL_CBWR": "COMPATIBLE",
    "OMP_NUM_THREADS": "7",
}

PROBE = textwrap.dedent(
    """
    import hashlib, json, os, sys
    {first}
    import numpy as np
    import torch
    from pernn.numerics import numpy_simd

    torch.manual_seed(0)
    torch.set_num_threads(1)
    x = torch.randn(256, 65)
    net = torch.nn.Sequential(torch.nn.Linear(65, 64), torch.nn.Tanh(), torch.nn.Linear(64, 2))
    y = net(x)
    y.pow(2).sum().backward()
    h = hashlib.sha256()
    for t in (y, torch.exp(x), net[0].weight.grad):
        h.update(t.detach().numpy().tobytes())
    v = np.random.default_rng(0).normal(size=10000) * 5  # numpy's own SIMD loops
    numpy_hash = hashlib.sha256(np.tanh(v).tobytes() + np.exp(v).tobytes()).hexdigest()
    print(json.dumps({{
        "hash": h.hexdigest(),
        "numpy_hash": numpy_hash,
        "numpy_simd": numpy_simd(),
        "capability": torch.backends.cpu.get_cpu_capability(),
        "env": {{k: os.environ.get(k) for k in {names!r}}},
        "unset": {{k: os.environ.get(k) for k in {unset!r}}},
    }}))
    """
)


def probe(env: dict[str, str], first: str = "import pernn") -> dict:
    code = PROBE.format(first=first, names=list(PINNED), unset=list(UNSET))
    drop = {*PINNED, *UNSET, SWITCH}
    full = {k: v for k, v in os.environ.items() if k not in drop} | env
    out = subprocess.run(
        [sys.executable, "-c", code],
        env=full,
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def avx2() -> bool:
    with open("/proc/cpuinfo") as f:
        return " avx2 " in f.read()


@pytest.mark.skipif(not avx2(), reason="the pinned path is AVX2; this CPU has none")
def test_a_hostile_host_environment_is_neutralised_and_the_numbers_agree():
    clean = probe({})
    hostile = probe(HOSTILE)
    assert hostile["env"] == PINNED and clean["env"] == PINNED
    assert hostile["unset"] == {"MKL_CBWR": None}
    assert hostile["capability"] == clean["capability"] == "AVX2"
    assert hostile["hash"] == clean["hash"]
    # numpy: AVX2 loops and nothing above, also on an AVX-512 processor
    assert hostile["numpy_simd"] == clean["numpy_simd"] == ["X86_V3"]
    assert hostile["numpy_hash"] == clean["numpy_hash"]
    # the pin is what makes them agree: the host's own choice gives other last bits
    unpinned = probe({**HOSTILE, SWITCH: "host"})
    assert unpinned["capability"] == "DEFAULT" and unpinned["env"]["OMP_NUM_THREADS"] == "7"
    assert unpinned["hash"] != clean["hash"]
    assert unpinned["numpy_simd"] == [] and unpinned["numpy_hash"] != clean["numpy_hash"]


def test_worker_processes_get_the_pinned_set_up(tmp_path):
    """A spawned worker (as the tuning and live-evaluation pools start theirs) runs with the
    pinned environment and kernels, even when the parent's host asked for others."""
    code = textwrap.dedent(
        """
        import json, multiprocessing as mp
        import pernn

        def job(_):
            import torch
            from pernn.numerics import describe
            d = describe()
            return {
                "env": d["env"],
                "capability": torch.backends.cpu.get_cpu_capability(),
                "numpy_simd": d["numpy"]["simd"],
            }

        if __name__ == "__main__":
            with mp.get_context("spawn").Pool(1) as pool:
                print(json.dumps(pool.map(job, [0])[0]))
        """
    )
    script = tmp_path / "spawn_probe.py"  # spawn re-imports the main module: a real file
    script.write_text(code)
    env = {k: v for k, v in os.environ.items() if k not in {*PINNED, *UNSET}} | HOSTILE
    out = subprocess.run(
        [sys.executable, str(script)],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
    )
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert {k: got["env"][k] for k in PINNED} == PINNED and got["env"]["MKL_CBWR"] is None
    if avx2():
        assert got["capability"] == "AVX2" and got["numpy_simd"] == ["X86_V3"]


@pytest.mark.parametrize(
    ("first", "name"), [("torch", "ATEN_CPU_CAPABILITY"), ("numpy", "NPY_DISABLE_CPU_FEATURES")]
)
def test_torch_or_numpy_imported_first_is_reported(first, name):
    code = f"import warnings; warnings.simplefilter('error'); import {first}; import pernn"
    env = {k: v for k, v in os.environ.items() if k not in PINNED}
    r = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120
    )
    assert r.returncode != 0
    assert "imported before pernn" in r.stderr and name in r.stderr


def _blas(env: dict[str, str]) -> dict:
    code = "import json, pernn; from pernn.numerics import describe; print(json.dumps(describe()))"
    drop = {*PINNED, *UNSET, SWITCH, "OPENBLAS_CORETYPE"}
    full = {k: v for k, v in os.environ.items() if k not in drop} | env
    out = subprocess.run(
        [sys.executable, "-c", code], env=full, capture_output=True, text=True, check=True
    )
    d = json.loads(out.stdout.strip().splitlines()[-1])
    arch = {lib["architecture"] for lib in d["blas"] if lib["internal_api"] == "openblas"}
    return {"env": d["env"]["OPENBLAS_CORETYPE"], "arch": arch}


def test_the_haswell_default_needs_avx2_and_fma(tmp_path):
    def cpu(flags: str) -> str:
        f = tmp_path / f"cpuinfo_{len(flags)}"
        f.write_text(f"processor\t: 0\nflags\t\t: {flags}\n\n")
        return str(f)

    assert numerics._has_avx2_fma(cpu("fpu sse2 avx fma avx2 bmi2"))
    assert not numerics._has_avx2_fma(cpu("fpu sse2 avx"))
    assert not numerics._has_avx2_fma(cpu("fpu sse2 avx avx2"))  # AVX2 without FMA
    assert not numerics._has_avx2_fma(str(tmp_path / "missing"))


def test_openblas_kernels_are_haswell_unless_the_host_chooses():
    """Unset: numpy's and scipy's OpenBLAS both run their Haswell kernels (what another
    processor would pick itself, e.g. SkylakeX, is overruled; a processor without AVX2 and FMA
    keeps its own pick); a host's own value is kept."""
    if numerics._has_avx2_fma():
        assert _blas({}) == {"env": "Haswell", "arch": {"Haswell"}}
    else:
        assert _blas({})["env"] is None
    assert _blas({"OPENBLAS_CORETYPE": "Sandybridge"}) == {
        "env": "Sandybridge",
        "arch": {"Sandybridge"},
    }
    assert _blas({SWITCH: "host"})["env"] is None
