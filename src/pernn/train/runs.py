"""What every case study's training stage shares: the training section, the seed loop, the run
context and tags, and the MLflow layout (one parent run per model configuration and data, one
nested run per seed).

A case study (``pernn.nee``, ``pernn.steering``, ...) subclasses :class:`TrainSettings` for
its ``train_<case>`` section (adding only its own keys), builds its data, and hands
:func:`train_seeds` a function that trains one seed into a folder. Networks of any case study
train through :func:`fit_network`; the configuration tree that tuning overrides is built by
:func:`config_tree` / :func:`configured`. See docs/framework.md.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Literal, TypeVar

import torch

from pernn import io
from pernn.config import expand_variants, from_dict, get_section, to_dict
from pernn.errors import ConfigError, PernnError
from pernn.nn.pernn import PhysicsEncodedNet
from pernn.nn.registry import NeuralModelConfig, ProblemSpec, build_model, parameter_table
from pernn.overrides import apply_overrides
from pernn.tracking import Run, Tracker, config_digest
from pernn.train.loop import EpochCallback, FitResult, PhaseConfig, SchedulerConfig, TrainConfig
from pernn.train.loop import fit as fit_loop

log = logging.getLogger(__name__)

S = TypeVar("S", bound="TrainSettings")


@dataclass(frozen=True)
class TrainSettings:
    """The keys every ``train_<case>`` section has. ``models`` are the stage matrix, each of
    ``seeds`` trains inside one stage; a model entry names one of ``schedules`` (its phases)."""

    # Keys that are not one model's training configuration (never tuned, not in the tree).
    NOT_TUNABLE: ClassVar[tuple[str, ...]] = (
        "models",
        "seeds",
        "schedules",
        "use_tuned",
        "workers",
    )

    models: tuple[str, ...]
    seeds: tuple[int, ...]
    schedules: dict[str, tuple[PhaseConfig, ...]]
    batch_size: int = 256
    lr: float = 1e-3
    weight_decay: float = 0.0
    loss_scale: Literal["standard", "raw"] = "standard"
    grad_clip: float | None = None
    scheduler: SchedulerConfig | None = None
    threads: int = 1
    workers: int = 1  # seeds trained at once, one process each (results as sequential ones)
    max_epochs: int | None = None  # caps every phase's epochs (a short smoke run)
    zero_init_residual: bool = False  # residual output layer starts at 0: PERNN = PENN at start
    use_tuned: bool = True  # apply the tune stage's best configuration (when it found one)

    def train_config(self, schedule: str, section: str = "train") -> TrainConfig:
        """The trainer's configuration for the phases of ``schedule``."""
        if schedule not in self.schedules:
            raise ConfigError(
                f"params.yaml: {section}.schedules has no {schedule!r}; "
                f"have {sorted(self.schedules)}"
            )
        phases = self.schedules[schedule]
        if self.max_epochs is not None:
            cap = self.max_epochs
            phases = tuple(dataclasses.replace(p, epochs=min(p.epochs, cap)) for p in phases)
        return TrainConfig(
            phases=phases,
            batch_size=self.batch_size,
            lr=self.lr,
            weight_decay=self.weight_decay,
            loss_scale=self.loss_scale,
            grad_clip=self.grad_clip,
            scheduler=self.scheduler,
            threads=self.threads,
        )

    def loggable(self) -> dict[str, Any]:
        """The settings as MLflow params (the schedules are logged per model)."""
        return {k: v for k, v in to_dict(self).items() if k != "schedules"}


# --- the configuration tree that tuning overrides ---------------------------------------------
def config_tree(
    params: Mapping[str, Any],
    models_section: str,
    train_section: str,
    model: str,
    not_tunable: Sequence[str] = TrainSettings.NOT_TUNABLE,
) -> dict[str, Any]:
    """What tuning may change for ``model``, as plain data with three roots: ``model`` (its
    resolved entry of ``models_section``), ``train`` (the ``train_section`` settings such as
    ``lr``, ``batch_size``) and ``phase`` (the phases of the entry's ``schedule`` by name; empty
    for an entry without one, e.g. a tree)."""
    raw = expand_variants(get_section(params, models_section), where=models_section)
    if model not in raw:
        raise ConfigError(f"params.yaml: {models_section} has no {model!r}; have {sorted(raw)}")
    entry = raw[model]
    train = get_section(params, train_section)
    tree: dict[str, Any] = {
        "model": entry,
        "train": {k: v for k, v in train.items() if k not in not_tunable},
        "phase": {},
    }
    schedule = entry.get("schedule") if isinstance(entry, Mapping) else None
    if schedule is not None:
        phases = (train.get("schedules") or {}).get(schedule)
        if phases is None:
            raise ConfigError(
                f"params.yaml: {train_section}.schedules has no {schedule!r} ({model})"
            )
        tree["phase"] = {str(ph["name"]): ph for ph in phases}
    return tree


def configured(
    params: Mapping[str, Any],
    models_section: str,
    train_section: str,
    settings: type[S],
    model: str,
    overrides: Mapping[str, Any],
    build_entry: Callable[[Mapping[str, Any], str], Any],
) -> tuple[Any, S]:
    """``model``'s entry (built by ``build_entry(raw, where)``) and its ``settings`` with
    ``overrides`` (dotted keys of :func:`config_tree`, e.g. from the tuned file) applied."""
    tree = apply_overrides(
        config_tree(params, models_section, train_section, model, settings.NOT_TUNABLE),
        overrides,
    )
    entry = build_entry(tree["model"], f"{models_section}.{model} (tuned)")
    train = dict(get_section(params, train_section))
    train.update(tree["train"])
    schedule = getattr(entry, "schedule", None)
    if schedule is not None:
        train["schedules"] = {**train["schedules"], schedule: list(tree["phase"].values())}
    return entry, from_dict(settings, train, where=f"{train_section} (tuned)")


# --- runs -------------------------------------------------------------------------------------
@dataclass
class RunContext:
    """Everything besides the model entry that identifies a training run."""

    case_study: str
    data_version: str
    git_commit: str
    dvc_stage: str = ""
    tuned: bool = False  # trained at the tune stage's best configuration
    extra_tags: dict[str, str] = field(default_factory=dict)
    dataset: Mapping[str, Any] = field(default_factory=dict)  # see Run.log_dataset

    def tags(self) -> dict[str, str]:
        return {
            "case_study": self.case_study,
            "tuned": str(self.tuned).lower(),
            "git_commit": self.git_commit,
            "data_version": self.data_version,
            **self.extra_tags,
        }

    def group(self, model: str, config: Mapping[str, Any]) -> str:
        """Seeds of one model, configuration and data share one parent run."""
        return config_digest(
            {
                "name": f"{self.case_study}:{model}",
                **config,
                "data": self.data_version,
                "tuned": self.tuned,
            }
        )


def network_tags(name: str, net: NeuralModelConfig) -> dict[str, str]:
    """Run tags a user filters by in the MLflow UI (the ablation flags of a network)."""
    return {
        "model": name,
        "family": "neural",
        "physics": net.physics or "none",
        "physics_mode": net.physics_mode if net.physics else "none",
        "residual": "no" if net.residual is None else "yes",
        "residual_source": "none" if net.residual is None else net.residual.source,
        "layer": net.encoder.layer,
    }


def best_val(result: FitResult) -> dict[str, float]:
    """Validation metrics (without the ``val/`` prefix) at the epoch the last phase restored
    (its best by its monitor)."""
    if not result.history or not result.phases:
        return {}
    last = result.phases[-1]
    rows = [r for r in result.history if r["phase"] == last.name]
    best = next((r for r in rows if r["epoch"] == last.best_epoch), rows[-1])
    return {k[4:]: float(v) for k, v in best.items() if k.startswith("val/")}


def zero_output_layer(block: torch.nn.Module) -> None:
    """Zero the last linear layer of ``block``: a residual that starts as no correction."""
    last = [m for m in block.modules() if isinstance(m, torch.nn.Linear)][-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.zero_()


@dataclass
class TrainedNetwork:
    model: PhysicsEncodedNet
    result: FitResult
    parameters: dict[str, int]

    def summary(self, name: str, seed: int) -> dict[str, Any]:
        """The seed's entry of the training metrics file."""
        return {
            "model": name,
            "seed": seed,
            "parameters": self.parameters,
            "phases": [vars(p) for p in self.result.phases],
            "samples_per_second": self.result.samples_per_second,
            "val": best_val(self.result),
        }


def fit_network(
    name: str,
    net: NeuralModelConfig,
    problem: ProblemSpec,
    physics_params: Mapping[str, Mapping[str, Any]],
    settings: TrainSettings,
    schedule: str,
    train: Mapping[str, torch.Tensor],
    val: Mapping[str, torch.Tensor],
    target_std: Any,
    seed: int,
    output: str,
    callbacks: Sequence[EpochCallback] = (),
) -> TrainedNetwork:
    """Build ``net`` for ``problem`` (initial weights from ``seed``) and train it through the
    phases of ``schedule``."""
    torch.manual_seed(seed)
    model = build_model(net, problem, physics_params)
    if settings.zero_init_residual and model.residual is not None:
        zero_output_layer(model.residual)
    counts = parameter_table(model)
    log.info("%s seed %d: %d parameters %s", name, seed, counts["total"], counts)
    result = fit_loop(
        model,
        dict(train),
        dict(val),
        settings.train_config(schedule),
        target_std,
        seed=seed,
        output=output,
        callbacks=callbacks,
    )
    return TrainedNetwork(model, result, counts)


SeedFn = Callable[[int, Path, Run], dict[str, Any]]
"""``train(seed, out_dir, run) -> summary``: train one seed into ``out_dir`` (a fresh folder)
and return its summary (with ``val`` metrics and ``parameters``)."""


def train_seeds(
    name: str,
    seeds: Sequence[int],
    out_dir: Path,
    train: SeedFn,
    tracker: Tracker,
    ctx: RunContext,
    tags: Mapping[str, Any],
    config: Mapping[str, Any],
    params_for_seed: Callable[[int], Mapping[str, Any]],
    n_rows: Mapping[str, int],
    workers: int = 1,
) -> dict[str, Any]:
    """Train ``name`` for each seed into ``out_dir/seed_<k>/`` (the whole folder written
    atomically), each seed a nested MLflow run under the model's parent run (found by
    ``config`` and the context). Returns the per-seed summaries by seed.

    ``workers`` > 1 trains that many seeds at once, each in a spawned worker process (which
    imports ``pernn``, so the pinned numerics apply there too); ``train`` must then pickle
    (e.g. a :func:`functools.partial` of a module-level function). A seed's result does not
    depend on where it trains: every seed starts from :func:`pernn.train.loop.seed_everything`
    and trains single-threaded (``threads``), so the outputs equal a sequential run's but for
    timings and run ids (tests/unit/nee/test_parallel_seeds.py)."""
    all_tags = {**ctx.tags(), **tags}
    model_params = {**params_for_seed(seeds[0]), "seed": "per run"} if seeds else {}
    parent = tracker.parent(name, ctx.group(name, config), all_tags, model_params)
    summaries: dict[str, Any] = {}
    with io.atomic_dir(out_dir) as root:
        jobs = [
            SeedJob(
                name,
                seed,
                root,
                train,
                tracker,
                all_tags,
                ctx,
                parent,
                params_for_seed(seed),
                dict(n_rows),
            )
            for seed in seeds
        ]
        for job, summary in zip(jobs, run_jobs(jobs, workers), strict=True):
            summaries[str(job.seed)] = summary
    if summaries:
        first = next(iter(summaries.values()))
        parent.set_tags({"parameters": first["parameters"]["total"]})
    return summaries


@dataclass(frozen=True)
class SeedJob:
    """One seed of :func:`train_seeds`: everything its worker needs (it pickles)."""

    name: str
    seed: int
    root: Path
    train: SeedFn
    tracker: Tracker
    tags: Mapping[str, Any]
    ctx: RunContext
    parent: Run
    params: Mapping[str, Any]
    n_rows: Mapping[str, int]

    def __call__(self) -> dict[str, Any]:
        """Train the seed into ``root/seed_<k>/`` (atomically) in its own nested MLflow run."""
        t0 = time.perf_counter()
        seed_tags = {**self.tags, "seed": self.seed, "dvc_stage": self.ctx.dvc_stage}
        with (
            self.tracker.run(f"{self.name}-seed{self.seed}", seed_tags, self.parent) as run,
            io.atomic_dir(self.root / f"seed_{self.seed}") as tmp,
        ):
            run.log_params(self.params)
            if self.ctx.dataset:
                run.log_dataset(**self.ctx.dataset)
            summary = self.train(self.seed, tmp, run)
            summary["seconds"] = time.perf_counter() - t0
            summary["n_rows"] = dict(self.n_rows)
            summary["run_id"] = run.run_id
            summary["parent_run_id"] = self.parent.run_id
            run.log_metrics({f"val/{k}": v for k, v in summary["val"].items()})
            run.log_metrics({"parameters": float(summary["parameters"]["total"])})
            run.set_tags({"parameters": summary["parameters"]["total"]})
            if (tmp / "history.csv").exists():
                run.log_artifact(tmp / "history.csv")
        return summary


def _run_job(job: SeedJob) -> dict[str, Any]:
    """A job in a worker process: a :class:`PernnError` comes back as one (its subclasses'
    constructors take other arguments than their pickled form)."""
    try:
        return job()
    except PernnError as exc:
        raise PernnError(str(exc)) from None


def run_jobs(jobs: Sequence[SeedJob], workers: int) -> list[dict[str, Any]]:
    """The jobs' summaries in job order: in this process (``workers`` <= 1 or a single job),
    else ``workers`` spawned processes; the first failure cancels the jobs not started and is
    raised once the running ones end (their folders are discarded with the stage's)."""
    workers = max(1, min(workers, len(jobs)))
    if workers == 1:
        return [job() for job in jobs]
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    from pernn.logs import setup_logging

    log.info("%d seeds in %d worker processes", len(jobs), workers)
    with ProcessPoolExecutor(
        workers, mp_context=mp.get_context("spawn"), initializer=setup_logging
    ) as pool:
        futures = [pool.submit(_run_job, job) for job in jobs]
        try:
            return [f.result() for f in futures]
        except BaseException:
            for f in futures:
                f.cancel()
            raise


# --- resolved configuration files (what one model's stages run with) --------------------------
RESOLVED_HEADER = (
    "# Generated by `dvc repro {stage}` from params.yaml (docs/framework.md): do not edit.\n"
    "# What the stages of model {model!r} run with, before any tuned overrides.\n"
)


def resolved_model(
    params: Mapping[str, Any],
    models_section: str,
    train_section: str,
    model: str,
    not_tunable: Sequence[str] = TrainSettings.NOT_TUNABLE,
    **extra: Any,
) -> dict[str, Any]:
    """One model's configuration as plain data: its entry (variants resolved), the train keys
    it uses, its schedule's phases, the seeds, plus ``extra`` (e.g. the drivers)."""
    tree = config_tree(params, models_section, train_section, model, not_tunable)
    train = get_section(params, train_section)
    return {
        "model": model,
        "entry": tree["model"],
        "train": tree["train"],
        "phases": list(tree["phase"].values()),
        "seeds": list(train["seeds"]),
        **extra,
    }


def write_resolved(configs: Mapping[str, Mapping[str, Any]], out_dir: Path, stage: str) -> None:
    """``out_dir/<model>.yaml`` for every model (the folder replaced as a whole)."""
    import yaml

    with io.atomic_dir(out_dir) as tmp:
        for model, cfg in configs.items():
            text = RESOLVED_HEADER.format(stage=stage, model=model) + yaml.safe_dump(
                to_dict(cfg), sort_keys=False, width=99
            )
            io.write_text(text, tmp / f"{model}.yaml")


def check_resolved(path: Path, expected: Mapping[str, Any]) -> None:
    """The stage's resolved file (its DVC dependency) must say what params.yaml says now: a
    stale file is an error naming the stage that rewrites it, never a silent mismatch."""
    import yaml

    if not Path(path).exists():
        raise ConfigError(f"{path}: resolved configuration not found (run its configure stage)")
    found = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    if found != to_dict(expected):
        differ = sorted(k for k in {*found, *expected} if found.get(k) != to_dict(expected).get(k))
        raise ConfigError(
            f"{path}: out of date with params.yaml (differs in {differ}); "
            "`dvc repro` rewrites it first"
        )
