"""The paper's Table 3 (night-time NEE, test set), for side-by-side comparison in reports.

Values as published: MMD, Wasserstein, KL, MAE and R2 of NEE_{t+1}; MAE of E0 (K), rb, dT and
dNEE. The authors' derivatives were per *minute* (divided by ``TimeDiff.dt.components.minutes``,
see ``notes/authors-code.md`` §2.1), ours are per hour: :data:`PER_MINUTE` marks the columns
whose paper values are multiplied by :data:`MINUTES_PER_HOUR` before comparison. Their MMD and
KL use the definitions reproduced by ``metrics.mmd(variant="authors")`` and
``metrics.kl_divergence(variant="authors")``.

What the rows are (``notes/authors-code.md`` §2.3, §2.4 and §3.20, from the run configs in the
authors' repository saadzia10/Physics-Encoded-ResNet): single runs; only PERNN was run over
seeds, and the paper's PERNN row is the best single run (``PERNN_best``: MAE 0.866), better
than each seeded one. :data:`ROWS` says so in the reports.
"""

from __future__ import annotations

TABLE = "Table 3"
SITE = "a UK fen, 2012–2019"  # the paper's data, not available here (notes/flux-data.md)
ROWS = (
    "single training runs, not means over seeds (the authors ran only PERNN over seeds; the "
    "paper's PERNN row is their best single run, `PERNN_best` in their repository, better than "
    "each of their seeded PERNN runs)"
)
MINUTES_PER_HOUR = 60.0

COLUMNS = (
    "mmd",
    "wasserstein",
    "kl",
    "mae",
    "r2",
    "e0_mae",
    "rb_mae",
    "dta_dt_mae",
    "dnee_dt_mae",
)
PER_MINUTE = ("dta_dt_mae", "dnee_dt_mae")

_ROWS = {
    "pernn": (0.051, 0.145, 0.215, 0.866, 0.73, 28.8, 0.939, 0.046, 0.141),
    "pernn_noskip": (0.138, 0.396, 0.260, 1.087, 0.67, 29.9, 1.29, 0.036, 0.11),
    "penn": (0.086, 0.190, 0.212, 0.986, 0.69, 30.7, 1.66, 0.08, 0.063),
    "penn_noskip": (0.122, 0.276, 1.149, 1.17, 0.48, 31.06, 1.51, 0.014, 0.053),
    "pinn": (0.247, 1.043, 0.540, 1.41, 0.55, 27.33, 1.826, 0.029, 0.031),
    "fcnn": (0.211, 0.872, 0.726, 1.29, 0.62, None, None, None, None),
    "rf": (0.055, 0.237, 0.242, 0.901, 0.721, None, None, None, None),
    "xgb": (0.052, 0.202, 0.214, 0.988, 0.658, None, None, None, None),
}


def table3() -> dict[str, dict[str, float]]:
    """``{column: {model: value}}`` with derivative columns converted to per hour."""
    out: dict[str, dict[str, float]] = {c: {} for c in COLUMNS}
    for model, values in _ROWS.items():
        for col, v in zip(COLUMNS, values, strict=True):
            if v is not None:
                out[col][model] = v * MINUTES_PER_HOUR if col in PER_MINUTE else v
    return out
