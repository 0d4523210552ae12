"""The DAgger stage (``dagger_steering@<model>``) as a library function.

Apart from :mod:`pernn.steering.stages` so that editing DAgger does not change a dependency of
the behaviour-cloning stages (training, tuning, evaluation): :mod:`pernn.steering.dagger` holds
the rounds' pieces (collection, takeover, summaries, round selection), this module the chain
of rounds per seed, its files and its MLflow runs.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import shutil
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pandas as pd

from pernn import io
from pernn.config import flatten, from_dict, to_dict
from pernn.overrides import choice_tags
from pernn.steering import columns as sc
from pernn.steering import config as scfg
from pernn.steering.stages import (
    EXPERIMENT,
    data_version,
    eval_context,
    harness,
    live_jobs,
    params_or_load,
    resolve_physics,
    torcs_config,
    tracker_for,
    tuned_configuration,
)
from pernn.tracking import Run, git_commit
from pernn.train import runs

log = logging.getLogger(__name__)


def run_dagger(
    params: Mapping[str, Any] | None,
    model: str,
    processed_dir: Path,
    split_report: Path,
    out_dir: Path,
    data_dir: Path,
    metrics_path: Path,
    resolved_path: Path | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """DAgger for one model (stage ``dagger_steering@<model>``), one chain per seed: round 0
    drives the expert alone in the live harness (beta 1: the harness demonstrations, shared
    by the seeds); round ``r >= 1`` drives the previous round's policy (round 0's policy is
    trained on the demonstrations and round 0's data), mixed with beta ``r``, on the model's
    training tracks only; every visited tick is labelled with the hosted expert's command,
    the rounds are aggregated and the model is retrained (its phases as configured). The final
    round's policy goes to ``out_dir/seed_<k>/`` (as ``train_steering`` writes it, so the
    evaluation is the same), every round's to ``seed_<k>/rounds/<r>/``; each round's rows to
    ``data_dir``; per-round figures (on-policy MAE, distance, ticks) to ``metrics_path`` and
    to a nested MLflow run per round (tags ``training: dagger``, ``round``)."""
    from pernn.steering import dagger
    from pernn.steering.data import read_split, stride_rows, to_split
    from pernn.steering.live import run_jobs
    from pernn.steering.policy import NetSteer, NumpyNet
    from pernn.steering.train import group_config, model_tags, train_seed

    params = params_or_load(params)
    if resolved_path is not None:
        runs.check_resolved(resolved_path, scfg.resolved(params, model))
    dcfg = from_dict(dagger.DaggerConfig, params.get(dagger.SECTION) or {}, where=dagger.SECTION)
    split_cfg: scfg.SplitConfig = scfg.load("split_steering", scfg.SplitConfig, params)
    clean_cfg: scfg.CleanConfig = scfg.load("clean_torcs", scfg.CleanConfig, params)
    entry, train_cfg, config_info = tuned_configuration(params, model, None)
    cfg, mcfg, split, steer_lock, _test_tracks = eval_context(params, split_report)
    h = harness(params, cfg, mcfg, split, steer_lock)
    angles = torcs_config(params).sensors.track_angles_deg
    tracks = list(dagger.training_tracks(split, entry.train_set))
    features = list(sc.expand_features(split_cfg.features))
    physics, car = resolve_physics(params)
    seeds = list(train_cfg.seeds)
    import torch

    torch.set_num_threads(train_cfg.threads)

    def table_of(rows: pd.DataFrame) -> pd.DataFrame:
        table, _rep = dagger.training_table(rows, split_cfg, clean_cfg, angles, tracks)
        return stride_rows(table, dcfg.stride)

    demos = read_split(processed_dir, "train", features, tracks)
    demos = stride_rows(demos, train_cfg.stride)
    columns = list(demos.columns)
    val_rows = stride_rows(read_split(processed_dir, "val", features), train_cfg.stride)
    val_tracks = sorted(set(val_rows[sc.TRACK].astype(str)))
    recorded = {k: v for k, v in to_dict(dcfg).items() if k != "models"}  # not the stage matrix
    with io.atomic_dir(data_dir) as data_tmp:
        if dcfg.validation == "harness":  # the expert alone in the harness, validation tracks
            expert_only = dataclasses.replace(dcfg, rounds=1, beta=(1.0,))
            held = dagger.collect(
                None, 0, expert_only, val_tracks, val_tracks, h, driver="expert",
                progress=progress,
            )  # fmt: skip
            val_table, _rep = dagger.training_table(
                held.rows, split_cfg, clean_cfg, angles, val_tracks
            )
            val_rows = stride_rows(val_table, dcfg.stride)[columns]
            io.write_parquet(val_rows, data_tmp / "validation.parquet")
        val = to_split(val_rows, features, physics, train_cfg.phase2_data)
        t0 = time.perf_counter()
        first = dagger.collect(
            None, 0, dcfg, tracks, tracks, h, driver="expert", progress=progress
        )
        expert_rows = table_of(first.rows)
        io.write_parquet(expert_rows, data_tmp / "round_0.parquet")
        shared = {"round": 0, "beta": dcfg.beta_of(0), **dagger.round_summary(first)}
        log.info(
            "%s: round 0 (expert, %d ticks) in %.0f s",
            model,
            first.ticks,
            time.perf_counter() - t0,
        )

        version = data_version(processed_dir)
        ctx = runs.RunContext(
            case_study=EXPERIMENT,
            data_version=version,
            git_commit=git_commit(),
            dvc_stage=os.environ.get("PERNN_DVC_STAGE", f"dagger_steering@{model}"),
            tuned=bool(config_info["tuned"]),
            extra_tags={**choice_tags(config_info), "training": "dagger"},
            dataset={"name": "steering train+val", "source": processed_dir, "digest": version},
        )
        tracker = tracker_for(params)

        def params_for_seed(seed: int) -> dict[str, Any]:
            return flatten(
                {
                    "model": to_dict(entry),
                    "train": train_cfg.loggable(),
                    "schedule": to_dict(train_cfg.schedules.get(entry.schedule, ())),
                    "dagger": recorded,
                    "train_tracks": tracks,
                    "seed": seed,
                }
            )

        val_h = dataclasses.replace(
            h, cfg=dataclasses.replace(h.cfg, max_distance_m=dcfg.max_distance_m)
        )

        def validation_drive(policy: Any, seed: int) -> dict[str, Any]:
            """The policy on the validation tracks, each live scenario once, no takeover."""
            jobs = live_jobs(model, [seed], val_tracks, h.cfg.scenarios)
            eps, _traces, _speed = run_jobs(jobs, lambda _job: policy, val_h, False)
            return {
                "tracks": val_tracks,
                "distance_m": float(eps["distance_m"].mean()),
                "left_track": int((eps["status"] == "left track").sum()),
                **{
                    f"{scen}_distance_m": float(g["distance_m"].mean())
                    for scen, g in eps.groupby("scenario", sort=True)
                },
            }

        def train_chain(seed: int, out: Path, run: Run) -> dict[str, Any]:
            summaries_by_round: list[dict[str, Any]] = []
            aggregate = expert_rows
            rounds: list[dict[str, Any]] = []
            summary: dict[str, Any] = {}
            policy = None
            for r in range(dcfg.rounds):
                info: dict[str, Any]
                if r == 0:
                    info = dict(shared)
                else:
                    data = dagger.collect(
                        policy, r, dcfg, tracks, tracks, h, model_seed=seed, progress=progress
                    )
                    new = table_of(data.rows)
                    io.write_parquet(new, data_tmp / f"round_{r}_seed_{seed}.parquet")
                    aggregate = pd.concat([aggregate, new], ignore_index=True)
                    info = {"round": r, "beta": dcfg.beta_of(r), **dagger.round_summary(data)}
                parts = [demos] if dcfg.demonstrations else []
                frame = pd.concat([*parts, aggregate[columns]], ignore_index=True)
                for col in (sc.SOURCE, sc.FORMAT, sc.SCENARIO, sc.TRACK, sc.CATEGORY):
                    if col in frame:
                        frame[col] = frame[col].astype(str).astype("category")
                train = to_split(frame, features, physics, train_cfg.phase2_data)
                round_dir = out / "rounds" / str(r)
                round_dir.mkdir(parents=True)
                tags = {**ctx.tags(), **model_tags(model, entry, len(tracks)), "round": r}
                with tracker.run(
                    f"{model}-seed{seed}-round{r}", {**tags, "seed": seed}, run
                ) as rr:
                    summary = train_seed(
                        model, entry, train, val, train_cfg, physics, seed, round_dir, rr
                    )
                    summaries_by_round.append(summary)
                    info["train_rows"] = len(train)
                    info["val"] = summary["val"]
                    policy = NetSteer(NumpyNet.load(round_dir / "policy.npz"), features)
                    if dcfg.select == "val_distance":
                        info["val_drive"] = validation_drive(policy, seed)
                    rr.log_metrics(_round_metrics(info))
                rounds.append(info)
            chosen = dcfg.rounds - 1
            if dcfg.select == "val_distance":
                chosen = dagger.best_round([r["val_drive"]["distance_m"] for r in rounds])
                summary = summaries_by_round[chosen]
                policy = NetSteer(
                    NumpyNet.load(out / "rounds" / str(chosen) / "policy.npz"), features
                )
            if dcfg.final_drive:  # the returned policy once more on the training tracks
                last = dcfg.rounds
                final_cfg = dataclasses.replace(dcfg, rounds=last + 1, beta=(*dcfg.beta, 0.0))
                data = dagger.collect(
                    policy, last, final_cfg, tracks, tracks, h, model_seed=seed, progress=progress
                )
                rounds.append(
                    {"round": last, "beta": 0.0, "final": True, **dagger.round_summary(data)}
                )
                run.log_metrics(_round_metrics(rounds[-1], prefix="train_tracks/"))
            run.log_metrics({"selected_round": float(chosen)})
            final = out / "rounds" / str(chosen)
            for f in ("model.pt", "policy.npz", "history.csv"):
                shutil.copy2(final / f, out / f)
            summary = dict(summary)
            summary["rounds"] = rounds
            summary["selected_round"] = chosen
            return summary

        summaries = runs.train_seeds(
            model,
            seeds,
            out_dir,
            train_chain,
            tracker,
            ctx,
            model_tags(model, entry, len(tracks)),
            {**group_config(entry, train_cfg), "dagger": recorded},
            params_for_seed,
            {"val": len(val)},
        )
    result = {
        "model": model,
        "training": "dagger",
        "train_set": entry.train_set,
        "n_tracks": len(tracks),
        "tracks": tracks,
        "car": car,
        "physics": physics,
        "config": config_info,
        "dagger": recorded,
        "seeds": summaries,
    }
    io.write_json(result, metrics_path)
    return result


def _round_metrics(info: Mapping[str, Any], prefix: str = "") -> dict[str, float]:
    """A round's figures as flat MLflow metrics (on-policy MAE and distance per scenario)."""
    out: dict[str, float] = {}
    for k in ("ticks", "train_rows"):
        if k in info:
            out[prefix + k] = float(info[k])
    for scen, v in info.items():
        if isinstance(v, Mapping) and "distance_m_mean" in v:
            out[f"{prefix}{scen}/distance_m"] = float(v["distance_m_mean"])
            out[f"{prefix}{scen}/policy_mae"] = float(v["policy_mae"])
            for k in ("policy_distance_m_mean", "takeover_fraction", "takeovers"):
                if k in v:
                    out[f"{prefix}{scen}/{k.removesuffix('_mean')}"] = float(v[k])
    for k, v in (info.get("val") or {}).items():
        out[f"{prefix}val/{k}"] = float(v)
    for k, v in (info.get("val_drive") or {}).items():
        if k != "tracks":
            out[f"{prefix}val_drive/{k}"] = float(v)
    return out
