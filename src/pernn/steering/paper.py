"""The paper's Table 2 (TORCS steering) and parameter counts, for side-by-side comparison.

Values as published: test MAE of the steering command (the paper labels it rad; the authors'
notebooks computed it on the normalised command in [-1, 1], as we do), distance driven on the
live test tracks (m, the authors' "average max distRaced", which includes off-track driving, see
``notes/authors-code.md`` §1.10) and steering jerk (their signed mean with Δt = 0.1 s on the
normalised command). Parameter counts: the paper's text; the saved models have the counts our
configurations reproduce (FCNN layer lists without the paper's 4-unit layer).
"""

from __future__ import annotations

TABLE = "Table 2"
# What the values are (notes/authors-code.md §1.8-1.10): each architecture is one trained model
# driven by the authors' harness on their own live-test tracks; the distances and jerks
# reproduce from their committed logs; their notebooks scored the test MAE on different row sets.
ROWS = (
    "one trained model per architecture, not a mean over seeds; distance = the authors' mean "
    "over their live-test log files of the largest `distRaced`, off-track driving included; "
    "test MAE as published (the authors' notebooks scored the models on different sets of rows)"
)

TABLE2: dict[str, dict[str, float]] = {
    "fcnn_small": {"mae": 0.0287, "distance_m": 1157.0, "jerk": 0.0014},
    "fcnn_medium": {"mae": 0.024, "distance_m": 2762.0, "jerk": 0.008},
    "fcnn_large": {"mae": 0.01, "distance_m": 3803.0, "jerk": 0.0347},
    "pinn": {"mae": 0.077, "distance_m": 1958.0, "jerk": 0.0001},
    "pernn": {"mae": 0.0214, "distance_m": 3209.0, "jerk": 0.00003},
    "penn": {"mae": 0.0364, "distance_m": 275.0, "jerk": 0.0016},
}

PARAMETERS: dict[str, int] = {
    "fcnn_small": 6977,
    "fcnn_medium": 60801,
    "fcnn_large": 767617,
    "pinn": 6977,
    "pernn": 5611,
    "penn": 2794,
}

TRAIN_TRACKS: dict[str, int] = {
    "fcnn_small": 6,
    "fcnn_medium": 14,
    "fcnn_large": 25,
    "pinn": 6,
    "pernn": 6,
    "penn": 6,
}


def column(metric: str) -> dict[str, float]:
    """``{model: value}`` of one Table 2 column."""
    return {m: v[metric] for m, v in TABLE2.items() if metric in v}
