"""Seeds trained one by one or in worker processes (``train_nee.workers``): wall time per stage.

Trains one NEE model over the params.yaml seeds exactly as ``train_nee@<model>`` does
(``pernn.nee.stages.run_train``, MLflow off, at the tuned configuration in params/tuned_nee/
when there is one), once per worker count, on the US-Tw3 data when ``dvc repro
split_flux@US-Tw3`` has run, else on the synthetic site (untuned). Prints wall seconds, the
speed-up and whether every saved network is byte-identical to the one-by-one run.

    .venv/bin/python benchmarks/seed_workers.py [--model pernn_met] [--workers 1 2]
"""

from __future__ import annotations

import pernn  # noqa: F401 - first: numpy and torch load with the pinned numerics

# isort: split
import argparse
import copy
import hashlib
import tempfile
import time
from pathlib import Path

from tabulate import tabulate

from pernn.config import load_params
from pernn.nee import config as nc
from pernn.nee import stages, synthetic
from pernn.nee.data import site_dir


def digests(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("model.pt"))
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--model", default="pernn_met")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    args = ap.parse_args()
    params = copy.deepcopy(load_params())
    params["tracking"] = {"uri": "sqlite:///unused.db", "enabled": False}
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        data_cfg = nc.load("nee_data", nc.NeeDataConfig, params)
        if not (site_dir(data_cfg) / "train.parquet").exists():
            synthetic.write_processed(root / "processed", site="SYN", days=400, seed=3)
            params["nee_data"].update(site="SYN", processed_dir=str(root / "processed"))
            params["nee_data"]["features"] = list(synthetic.FEATURES)
            params["nee_data"]["feature_sets"] = {"met": list(synthetic.FEATURES)}
            data = "synthetic site (no US-Tw3 split here)"
            tuned = None
        else:
            data = f"{data_cfg.site} (data/processed)"
            tuned = Path("params/tuned_nee") / f"{args.model}.yaml"
            tuned = tuned if tuned.exists() else None
        seeds = params["train_nee"]["seeds"]
        rows, first = [], None
        for w in args.workers:
            params["train_nee"]["workers"] = w
            out = root / f"w{w}"
            t0 = time.perf_counter()
            stages.run_train(params, args.model, None, out / "models", out / "train.json", tuned)
            wall = time.perf_counter() - t0
            got = digests(out / "models")
            first = first or (w, wall, got)
            rows.append([w, len(seeds), f"{wall:.1f}", f"{first[1] / wall:.2f}x", got == first[2]])
    print(f"{args.model}, seeds {seeds}, {data}; configuration: {tuned or 'params.yaml'}")
    print(
        tabulate(
            rows,
            headers=["workers", "seeds", "wall s", "speed-up", f"same bytes as {first[0]}"],
        )
    )


if __name__ == "__main__":
    main()
