"""Progress of long runs: training epochs phase by phase, and the trials of a tuning study.

What you see depends on where stderr goes:

- **a terminal**: a tqdm bar per training phase (train loss, the monitored validation metric,
  its best so far and the learning rate after the bar) and one for a study's trials (finished
  of the budget, the best value so far). Console log lines print above the bars while any is
  open;
- **anything else** (CI, ``dvc repro`` output redirected to a file, pytest): plain
  ``logging`` lines from the ``pernn.progress`` logger, never a carriage return. A phase
  logs its first and last epoch and in between at most one line every
  ``$PERNN_PROGRESS_INTERVAL`` seconds (default 30); a study logs its first and last trial and
  the same bounded rate in between, and the training inside its trials only the bounded rate.

``$PERNN_PROGRESS`` overrides the choice: ``auto`` (the default: a bar on a terminal, log
lines otherwise), ``bar``, ``log`` or ``off`` (nothing). Training passes this through
``fit(progress=...)``; the reporters only read the metrics they are given, never an RNG or a
model, so a run with progress is bit-identical to one without.

Epochs and trials are counted from 1 here (``epoch 3/50`` is the third epoch of fifty).
"""

from __future__ import annotations

import logging
import math
import os
import sys
import time
from collections.abc import Callable, Mapping
from types import TracebackType
from typing import IO, TYPE_CHECKING, ClassVar, Literal, cast

from tqdm import tqdm

from pernn.errors import ConfigError

if TYPE_CHECKING:
    import optuna
    from optuna.trial import FrozenTrial

log = logging.getLogger(__name__)

ENV_MODE = "PERNN_PROGRESS"
ENV_INTERVAL = "PERNN_PROGRESS_INTERVAL"
DEFAULT_INTERVAL_S = 30.0
MODES = ("auto", "bar", "log", "off")
Mode = Literal["bar", "log", "off"]
Clock = Callable[[], float]


def resolve_mode(mode: str | None = None, stream: IO[str] | None = None) -> Mode:
    """The display: ``mode`` if given, else ``$PERNN_PROGRESS``, else ``auto``, which is
    ``bar`` when ``stream`` (default stderr) is a terminal and ``log`` otherwise.

    >>> resolve_mode("log"), resolve_mode("off")
    ('log', 'off')
    >>> import io
    >>> resolve_mode("auto", io.StringIO())
    'log'
    """
    raw = mode if mode is not None else os.environ.get(ENV_MODE, "")
    choice = raw.strip().lower() or "auto"
    if choice not in MODES:
        source = "progress mode" if mode is not None else f"${ENV_MODE}"
        raise ConfigError(f"{source} is {raw!r}; expected one of {', '.join(MODES)}")
    if choice != "auto":
        return cast(Mode, choice)
    stream = stream if stream is not None else sys.stderr
    isatty = getattr(stream, "isatty", None)
    return "bar" if isatty is not None and isatty() else "log"


def resolve_interval(interval_s: float | None = None) -> float:
    """Seconds between two log lines: ``interval_s``, else ``$PERNN_PROGRESS_INTERVAL``, else
    30.

    >>> resolve_interval(5)
    5.0
    """
    if interval_s is None:
        raw = os.environ.get(ENV_INTERVAL, "").strip()
        if not raw:
            return DEFAULT_INTERVAL_S
        try:
            interval_s = float(raw)
        except ValueError:
            raise ConfigError(
                f"${ENV_INTERVAL} is {raw!r}; expected a number of seconds"
            ) from None
    if not interval_s >= 0:
        raise ConfigError(f"progress interval is {interval_s!r}; expected seconds >= 0")
    return float(interval_s)


class RateLimit:
    """Lets a line through when forced or when ``interval_s`` passed since the last one.

    >>> now = [0.0]
    >>> gate = RateLimit(30.0, lambda: now[0])
    >>> gate(), gate(), gate(force=True)
    (True, False, True)
    >>> now[0] = 29.9; gate()
    False
    >>> now[0] = 30.0; gate()
    True
    """

    def __init__(self, interval_s: float, clock: Clock) -> None:
        self.interval_s, self.clock = interval_s, clock
        self.last = -math.inf

    def __call__(self, force: bool = False) -> bool:
        now = self.clock()
        if force or now - self.last >= self.interval_s:
            self.last = now
            return True
        return False


class _TqdmHandler(logging.Handler):
    """A console handler's stand-in while bars are open: the same format, level and filters,
    written through ``tqdm.write`` so the line lands above the bars instead of through them."""

    def __init__(self, inner: logging.StreamHandler[IO[str]]) -> None:
        super().__init__(inner.level)
        self.inner = inner
        self.filters = list(inner.filters)

    def emit(self, record: logging.LogRecord) -> None:
        try:
            tqdm.write(self.inner.format(record), file=self.inner.stream)
        except Exception:
            self.handleError(record)


def _is_console(h: logging.Handler) -> bool:
    return (
        isinstance(h, logging.StreamHandler)
        and not isinstance(h, logging.FileHandler)
        and h.stream in (sys.stdout, sys.stderr)
    )


class _Bars:
    """The tqdm bars open in this process (nested bars stack below one another)."""

    def __init__(self) -> None:
        self.open_count = 0
        self.swapped: dict[int, logging.Handler] = {}

    def open(self, **kwargs: object) -> tqdm:
        if self.open_count == 0:
            self._redirect()
        self.open_count += 1
        try:
            return tqdm(**kwargs)
        except BaseException:
            self._release()
            raise

    def close(self, bar: tqdm) -> None:
        try:
            bar.close()
        finally:
            self._release()

    def _release(self) -> None:
        self.open_count -= 1
        if self.open_count == 0:
            self._restore()

    def _redirect(self) -> None:
        root = logging.getLogger()
        handlers: list[logging.Handler] = []
        for h in root.handlers:
            if _is_console(h):
                assert isinstance(h, logging.StreamHandler)
                stand_in = _TqdmHandler(h)
                self.swapped[id(stand_in)] = h
                h = stand_in
            handlers.append(h)
        root.handlers = handlers

    def _restore(self) -> None:
        root = logging.getLogger()
        root.handlers = [self.swapped.get(id(h), h) for h in root.handlers]
        self.swapped.clear()


_BARS = _Bars()


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.4g}"


def _ago(epochs: int) -> str:
    """How long ago the best epoch was (early stopping's patience counts these)."""
    if epochs <= 0:
        return ", this epoch"
    return f", {epochs} epoch{'s' if epochs != 1 else ''} ago"


def _clock_text(elapsed: float, left: float | None, bound: str) -> str:
    text = f"{tqdm.format_interval(elapsed)} elapsed"
    if left is not None and math.isfinite(left) and left > 0:
        text += f", {bound}{tqdm.format_interval(left)} left"
    return f"[{text}]"


class _Display:
    """One bar or one rate-limited stream of log lines (or nothing)."""

    def __init__(
        self,
        mode: str | None,
        interval_s: float | None,
        clock: Clock,
        stream: IO[str] | None,
        logger: logging.Logger | None,
    ) -> None:
        self.mode = resolve_mode(mode, stream)
        self.stream = stream
        self.clock = clock
        self.gate = RateLimit(resolve_interval(interval_s), clock)
        self.logger = logger or log

    def bar(self, **kwargs: object) -> tqdm:
        return _BARS.open(
            file=self.stream if self.stream is not None else sys.stderr,
            dynamic_ncols=True,
            **kwargs,
        )


class EpochProgress(_Display):
    """Progress of :func:`pernn.train.loop.fit`, one display per phase.

    ``fit`` opens it around its phases (``with progress:``), calls :meth:`start_phase`,
    :meth:`epoch` after every epoch and :meth:`end_phase`; leaving the ``with`` block closes a
    phase still open (an exception, a pruned trial) without a line."""

    def __init__(
        self,
        mode: str | None = None,
        *,
        interval_s: float | None = None,
        clock: Clock = time.monotonic,
        stream: IO[str] | None = None,
        logger: logging.Logger | None = None,
    ) -> None:
        super().__init__(mode, interval_s, clock, stream, logger)
        self._bar: tqdm | None = None
        self._open = False

    def __enter__(self) -> EpochProgress:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._open:
            self._close_bar()
            self._open = False

    def start_phase(
        self, name: str, epochs: int, monitor: str, direction: Literal["min", "max"] = "min"
    ) -> None:
        """A phase of at most ``epochs`` epochs selecting on ``monitor`` (``direction``)."""
        if self._open:
            self.end_phase()
        self.name, self.epochs, self.monitor = name, epochs, monitor
        self.sign = 1.0 if direction == "min" else -1.0
        self.done, self.best, self.best_epoch = 0, math.inf, 0
        self.logged_last = True
        self.last_line = ""
        self.t0 = self.clock()
        self._open = True
        # a trial of a study logging its progress: its line says when the trial ends, so the
        # epochs only log at the bounded rate, counted from the start of the trial's training
        self.in_study = TrialProgress.active_logs > 0
        if self.in_study and self.gate.last == -math.inf:
            self.gate.last = self.t0
        if self.mode == "bar":
            self._bar = self.bar(total=epochs, desc=name, unit="ep", leave=None)

    def epoch(self, epoch: int, metrics: Mapping[str, float]) -> None:
        """Epoch ``epoch`` (0-based, as in the history) of the open phase finished."""
        if not self._open or self.mode == "off":
            return
        self.done = epoch + 1
        value = metrics.get(self.monitor)
        if value is not None and math.isfinite(value) and self.sign * value < self.best:
            self.best, self.best_epoch = self.sign * value, self.done
        loss, lr = metrics.get("train/loss"), metrics.get("lr")
        best = self.sign * self.best if math.isfinite(self.best) else None
        if self._bar is not None:
            self._bar.set_postfix_str(
                f"loss={_fmt(loss)} {self.monitor}={_fmt(value)} best={_fmt(best)} lr={_fmt(lr)}",
                refresh=False,
            )
            self._bar.update(self.done - self._bar.n)
            return
        elapsed = self.clock() - self.t0
        left = (self.epochs - self.done) * elapsed / self.done
        since = _ago(self.done - self.best_epoch) if best is not None else ""
        self.last_line = (
            f"{self.name}: epoch {self.done}/{self.epochs} train/loss={_fmt(loss)} "
            f"{self.monitor}={_fmt(value)} (best {_fmt(best)}{since}) "
            f"lr={_fmt(lr)} {_clock_text(elapsed, left, 'at most ')}"
        )
        first, last = self.done == 1, self.done >= self.epochs
        self.logged_last = self.gate(force=(first or last) and not self.in_study)
        if self.logged_last:
            self.logger.info("%s", self.last_line)

    def end_phase(self, stopped_by: str = "epochs") -> None:
        """The open phase ended (``stopped_by`` as in :class:`~pernn.train.loop.PhaseResult`);
        in log mode its last epoch is logged if it was not already."""
        if not self._open:
            return
        self._open = False
        if self._bar is not None:
            if stopped_by != "epochs" and self._bar.postfix:
                self._bar.set_postfix_str(f"{self._bar.postfix} ({stopped_by})", refresh=False)
            self._close_bar()
        elif self.mode == "log" and self.done and not self.logged_last and not self.in_study:
            self.gate(force=True)
            self.logger.info("%s (%s)", self.last_line, stopped_by)

    def _close_bar(self) -> None:
        if self._bar is not None:
            bar, self._bar = self._bar, None
            _BARS.close(bar)


class TrialProgress(_Display):
    """Progress of a study: an Optuna callback (``study.optimize(..., callbacks=[progress])``)
    showing how many trials finished (COMPLETE or PRUNED, by any worker) of ``total`` and the
    best value so far; :meth:`show` does the same for a coordinator that only watches.

    Use it as a context manager (or call :meth:`close`). While one logs, training in the same
    process logs its epochs at the bounded rate only (no first and last epoch per phase: a
    short trial shows only its trial line)."""

    active_logs: ClassVar[int] = 0  # instances open in log mode

    def __init__(
        self,
        total: int,
        *,
        label: str = "trials",
        metric: str = "value",
        initial: int = 0,
        mode: str | None = None,
        interval_s: float | None = None,
        clock: Clock = time.monotonic,
        stream: IO[str] | None = None,
        logger: logging.Logger | None = None,
    ) -> None:
        super().__init__(mode, interval_s, clock, stream, logger)
        self.total, self.label, self.metric = total, label, metric
        self.initial = self.finished = min(initial, total)
        self.t0 = clock()
        self.calls = 0
        self._bar: tqdm | None = None
        self._counted = self.mode == "log"
        TrialProgress.active_logs += self._counted
        if self.mode == "bar":
            self._bar = self.bar(total=total, initial=self.finished, desc=label, unit="trial")

    def __enter__(self) -> TrialProgress:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        if self._counted:
            TrialProgress.active_logs -= 1
            self._counted = False
        if self._bar is not None:
            bar, self._bar = self._bar, None
            _BARS.close(bar)

    def __call__(self, study: optuna.Study, trial: FrozenTrial) -> None:
        self.show(study, trial)

    def show(self, study: optuna.Study, trial: FrozenTrial | None = None) -> None:
        """Show the study's state; ``trial`` is the one that just finished, if any."""
        if self.mode == "off":
            return
        from optuna.trial import TrialState

        states = (TrialState.COMPLETE, TrialState.PRUNED)
        finished = min(len(study.get_trials(deepcopy=False, states=states)), self.total)
        if trial is None and finished == self.finished:
            return  # a watcher shows changes only
        best_value, best_number = None, None
        complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
        if complete:
            best = study.best_trial
            best_value, best_number = best.value, best.number
        self.report(finished, best_value, best_number, trial)

    def report(
        self,
        finished: int,
        best_value: float | None,
        best_trial: int | None = None,
        trial: FrozenTrial | None = None,
    ) -> None:
        """``finished`` trials of the budget, the best value (of trial ``best_trial``)."""
        if self.mode == "off":
            return
        self.calls += 1
        self.finished = min(finished, self.total)
        best = f"best {self.metric}={_fmt(best_value)}"
        if best_trial is not None:
            best += f" (trial {best_trial})"
        if self._bar is not None:
            self._bar.set_postfix_str(best, refresh=False)
            self._bar.update(self.finished - self._bar.n)
            return
        elapsed = self.clock() - self.t0
        new = self.finished - self.initial
        left = (self.total - self.finished) * elapsed / new if new > 0 else None
        line = f"{self.label}: {self.finished}/{self.total} trials finished"
        if trial is not None:
            value = f" {_fmt(trial.value)}" if trial.value is not None else ""
            line += f"; trial {trial.number} {trial.state.name}{value}"
        line += f"; {best} {_clock_text(elapsed, left, '~')}"
        if self.gate(force=self.calls == 1 or self.finished >= self.total):
            self.logger.info("%s", line)
