"""DAgger (Ross, Gordon & Bagnell 2011) for the steering policies: on-policy data with the
expert's labels, collected through the live evaluation's harness.

Behaviour cloning alone compounds its errors (a policy that drifts meets states the expert never
visited), and the demonstrations are berniw at racing pace (~190 km/h) while the shared speed
controller drives at ~60 km/h. DAgger fixes both: round ``i`` drives the mixed policy
``pi_i = beta_i * expert + (1 - beta_i) * policy_i`` through the SAME harness as the live
evaluation (:func:`pernn.steering.live.live_episode`: the shared speed controller and gear
logic, the expert hosted on the car), records every visited tick with the expert's command at
that tick as the label, and aggregates the rounds (:func:`aggregate`); ``policy_{i+1}`` is
trained on the aggregate. ``beta_0 = 1`` is the expert alone in the harness: the harness
demonstrations, at the controller's speeds.

**The mixture is deterministic**: ``applied = beta * expert + (1 - beta) * clip(policy)`` at
every tick, not a per-tick coin flip between the two. At 50 Hz a coin flip makes the command
chatter between two controllers (the car low-passes it to roughly the blend anyway, plus
oscillations neither controller would produce), and it needs a random stream to reproduce. The
blend is continuous and reproducible from the simulator's determinism alone. The two coincide at
``beta`` in {0, 1}, the schedule Ross et al. found to work best in practice (``beta_i =
I(i = 0)``); their bound is stated for the stochastic mixture, so an intermediate ``beta`` here
is the common continuous-control variant, not their analysis. The applied command is what the
car gets (``applied_steer``; an episode's last command is never applied, the episode ended at
that tick); the policy's own command is kept too (``policy_steer``; NaN in a
round without a policy), so each round's on-policy error is ``|policy_steer - steer|``.

**Rows** are the canonical steering table (:mod:`pernn.steering.ingest`: the identifiers, race
time, lap, noise level and the 79 SCR columns; ``steer`` is the expert's command) plus
:data:`DAGGER_COLUMNS`. ``scenario`` is ``D1`` on an empty road and ``D2`` in traffic (the
masks of :mod:`pernn.steering.features` follow it); the live scenario's name is kept in
``live_scenario``. :func:`training_table` turns rows into a table like
``data/processed/steering/train.parquet`` with the pipeline's own cleaning and feature code.

**Only training tracks**: :func:`collect` and :func:`training_table` refuse any track outside
the allowed (training) tracks; :func:`training_tracks` reads them from ``split.json``.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from pernn.errors import ConfigError, DataError, SimulatorError
from pernn.steering import clean as cleaning
from pernn.steering import columns as sc
from pernn.steering import features as feat
from pernn.steering.config import CleanConfig, LiveScenarioConfig, SplitConfig
from pernn.steering.control import SteerFn
from pernn.steering.ingest import bridge_frame
from pernn.steering.live import Harness, LiveJob, live_episode, run_in_workers
from pernn.torcs.episode import EpisodeLog
from pernn.torcs.policies import Observation

log = logging.getLogger(__name__)

SECTION = "dagger_steering"

# --- columns added to the canonical steering table -------------------------------------------
ROUND = "round"  # DAgger round (0 = the first)
BETA = "beta"  # the expert's share of the applied command in that round
LIVE_SCENARIO = "live_scenario"  # key of evaluate_steering.scenarios (empty, traffic)
APPLIED = "applied_steer"  # the command the car got: beta * steer + (1 - beta) * policy_steer
POLICY = "policy_steer"  # the policy's own (clipped) command; NaN without a policy
TAKEOVER = "takeover"  # 1 where the expert had taken over (TakeoverConfig), else 0
DAGGER_COLUMNS = (ROUND, BETA, LIVE_SCENARIO, APPLIED, POLICY, TAKEOVER)
ORDER = (ROUND, sc.EPISODE_ID, sc.TICK)  # the rows' one order (collect, aggregate)
_STRINGS = (sc.SOURCE, sc.FORMAT, sc.SCENARIO, sc.TRACK, sc.CATEGORY, sc.EPISODE_ID, LIVE_SCENARIO)
_MAX_EPISODES = 1000  # episode k of round i draws traffic seed + 1000 i + k


@dataclass(frozen=True)
class TakeoverConfig:
    """Params ``dagger_steering.takeover``: the expert takes the wheel where the mixed policy
    has brought the car close to the edge (SafeDAgger, Zhang & Cho 2017, whose safety policy
    decides the same from a learned deviation estimate; here the rule is the car's position).

    From the first tick with ``|trackPos| > enter_trackpos`` (or ``|angle| > enter_angle_rad``)
    the applied command is the expert's, until ``|trackPos| < exit_trackpos`` and ``|angle| <
    exit_angle_rad`` again (hysteresis). Every tick keeps the expert's label and the policy's
    own command, so a round goes on past its policy's first mistake: the policy's states near
    the edge *and* the rest of every track are in the data, where without a takeover each
    episode ends at the first ``|trackPos| > 1`` and the data covers only the first few hundred
    metres of each track."""

    enter_trackpos: float = 0.8
    exit_trackpos: float = 0.4
    enter_angle_rad: float = 0.5
    exit_angle_rad: float = 0.2

    def __post_init__(self) -> None:
        where = f"params.yaml: {SECTION}.takeover"
        if not 0.0 < self.exit_trackpos < self.enter_trackpos < 1.0:
            raise ConfigError(
                f"{where}: need 0 < exit_trackpos < enter_trackpos < 1 (the robot ends an "
                f"episode at |trackPos| > 1), got {self.exit_trackpos}, {self.enter_trackpos}"
            )
        if not 0.0 < self.exit_angle_rad < self.enter_angle_rad:
            raise ConfigError(
                f"{where}: need 0 < exit_angle_rad < enter_angle_rad, got "
                f"{self.exit_angle_rad}, {self.enter_angle_rad}"
            )


@dataclass(frozen=True)
class DaggerConfig:
    """Params section ``dagger_steering``: the rounds and what one round drives.

    Round ``i`` (0-based) mixes with ``beta[i]``; on every training track it drives
    ``episodes[s]`` episodes of each live scenario ``s`` (keys of
    ``evaluate_steering.scenarios``, with their traffic). Episode ``k`` of round ``i`` draws its
    traffic with seed ``seed + 1000 i + k``. An empty road has nothing to draw: its episodes
    would be identical copies (simulator, policy and mixture are deterministic), so an empty
    road takes one episode per round."""

    rounds: int  # DAgger rounds, including round 0
    beta: tuple[float, ...]  # beta per round (len == rounds), in [0, 1]; beta[0] = 1: the expert
    episodes: dict[str, int] = field(default_factory=lambda: {"empty": 1, "traffic": 1})
    max_distance_m: float = 3000.0  # an episode ends here at the latest (the live caps else)
    max_ticks_per_round: int | None = None  # split evenly: each episode stops at its share
    seed: int = 0
    models: tuple[str, ...] = ()  # the models DAgger retrains (the stage matrix)
    stride: int = 2  # every stride-th visited tick goes into the aggregate (2 = 25 Hz)
    demonstrations: bool = True  # keep the racing-pace demonstrations in every round's data
    final_drive: bool = True  # drive the last round's policy once more (its on-policy figures)
    takeover: TakeoverConfig | None = None  # the expert takes over near the edge (None: never)
    # what each round's model is selected on (early stopping, best epoch), on the validation
    # tracks: the racing-pace demonstrations (split val) or "harness": the expert alone
    # through the live harness there (validation only, never in a round's training data)
    validation: Literal["demonstrations", "harness"] = "demonstrations"
    # which round's policy the stage returns: the last, or the one that drove farthest on the
    # validation tracks (each round's policy drives them once per live scenario, no takeover,
    # up to max_distance_m; Ross et al. 2011 return the best policy on validation too)
    select: Literal["last", "val_distance"] = "last"

    def __post_init__(self) -> None:
        where = f"params.yaml: {SECTION}"
        if self.rounds < 1:
            raise ConfigError(f"{where}.rounds must be >= 1, got {self.rounds}")
        if len(self.beta) != self.rounds:
            raise ConfigError(
                f"{where}.beta: one value per round, got {len(self.beta)} for {self.rounds} rounds"
            )
        bad = [b for b in self.beta if not 0.0 <= b <= 1.0]
        if bad:
            raise ConfigError(f"{where}.beta: values in [0, 1], got {bad}")
        if not self.episodes:
            raise ConfigError(f"{where}.episodes: name at least one live scenario")
        for name, n in self.episodes.items():
            if not 1 <= n < _MAX_EPISODES:
                raise ConfigError(f"{where}.episodes.{name}: 1..{_MAX_EPISODES - 1}, got {n}")
        if not self.max_distance_m > 0:
            raise ConfigError(f"{where}.max_distance_m must be > 0")
        if self.stride < 1:
            raise ConfigError(f"{where}.stride must be >= 1, got {self.stride}")
        if self.max_ticks_per_round is not None and self.max_ticks_per_round < 1:
            raise ConfigError(f"{where}.max_ticks_per_round must be >= 1 or null")

    def beta_of(self, round_: int) -> float:
        if not 0 <= round_ < self.rounds:
            raise ConfigError(
                f"params.yaml: {SECTION}: round {round_} outside 0..{self.rounds - 1}"
            )
        return float(self.beta[round_])


# --- the guard: training tracks only ---------------------------------------------------------
def training_tracks(split: Mapping[str, Any], train_set: str) -> tuple[str, ...]:
    """The tracks of ``train_set`` in a split report (``metrics/steering/data/split.json``, as
    the train stage reads it), checked against its validation and test tracks."""
    sets = split.get("train_sets", {})
    if train_set not in sets:
        raise ConfigError(
            f"split report: no training set {train_set!r}; have {sorted(sets)} "
            "(split_steering.train_sets)"
        )
    tracks = tuple(str(t) for t in sets[train_set]["tracks"])
    held_out = {t for s in ("val", "test") for t in split.get("tracks", {}).get(s, [])}
    leak = sorted(set(tracks) & held_out)
    if leak:
        raise ConfigError(f"split report: training set {train_set!r} holds held-out {leak}")
    return tracks


def check_tracks(tracks: Collection[str], allowed: Collection[str]) -> None:
    """ConfigError unless every track is one of the ``allowed`` (training) tracks: on-policy
    data from a validation or test track would leak it into training."""
    if not tracks:
        raise ConfigError(f"{SECTION}: no tracks to drive on")
    outside = sorted(set(tracks) - set(allowed))
    if outside:
        raise ConfigError(
            f"{SECTION}: {outside} are not training tracks of this model; DAgger drives only "
            f"on its training tracks ({sorted(allowed)}), never on validation or test tracks"
        )


# --- the mixture -----------------------------------------------------------------------------
def mix(beta: float, expert: float, policy: float) -> float:
    """``beta * expert + (1 - beta) * policy`` (exactly the expert at 1, the policy at 0).

    >>> mix(1.0, 0.3, float("nan")), mix(0.0, 0.3, -0.5), mix(0.25, 0.4, 0.0)
    (0.3, -0.5, 0.1)
    """
    if beta >= 1.0:
        return expert
    if beta <= 0.0:
        return policy
    return beta * expert + (1.0 - beta) * policy


def require_policy(policy: SteerFn | None, beta: float) -> None:
    """ConfigError when a round mixes in a policy (beta < 1) but has none."""
    if policy is None and beta < 1.0:
        raise ConfigError(f"{SECTION}: beta {beta} < 1 needs a policy to mix with")


class Takeover:
    """The hysteresis of :class:`TakeoverConfig`: :meth:`update` says, per tick, whether the
    expert drives.

    >>> t = Takeover(TakeoverConfig(enter_trackpos=0.8, exit_trackpos=0.4))
    >>> [t.update(p, 0.0) for p in (0.5, 0.85, 0.6, 0.39, 0.6)]
    [False, True, True, False, False]
    """

    def __init__(self, cfg: TakeoverConfig) -> None:
        self.cfg, self.active = cfg, False

    def update(self, track_pos: float, angle: float) -> bool:
        c, p, a = self.cfg, abs(track_pos), abs(angle)
        if self.active:
            self.active = not (p < c.exit_trackpos and a < c.exit_angle_rad)
        else:
            self.active = p > c.enter_trackpos or a > c.enter_angle_rad
        return self.active


class MixedSteer:
    """The round's steering function: the hosted expert's command (the label) mixed with the
    policy's (clipped to [-1, 1], as the harness clips it), or the expert's alone while a
    :class:`Takeover` is active. Keeps ``(expert, policy, applied, takeover)`` per tick in
    ``records`` and the policy's intermediate variables in ``last``."""

    def __init__(
        self, policy: SteerFn | None, beta: float, takeover: TakeoverConfig | None = None
    ) -> None:
        require_policy(policy, beta)
        self.policy, self.beta = policy, float(beta)
        self.takeover = Takeover(takeover) if takeover is not None and beta < 1.0 else None
        self.records: list[tuple[float, float, float, float]] = []
        self.last: dict[str, float] = {}

    def __call__(self, obs: Observation) -> float:
        if obs.expert is None:
            raise SimulatorError("DAgger needs the hosted expert's command at every tick")
        x = obs.array
        expert = float(x[sc.INDEX[sc.STEER]])
        policy = math.nan
        if self.policy is not None:
            policy = min(1.0, max(-1.0, float(self.policy(obs))))
            self.last = dict(getattr(self.policy, "last", {}))
        taken = self.takeover is not None and self.takeover.update(
            float(x[sc.INDEX[sc.TRACK_POS]]), float(x[sc.INDEX[sc.ANGLE]])
        )
        applied = expert if taken else mix(self.beta, expert, policy)
        self.records.append((expert, policy, applied, float(taken)))
        return applied


# --- one round -------------------------------------------------------------------------------
@dataclass(frozen=True)
class DaggerJob:
    """One episode of a round (what a worker process gets)."""

    live: LiveJob  # driver, model seed, track, live scenario, traffic seed
    round: int
    beta: float
    episode: int  # 0-based within (round, track, live scenario)
    scenario: str  # D1 (empty road) | D2 (traffic): the canonical scenario of the rows
    max_ticks: int | None = None

    @property
    def episode_id(self) -> str:
        return f"dagger/{self.round}/{self.live.scenario}/{self.live.track}/{self.episode:03d}"


def data_scenario(cfg: LiveScenarioConfig) -> str:
    """``D1`` for an empty road (no opponents can start), else ``D2`` (traffic)."""
    return "D1" if cfg.opponents[1] == 0 else "D2"


def plan_round(
    cfg: DaggerConfig,
    round_: int,
    tracks: Sequence[str],
    scenarios: Mapping[str, LiveScenarioConfig],
    driver: str = "policy",
    model_seed: int = -1,
) -> list[DaggerJob]:
    """The round's episodes in their one order: track, live scenario, episode."""
    beta = cfg.beta_of(round_)
    unknown = sorted(set(cfg.episodes) - set(scenarios))
    if unknown:
        raise ConfigError(
            f"params.yaml: {SECTION}.episodes: {unknown} are not live scenarios "
            f"(evaluate_steering.scenarios: {sorted(scenarios)})"
        )
    for name, n in cfg.episodes.items():
        if data_scenario(scenarios[name]) == "D1" and n > 1:
            raise ConfigError(
                f"params.yaml: {SECTION}.episodes.{name}: {n} episodes on an empty road would "
                "be identical copies (simulator, policy and mixture are deterministic); use 1"
            )
    n_jobs = len(tracks) * sum(cfg.episodes.values())
    share = None
    if cfg.max_ticks_per_round is not None:
        share = cfg.max_ticks_per_round // n_jobs
        if share < 1:
            raise ConfigError(
                f"params.yaml: {SECTION}.max_ticks_per_round {cfg.max_ticks_per_round} is "
                f"less than one tick for each of the round's {n_jobs} episodes"
            )
    return [
        DaggerJob(
            LiveJob(driver, model_seed, t, name, cfg.seed + _MAX_EPISODES * round_ + k),
            round_,
            beta,
            k,
            data_scenario(scenarios[name]),
            share,
        )
        for t in tracks
        for name, n in cfg.episodes.items()
        for k in range(n)
    ]


def episode_rows(ep: EpisodeLog, records: NDArray[np.float64], job: DaggerJob) -> pd.DataFrame:
    """The canonical rows of one episode: one per tick the steering function answered (a tick
    the episode was stopped at is not one), ``records`` = its ``(expert, policy, applied,
    takeover)``."""
    rec = np.asarray(records, dtype=np.float64).reshape(-1, 4)
    n = len(rec)
    values = ep.values if ep.values is not None else np.zeros((0, 0))
    if len(values) < n:
        raise DataError(
            None,
            f"episode {job.episode_id}: {n} steering calls but only {len(values)} ticks",
        )
    frame = bridge_frame(values[:n])
    ids = pd.DataFrame(
        {
            sc.SOURCE: job.episode_id,
            sc.FORMAT: "bridge",
            sc.SCENARIO: job.scenario,
            sc.TRACK: job.live.track,
            sc.CATEGORY: ep.category,
            sc.EPISODE: np.full(n, job.episode, dtype=np.int32),
            sc.EPISODE_ID: job.episode_id,
            sc.TICK: np.arange(n, dtype=np.int32),
            sc.NOISE: np.zeros(n),  # no noise on the car; the mixture is recorded instead
        }
    )
    out = pd.concat(
        [
            ids,
            frame[[sc.TIME]],
            frame[sc.LAP].fillna(0).astype(np.int64),
            frame[sc.SCR_NAMES],
        ],
        axis=1,
    )
    out[ROUND] = np.full(n, job.round, dtype=np.int32)
    out[BETA] = np.full(n, job.beta)
    out[LIVE_SCENARIO] = job.live.scenario
    out[APPLIED] = rec[:, 2]
    out[POLICY] = rec[:, 1]
    out[TAKEOVER] = rec[:, 3].astype(np.int8)
    return out


def drive_episode(
    job: DaggerJob, steer: SteerFn, h: Harness
) -> tuple[dict[str, Any], pd.DataFrame]:
    """One episode of a round in the live harness (runs in a worker): (summary, rows)."""
    if not isinstance(steer, MixedSteer):
        raise TypeError(f"a DAgger episode steers with a MixedSteer, got {type(steer)!r}")
    ep, _ = live_episode(job.live, steer, h, job.max_ticks)
    rows = episode_rows(ep, np.asarray(steer.records, dtype=np.float64), job)
    started = rows[sc.TIME].to_numpy() >= 0.0
    expert = rows[sc.STEER].to_numpy()[started]

    def mae(col: str, where: NDArray[np.bool_] | None = None) -> float:
        err = np.abs(rows[col].to_numpy()[started] - expert)
        err = err[np.isfinite(err) & (True if where is None else where)]
        return float(err.mean()) if err.size else math.nan

    taken = rows[TAKEOVER].to_numpy()[started] > 0
    dist = rows[sc.DIST_RACED].to_numpy()[started]
    starts = np.flatnonzero(taken & ~np.r_[False, taken[:-1]])  # ticks a takeover began
    distance = float(rows[sc.DIST_RACED].iloc[-1]) if len(rows) else 0.0
    summary = {
        ROUND: job.round,
        BETA: job.beta,
        "driver": job.live.driver,
        "seed": job.live.seed,
        sc.TRACK: job.live.track,
        LIVE_SCENARIO: job.live.scenario,
        sc.EPISODE: job.episode,
        "traffic_seed": job.live.traffic_seed,
        "status": ep.status.label,
        "reason": ep.reason,
        "ticks": len(rows),
        "distance_m": distance,
        # the policy's own distance: to the first takeover (or the end without one)
        "policy_distance_m": float(dist[starts[0]]) if starts.size else distance,
        "takeovers": int(starts.size),
        "takeover_fraction": float(taken.mean()) if taken.size else 0.0,
        "race_time_s": ep.time_s,
        "wall_s": ep.wall_s,
        "drivers": ep.drivers,
        "policy_mae": mae(POLICY),
        # the policy's error where it drove (no takeover): the on-policy MAE of SafeDAgger
        "policy_mae_driving": mae(POLICY, ~taken),
        "applied_mae": mae(APPLIED),
    }
    return summary, rows


@dataclass(frozen=True)
class RoundData:
    """What one round collected: the rows, one summary per episode, and its wall time."""

    rows: pd.DataFrame
    episodes: pd.DataFrame
    wall_s: float

    @property
    def ticks(self) -> int:
        return len(self.rows)


def collect(
    policy: SteerFn | None,
    round_: int,
    cfg: DaggerConfig,
    tracks: Sequence[str],
    allowed_tracks: Collection[str],
    harness: Harness,
    *,
    driver: str = "policy",
    model_seed: int = -1,
    progress: bool = True,
) -> RoundData:
    """Round ``round_`` of DAgger: drive ``policy`` (a picklable steering function, e.g. a
    :class:`~pernn.steering.policy.NetSteer`; None only when the round's beta is 1) mixed with
    the hosted expert on every track and live scenario, through the live evaluation's harness
    (``harness``, with ``cfg.max_distance_m``), ``harness.cfg.workers`` episodes at a time.
    Every track must be one of ``allowed_tracks`` (the model's training tracks)."""
    check_tracks(tracks, allowed_tracks)
    beta = cfg.beta_of(round_)
    require_policy(policy, beta)
    h = dataclasses.replace(
        harness, cfg=dataclasses.replace(harness.cfg, max_distance_m=cfg.max_distance_m)
    )
    jobs = plan_round(cfg, round_, tracks, h.cfg.scenarios, driver, model_seed)
    t0 = time.monotonic()

    def describe(result: tuple[dict[str, Any], pd.DataFrame]) -> str:
        s = result[0]
        return f"{s[sc.TRACK]} {s[LIVE_SCENARIO]} {s['distance_m']:.0f} m"

    results = run_in_workers(
        drive_episode,
        jobs,
        lambda job: MixedSteer(policy, job.beta, cfg.takeover),
        h,
        progress,
        desc=f"dagger round {round_}",
        describe=describe,
    )
    wall = time.monotonic() - t0
    episodes = pd.DataFrame([s for s, _ in results])
    failed = episodes[episodes["status"] == "failed"]
    if len(failed):
        raise SimulatorError(
            f"{len(failed)} DAgger episodes failed, e.g. "
            + "; ".join(f"{r.track}: {r.reason}" for r in failed.head(3).itertuples())
        )
    rows = _ordered(pd.concat([r for _, r in results], ignore_index=True))
    log.info(
        "dagger round %d (beta %.2f): %d episodes, %d ticks in %.1f s",
        round_,
        beta,
        len(episodes),
        len(rows),
        wall,
    )
    return RoundData(rows, episodes, wall)


def best_round(val_distance_m: Sequence[float]) -> int:
    """The round whose policy drove farthest on the validation tracks; a tie goes to the later
    round (it has seen more on-policy data).

    >>> best_round([400.0, 2500.0, 1800.0, 2500.0])
    3
    """
    if not val_distance_m:
        raise ValueError("no round to select from")
    best = max(val_distance_m)
    return max(i for i, d in enumerate(val_distance_m) if d == best)


def round_summary(data: RoundData) -> dict[str, Any]:
    """Figures of a round for a metrics file: ticks, wall time, distance and the on-policy
    error (``|policy - expert|``, race time >= 0) per live scenario."""
    ep = data.episodes
    out: dict[str, Any] = {
        "episodes": len(ep),
        "ticks": data.ticks,
        "wall_s": round(data.wall_s, 2),
        "ticks_per_s": data.ticks / data.wall_s if data.wall_s > 0 else math.nan,
    }
    for name, g in ep.groupby(LIVE_SCENARIO, sort=True):
        out[str(name)] = {
            "episodes": len(g),
            "ticks": int(g["ticks"].sum()),
            "distance_m_mean": float(g["distance_m"].mean()),
            "left_track": int((g["status"] == "left track").sum()),
            "policy_mae": float(g["policy_mae"].mean()),
            "policy_distance_m_mean": float(g["policy_distance_m"].mean()),
            "takeovers": int(g["takeovers"].sum()),
            "takeover_fraction": float(
                (g["takeover_fraction"] * g["ticks"]).sum() / max(int(g["ticks"].sum()), 1)
            ),
            "km_per_takeover": (
                float(g["distance_m"].sum() / 1000.0 / g["takeovers"].sum())
                if g["takeovers"].sum() > 0
                else math.nan
            ),
        }
    return out


# --- aggregation and the training table ------------------------------------------------------
def _ordered(rows: pd.DataFrame) -> pd.DataFrame:
    out = rows.sort_values(list(ORDER), kind="stable").reset_index(drop=True)
    for col in _STRINGS:
        out[col] = out[col].astype(str).astype("category")
    return out


def aggregate(previous: pd.DataFrame | None, new: pd.DataFrame) -> pd.DataFrame:
    """All earlier rounds' rows and a new round's, in one deterministic order (round, episode
    id, tick) whatever the inputs' order. Refuses different columns and a round twice."""
    if previous is None or len(previous) == 0:
        return _ordered(new)
    if list(previous.columns) != list(new.columns):
        diff = sorted(set(previous.columns) ^ set(new.columns))
        raise DataError(
            None,
            "DAgger rows with different columns" + (f": {diff[:5]}" if diff else " (order)"),
            expected="rows from pernn.steering.dagger.collect",
        )
    again = sorted({int(r) for r in previous[ROUND].unique()} & {int(r) for r in new[ROUND]})
    if again:
        raise DataError(
            None,
            f"round{'s' if len(again) > 1 else ''} {again} already in the aggregate",
            column=ROUND,
            n_rows=int(new[ROUND].isin(again).sum()),
            expected="each round added once",
        )
    return _ordered(pd.concat([previous, new], ignore_index=True))


def training_table(
    rows: pd.DataFrame,
    split_cfg: SplitConfig,
    clean_cfg: CleanConfig,
    angles_deg: Sequence[float],
    allowed_tracks: Collection[str],
) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Aggregated rows -> a training table like ``data/processed/steering/train.parquet``
    (:func:`pernn.steering.features.output_columns`, then :data:`DAGGER_COLUMNS`): the
    ``clean_torcs`` rules, then ``split_steering``'s labels, masks and categories, every row
    ``train``. Returns the table and a report (rows dropped per rule, rows per round)."""
    check_tracks(set(rows[sc.TRACK].astype(str)), allowed_tracks)
    kept, clean_report = cleaning.clean(rows, clean_cfg)
    pool = dataclasses.replace(
        split_cfg,
        test_categories=(),
        test_tracks=(),
        val_tracks=(),
        train_sets={"dagger": "all"},
    )
    tables, split_report = feat.split_tables(kept, pool, angles_deg)
    table = tables["train"]
    if len(table) != len(kept):  # pragma: no cover - every track is in the pool
        raise DataError(None, f"{len(kept) - len(table)} DAgger rows fell outside the pool")
    for col in DAGGER_COLUMNS:  # the same rows in the same order (both indexed 0..n-1)
        values = kept[col]
        table[col] = values.astype(np.float32) if values.dtype == np.float64 else values
    report = {
        "rows_in": len(rows),
        "rows": len(table),
        "rows_by_round": {str(k): int(v) for k, v in table[ROUND].value_counts().items()},
        "rows_by_scenario": split_report["rows_by_scenario"]["train"],
        "tracks": sorted(set(table[sc.TRACK].astype(str))),
        "clean": clean_report,
        "labels": split_report["labels"],
        "empty_road_fraction": split_report["empty_road_fraction"]["train"],
    }
    return table, report


def with_demonstrations(table: pd.DataFrame, demonstrations: pd.DataFrame) -> pd.DataFrame:
    """The expert's demonstrations (rows of ``train.parquet``) followed by a DAgger training
    table, with the DAgger columns filled for the demonstrations: round -1, beta 1, applied =
    the expert's command, no policy."""
    demo = demonstrations.assign(
        **{
            ROUND: np.int32(-1),
            BETA: np.float32(1.0),
            LIVE_SCENARIO: "",
            APPLIED: demonstrations[sc.STEER].to_numpy(np.float32),
            POLICY: np.float32(np.nan),
            TAKEOVER: np.int8(0),
        }
    )
    if list(demo.columns) != list(table.columns):
        diff = sorted(set(demo.columns) ^ set(table.columns))
        raise DataError(
            None,
            f"demonstrations and DAgger table differ in columns: {diff[:5] or '(order)'}",
            expected="both from the same split_steering features",
        )
    out = pd.concat([demo, table], ignore_index=True)
    for col in (*_STRINGS, sc.SPLIT, sc.SCENARIO_CATEGORY):
        out[col] = out[col].astype(str).astype("category")
    out[ROUND] = out[ROUND].astype(np.int32)
    return out
