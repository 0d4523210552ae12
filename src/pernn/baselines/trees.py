"""Tree baselines (RandomForest, XGBoost) behind the same fit/predict contract as the networks.

Trained on the same rows and targets as the networks: NEE one step later from the drivers at
``t``, with NEE_t as an extra input (the paper's one-step setting) or without it (a drivers-only
regression: a real gap-filler that never needs an observed NEE).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import joblib
import numpy as np
from numpy.typing import NDArray

from pernn.io import atomic_path

DEFAULTS: dict[str, dict[str, Any]] = {
    "random_forest": {
        "n_estimators": 300,
        "min_samples_leaf": 5,
        "max_features": 0.5,
        "n_jobs": 2,
    },
    "xgboost": {
        "n_estimators": 600,
        "max_depth": 6,
        "learning_rate": 0.03,
        "subsample": 0.8,
        "colsample_bytree": 0.8,
        "min_child_weight": 5,
        "tree_method": "hist",
        "n_jobs": 2,
        "early_stopping_rounds": 50,
    },
}


class TreeRegressor:
    """A fitted RandomForest or XGBoost regressor on ``[drivers, (NEE_t)]``."""

    def __init__(self, kind: str, use_nee_t: bool, params: dict[str, Any], seed: int) -> None:
        if kind not in DEFAULTS:
            raise ValueError(f"unknown tree kind {kind!r}; expected one of {sorted(DEFAULTS)}")
        self.kind = kind
        self.use_nee_t = use_nee_t
        self.params = {**DEFAULTS[kind], **params}
        self.seed = seed
        self.model: Any = None
        self.best_iteration: int | None = None

    def _design(self, x: NDArray[np.float32], nee_t: NDArray[np.float32]) -> NDArray[np.float32]:
        if self.use_nee_t:
            return np.column_stack([x, nee_t.reshape(-1)]).astype(np.float32)
        return np.asarray(x, dtype=np.float32)

    def fit(
        self,
        x: NDArray[np.float32],
        nee_t: NDArray[np.float32],
        y: NDArray[np.float32],
        x_val: NDArray[np.float32],
        nee_t_val: NDArray[np.float32],
        y_val: NDArray[np.float32],
    ) -> dict[str, float]:
        """Fit on train; XGBoost stops early on the validation split (never on test)."""
        X, X_val = self._design(x, nee_t), self._design(x_val, nee_t_val)
        y, y_val = y.reshape(-1), y_val.reshape(-1)
        if self.kind == "random_forest":
            from sklearn.ensemble import RandomForestRegressor

            self.model = RandomForestRegressor(random_state=self.seed, **self.params)
            self.model.fit(X, y)
        else:
            import xgboost as xgb

            self.model = xgb.XGBRegressor(random_state=self.seed, **self.params)
            self.model.fit(X, y, eval_set=[(X_val, y_val)], verbose=False)
            self.best_iteration = int(getattr(self.model, "best_iteration", -1))
        pred_val = self.predict(x_val, nee_t_val)
        return {"val/nee_next_mae": float(np.mean(np.abs(pred_val - y_val)))}

    def predict(self, x: NDArray[np.float32], nee_t: NDArray[np.float32]) -> NDArray[np.float64]:
        if self.model is None:
            raise RuntimeError("predict before fit")
        X = self._design(x, nee_t)
        if self.kind == "random_forest" and self.model.n_jobs not in (None, 1):
            # sklearn's threads add the trees' predictions into one array in whatever order
            # they finish: the mean then differs in the last bits from run to run (a tuned
            # best_value changed in its 16th digit). One thread sums in tree order.
            n_jobs = self.model.n_jobs
            self.model.set_params(n_jobs=1)
            try:
                return np.asarray(self.model.predict(X), dtype=np.float64)
            finally:
                self.model.set_params(n_jobs=n_jobs)
        return np.asarray(self.model.predict(X), dtype=np.float64)

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        with atomic_path(path, suffix=".joblib") as tmp:
            joblib.dump(
                {
                    "kind": self.kind,
                    "use_nee_t": self.use_nee_t,
                    "params": self.params,
                    "seed": self.seed,
                    "model": self.model,
                },
                tmp,
            )
        return path

    @classmethod
    def load(cls, path: str | Path) -> TreeRegressor:
        """Load a model this project saved (joblib is pickle: only load your own files)."""
        payload = joblib.load(Path(path))
        obj = cls(payload["kind"], payload["use_nee_t"], {}, payload["seed"])
        obj.params = payload["params"]
        obj.model = payload["model"]
        if obj.kind == "random_forest":
            obj.model.set_params(n_jobs=1)  # small batches during gap roll-outs
        return obj
