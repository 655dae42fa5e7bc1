"""Validation of task parameters: each bad value is refused naming the task, the parameter and its range."""

from __future__ import annotations

import math

from empbench.base.errors import EmpbenchError


class ParamError(EmpbenchError):
    """A suite task parameter out of its range; the message names the task and the parameter."""


def check_whole(task: str, name: str, value: object, low: int, high: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ParamError(f"task {task!r}: parameter {name!r} = {value!r} must be a whole number in [{low}, {high}]")


def check_range(task: str, name: str, value: object, low: float, high: float, *, low_open: bool = True) -> None:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    ok = ok and (value > low if low_open else value >= low) and value <= high  # type: ignore[operator]
    if not ok:
        bracket = "(" if low_open else "["
        raise ParamError(f"task {task!r}: parameter {name!r} = {value!r} must be a finite number in "
                         f"{bracket}{low}, {high}]")
