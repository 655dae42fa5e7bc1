"""The training base of the torch estimators: device, threads, seeding, the step loop and its schedules.

Every learned estimator (latent, variational, contrastive, and the learned encoder) fits through these parts, so that
each rule lives once:

* :func:`device_for` turns ``--device`` into a torch device, refusing one torch cannot see with a one-line error;
* :func:`use_threads` sets torch's CPU threads when a preset or ``--threads`` asks (never otherwise);
* :func:`seeded_build` builds the networks from the fit's seed and re-seeds torch, so the initial weights and the
  training draws both start from that seed, whatever the networks drew;
* :class:`StepLoop` runs the steps: the learning-rate schedule (constant or cosine, from each parameter group's
  ``base_lr``), the progress bar, logging every ``log_every`` steps, a non-finite loss refused with the step named,
  a checkpoint every ``checkpoint_every`` steps, an optional wall-clock cap and a hook after every step.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Mapping
from typing import Any, TypeVar

import torch

from empbench.base.errors import EmpbenchError
from empbench.contract.estimator import NullRecorder, Recorder

SCHEDULES = ("constant", "cosine")
T = TypeVar("T")


def device_for(name: str | torch.device) -> torch.device:
    """``cpu`` or ``cuda[:N]`` as a torch device; a CUDA device torch cannot use is refused naming the fix."""
    try:
        device = torch.device(name)
    except (RuntimeError, TypeError) as exc:
        raise EmpbenchError(f"--device {str(name)!r} is not a torch device ({exc}); use cpu or cuda[:N]") from None
    if device.type == "cuda":
        if not torch.cuda.is_available():
            build = "a CPU-only build of torch" if torch.version.cuda is None else "no visible CUDA device"
            raise EmpbenchError(f"--device {str(name)!r}: this machine has {build} (torch {torch.__version__}); "
                                "run with --device cpu, or install torch with CUDA on a machine with a GPU")
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise EmpbenchError(f"--device {str(name)!r}: torch sees {torch.cuda.device_count()} CUDA device(s); "
                                f"use cuda:0 .. cuda:{torch.cuda.device_count() - 1}")
    elif device.type != "cpu":
        raise EmpbenchError(f"--device {str(name)!r}: empbench trains on cpu or cuda[:N]")
    return device


def use_threads(threads: int | None) -> int:
    """``torch.set_num_threads(threads)`` when asked (process-wide, and left so for the evaluation that follows);
    None leaves torch's setting alone. Returns the count in force."""
    if threads is not None:
        torch.set_num_threads(int(threads))
    return torch.get_num_threads()


def seeded_build(seed: int, build: Callable[[], T]) -> T:
    """``build()`` under ``torch.manual_seed(seed)``, then torch re-seeded with ``seed`` for the training draws."""
    torch.manual_seed(seed)
    built = build()
    torch.manual_seed(seed)
    return built


def schedule_factor(schedule: str, step: int, total: int) -> float:
    """The learning-rate factor at ``step`` of ``total``: 1, or a cosine decay from 1 to 0."""
    if schedule == "constant":
        return 1.0
    if schedule == "cosine":
        return 0.5 * (1.0 + math.cos(math.pi * step / total))
    raise ValueError(f"lr_schedule must be one of {SCHEDULES}; got {schedule!r}")


def check_schedule(schedule: str) -> None:
    if schedule not in SCHEDULES:
        raise ValueError(f"lr_schedule must be one of {SCHEDULES}; got {schedule!r}")


class StepLoop:
    """Runs a fit's steps from ``start`` to ``steps`` (see module docstring).

    ``step_fn(step)`` takes one step (``step`` counts the steps taken before it) and returns its terms: a mapping of
    names to floats or 0-d tensors, of which ``loss_key`` is checked for finiteness. Terms are logged as
    ``<prefix>/<name>`` under the recorder's ``train`` timeline every ``log_every`` steps and at the last; ``shown``
    names the terms of the progress bar. ``save(step)`` writes a checkpoint every ``checkpoint_every`` steps (not at
    the last: the estimator saves what it needs after the loop). ``schedule`` sets each optimizer group's ``lr`` to
    ``base_lr`` times :func:`schedule_factor` of ``schedule_steps`` (default ``steps``) before each step."""

    def __init__(self, *, name: str, steps: int, prefix: str, optimizers: Iterable[torch.optim.Optimizer] = (),
                 schedule: str = "constant", schedule_steps: int | None = None, log_every: int = 10,
                 checkpoint_every: int | None = None, save: Callable[[int], None] | None = None,
                 recorder: Recorder | None = None, progress: bool = False, seconds: float | None = None,
                 loss_key: str = "loss", shown: tuple[str, ...] = (), elapsed: float = 0.0,
                 on_step: Callable[[int, Mapping[str, Any]], None] | None = None) -> None:
        check_schedule(schedule)
        self.name, self.steps, self.prefix = name, int(steps), prefix
        self.optimizers = list(optimizers)
        self.schedule, self.schedule_steps = schedule, int(schedule_steps or steps)
        self.log_every, self.checkpoint_every, self.save = log_every, checkpoint_every, save
        self.recorder = recorder or NullRecorder()
        self.progress, self.seconds, self.loss_key, self.shown = progress, seconds, loss_key, shown
        self.on_step = on_step
        self.started = time.perf_counter() - elapsed  # a resumed fit counts the seconds it had already trained

    @property
    def elapsed(self) -> float:
        return time.perf_counter() - self.started

    def run(self, start: int, step_fn: Callable[[int], Mapping[str, Any]]) -> int:
        """Take the steps from ``start``; returns the number of steps done (below ``steps`` only under ``seconds``)."""
        from tqdm.auto import tqdm

        step = int(start)
        with tqdm(total=self.steps, initial=step, desc=self.name, unit="step", disable=not self.progress,
                  leave=False) as bar:
            while step < self.steps and (self.seconds is None or self.elapsed < self.seconds):
                if self.schedule != "constant":
                    factor = schedule_factor(self.schedule, step, self.schedule_steps)
                    for optimizer in self.optimizers:
                        for group in optimizer.param_groups:
                            group["lr"] = group["base_lr"] * factor
                terms = step_fn(step)
                step += 1
                loss = _number(terms[self.loss_key])
                if not math.isfinite(loss):
                    raise FloatingPointError(f"{self.name}: the training loss became {loss} at step {step}")
                bar.update(1)
                if self.on_step is not None:
                    self.on_step(step, terms)
                if step % self.log_every == 0 or step == self.steps:
                    values = {k: _number(v) for k, v in terms.items()}
                    self.recorder.log_scalars(step, {f"{self.prefix}/{k}": v for k, v in values.items()},
                                              prefix="train")
                    bar.set_postfix({k: f"{values[k]:.3g}" for k in self.shown if k in values})
                if (self.save is not None and self.checkpoint_every and step % self.checkpoint_every == 0
                        and step < self.steps):
                    self.save(step)
        return step


def _number(value: Any) -> float:
    return float(value.detach()) if isinstance(value, torch.Tensor) else float(value)


