"""Progress display: log lines off a terminal (no carriage returns, bounded rate, first and
last epoch), bars on one, $PERNN_PROGRESS, and training that is identical with or without it."""

import io
import logging

import optuna
import pytest
import torch
from torch import nn

from pernn.errors import ConfigError
from pernn.progress import EpochProgress, TrialProgress, resolve_interval, resolve_mode
from pernn.train.loop import EarlyStoppingConfig, PhaseConfig, TrainConfig, fit


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


class FakeTTY(io.StringIO):
    def isatty(self) -> bool:
        return True


@pytest.fixture
def sink(request):
    """A logger writing to a string (what a CI log file would hold)."""
    buf = io.StringIO()
    logger = logging.getLogger(f"test_progress.{request.node.name}")
    logger.propagate = False
    logger.setLevel(logging.INFO)
    handler = logging.StreamHandler(buf)
    logger.addHandler(handler)
    yield logger, buf
    logger.removeHandler(handler)


def run_phase(progress, clock, epochs, seconds_per_epoch, stop_after=None, stopped_by="epochs"):
    progress.start_phase("full", epochs, "val/mae")
    for epoch in range(stop_after or epochs):
        clock.t += seconds_per_epoch
        progress.epoch(
            epoch, {"train/loss": 1.0 / (epoch + 1), "val/mae": 2.0 - epoch, "lr": 1e-3}
        )
    progress.end_phase(stopped_by)


def epochs_logged(text):
    return [int(line.split("epoch ")[1].split("/")[0]) for line in text.splitlines()]


def test_log_mode_writes_first_last_and_at_most_one_line_per_interval(sink, capsys):
    logger, buf = sink
    clock = FakeClock()
    with EpochProgress("log", interval_s=30, clock=clock, logger=logger) as progress:
        run_phase(progress, clock, epochs=10, seconds_per_epoch=10)
        run_phase(progress, clock, epochs=100, seconds_per_epoch=1)
    text = buf.getvalue()
    # phase 1 (10 s/epoch): the first, then every 30 s, and the last; phase 2 (1 s/epoch): the
    # first, then every 30 s (epochs 31, 61, 91), and the last
    assert epochs_logged(text) == [1, 4, 7, 10, 1, 31, 61, 91, 100]
    assert "\r" not in text and "\r" not in capsys.readouterr().err  # no bar drawn either
    first = text.splitlines()[0]
    assert first.startswith("full: epoch 1/10 train/loss=1 val/mae=2 (best 2, this epoch)")
    assert "lr=0.001 [00:10 elapsed, at most 01:30 left]" in first
    assert "full: epoch 10/10 train/loss=0.1 val/mae=-7 (best -7, this epoch)" in text


def test_log_mode_logs_the_last_epoch_of_an_early_stopped_phase_once(sink):
    logger, buf = sink
    clock = FakeClock()
    with EpochProgress("log", interval_s=30, clock=clock, logger=logger) as progress:
        run_phase(progress, clock, 1000, 1, stop_after=45, stopped_by="early_stopping")
        run_phase(progress, clock, 1000, 1, stop_after=31, stopped_by="loss_threshold")
    lines = buf.getvalue().splitlines()
    assert epochs_logged("\n".join(lines)) == [1, 31, 45, 1, 31]
    assert lines[2].startswith("full: epoch 45/1000") and lines[2].endswith("(early_stopping)")
    assert not lines[4].endswith(")")  # epoch 31 was logged on time: not repeated


def test_best_follows_the_direction_of_the_monitored_metric(sink):
    logger, buf = sink
    progress = EpochProgress("log", interval_s=0, clock=FakeClock(), logger=logger)
    progress.start_phase("p", 3, "val/r2", direction="max")
    for epoch, r2 in enumerate([0.5, 0.9, 0.7]):
        progress.epoch(epoch, {"train/loss": 1.0, "val/r2": r2, "lr": 1e-3})
    progress.end_phase()
    assert "val/r2=0.7 (best 0.9, 1 epoch ago)" in buf.getvalue().splitlines()[-1]


def test_pernn_progress_off_writes_nothing(monkeypatch, sink, capsys):
    monkeypatch.setenv("PERNN_PROGRESS", "off")
    logger, buf = sink
    clock = FakeClock()
    with EpochProgress(interval_s=0, clock=clock, logger=logger) as progress:
        run_phase(progress, clock, 5, 1)
    with TrialProgress(3, interval_s=0, logger=logger) as trials:
        trials.report(1, 0.5, 0)
    assert buf.getvalue() == "" and capsys.readouterr().err == ""


def test_resolve_mode_and_interval(monkeypatch):
    monkeypatch.delenv("PERNN_PROGRESS", raising=False)
    monkeypatch.delenv("PERNN_PROGRESS_INTERVAL", raising=False)
    assert resolve_mode(stream=io.StringIO()) == "log"  # a redirected stderr
    assert resolve_mode(stream=FakeTTY()) == "bar"
    monkeypatch.setenv("PERNN_PROGRESS", "LOG")
    assert resolve_mode(stream=FakeTTY()) == "log"
    monkeypatch.setenv("PERNN_PROGRESS", "auto")
    assert resolve_mode(stream=FakeTTY()) == "bar"
    assert resolve_mode("off", stream=FakeTTY()) == "off"  # an explicit mode wins
    monkeypatch.setenv("PERNN_PROGRESS", "quiet")
    with pytest.raises(ConfigError, match=r"\$PERNN_PROGRESS is 'quiet'; expected one of auto"):
        resolve_mode()
    assert resolve_interval() == 30.0
    monkeypatch.setenv("PERNN_PROGRESS_INTERVAL", "120")
    assert resolve_interval() == 120.0 and resolve_interval(5) == 5.0
    monkeypatch.setenv("PERNN_PROGRESS_INTERVAL", "soon")
    with pytest.raises(ConfigError, match="PERNN_PROGRESS_INTERVAL"):
        resolve_interval()


def test_bar_mode_shows_the_metrics_and_restores_console_logging():
    stream = FakeTTY()
    console = logging.StreamHandler()  # stderr: a console handler, redirected while bars show
    root = logging.getLogger()
    root.addHandler(console)
    try:
        clock = FakeClock()
        with EpochProgress("bar", stream=stream, clock=clock) as progress:
            progress.start_phase("warm", 4, "val/mae")
            assert console not in root.handlers
            progress.epoch(0, {"train/loss": 0.25, "val/mae": 1.5, "lr": 1e-3})
            progress.end_phase()
        assert console in root.handlers
    finally:
        root.removeHandler(console)
    out = stream.getvalue()
    assert "warm" in out and "loss=0.25 val/mae=1.5 best=1.5 lr=0.001" in out


def test_trial_progress_is_an_optuna_callback(sink):
    logger, buf = sink
    clock = FakeClock()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    values = iter([3.0, 1.0, 2.0, 0.5, 4.0])

    def objective(trial):
        trial.suggest_float("x", 0, 1)
        clock.t += 20
        return next(values)

    with TrialProgress(
        5, label="toy", metric="val/mae", interval_s=30, clock=clock, logger=logger
    ) as progress:
        study.optimize(objective, n_trials=5, callbacks=[progress])
    lines = buf.getvalue().splitlines()
    assert "\r" not in buf.getvalue()
    # first (t=20), t=60 (>= 30 s later), the last (t=100); not t=40, t=80
    assert [line.split(";")[0] for line in lines] == [
        "toy: 1/5 trials finished",
        "toy: 3/5 trials finished",
        "toy: 5/5 trials finished",
    ]
    assert lines[0] == (
        "toy: 1/5 trials finished; trial 0 COMPLETE 3; best val/mae=3 (trial 0) "
        "[00:20 elapsed, ~01:20 left]"
    )
    assert "trial 4 COMPLETE 4; best val/mae=0.5 (trial 3)" in lines[-1]


def test_training_inside_a_logging_study_logs_only_at_the_bounded_rate(sink):
    logger, buf = sink
    clock = FakeClock()
    with TrialProgress(10, label="toy", interval_s=30, clock=clock, logger=logger):
        with EpochProgress("log", interval_s=30, clock=clock, logger=logger) as quick:
            run_phase(quick, clock, 5, 1, stop_after=3, stopped_by="early_stopping")
            run_phase(quick, clock, 5, 1)
        assert buf.getvalue() == ""  # an 8 s trial: its trial line is enough
        with EpochProgress("log", interval_s=30, clock=clock, logger=logger) as slow:
            run_phase(slow, clock, 100, 1)
        assert epochs_logged(buf.getvalue()) == [30, 60, 90]
    with EpochProgress("log", interval_s=30, clock=clock, logger=logger) as alone:
        run_phase(alone, clock, 5, 1)  # the study is closed: first and last again
    assert epochs_logged(buf.getvalue()) == [30, 60, 90, 1, 5]


class Tiny(nn.Module):
    """A small regression net with dropout: any extra draw from torch's RNG would show."""

    def __init__(self) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.Linear(3, 16), nn.Tanh(), nn.Dropout(0.2), nn.Linear(16, 1))

    def forward(self, batch):
        return {"y": self.net(batch["x"])}


def tiny_data(n, seed):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(n, 3, generator=g)
    return {"x": x, "y": x @ torch.tensor([[1.0], [-2.0], [0.5]]) + 0.1 * x[:, :1] ** 2}


def train_tiny(progress):
    train, val = tiny_data(200, 0), tiny_data(50, 1)
    cfg = TrainConfig(
        phases=(
            PhaseConfig("warm", 3, {"y": 1.0}, lr=1e-2),
            PhaseConfig(
                "full",
                6,
                {"y": 1.0},
                early_stopping=EarlyStoppingConfig(monitor="val/y_mae", patience=3),
            ),
        ),
        batch_size=32,
    )
    torch.manual_seed(7)
    model = Tiny()
    result = fit(model, train, val, cfg, {"y": 1.0}, seed=0, output="y", progress=progress)
    return result, model.state_dict()


def test_fit_with_progress_is_identical_to_fit_without(sink):
    logger, buf = sink
    plain, plain_state = train_tiny(False)
    shown = [
        train_tiny(EpochProgress("log", interval_s=0, clock=FakeClock(), logger=logger)),
        train_tiny(EpochProgress("bar", stream=FakeTTY())),
        train_tiny(True),
    ]
    drop = ("train_seconds",)
    for result, state in shown:
        assert [{k: v for k, v in r.items() if k not in drop} for r in result.history] == [
            {k: v for k, v in r.items() if k not in drop} for r in plain.history
        ]
        assert state.keys() == plain_state.keys()
        assert all(torch.equal(state[k], plain_state[k]) for k in state)
    assert [p.epochs_run for p in plain.phases] == [3, 6]
    lines = buf.getvalue().splitlines()
    assert len(lines) == 9 and lines[0].startswith("warm: epoch 1/3 train/loss=")
    assert lines[-1].startswith("full: epoch 6/6 train/loss=")
