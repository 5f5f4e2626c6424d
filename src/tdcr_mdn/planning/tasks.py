"""Planning tasks: a start and a goal configuration of tendon displacements.

A task set is either generated (seeded) so that the planner has real work -- start and
goal are valid and the straight-line motion between them is not -- or read from a file:

JSON
    a list of ``{"name": ..., "start": [T numbers], "goal": [T numbers]}`` objects, or
    ``{"tasks": [...]}`` with that list (``name`` optional: ``task<row>``).
CSV
    a header ``name,start_0,...,start_<T-1>,goal_0,...,goal_<T-1>`` and one row per task.

:func:`make_tasks` does either for a plan (:class:`TaskSetConfig`). Displacements are in
metres. Every problem (a missing value, a wrong count, a value outside the robot's limits,
an invalid start or goal) raises a ValueError naming the file, the row and the task.
"""

from __future__ import annotations

import csv
import json
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from io import StringIO
from pathlib import Path
from typing import Any

import numpy as np

from tdcr_mdn.config import build, path_name
from tdcr_mdn.io import decode_text
from tdcr_mdn.planning.prm import ConfigurationValidity


@dataclass(frozen=True)
class Task:
    """One planning task. ``start``, ``goal``: ``[T]`` tendon displacements, m."""

    name: str
    start: np.ndarray
    goal: np.ndarray

    def __post_init__(self) -> None:
        # the name becomes the task's record, cache and figure file names
        path_name("task name", self.name)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "start": self.start.tolist(), "goal": self.goal.tolist()}

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> Task:
        return cls(
            name=str(values["name"]),
            start=np.asarray(values["start"], dtype=np.float64),
            goal=np.asarray(values["goal"], dtype=np.float64),
        )


def _limits(lower: Any, upper: Any) -> tuple[np.ndarray, np.ndarray]:
    lo = np.asarray(lower, dtype=np.float64).reshape(-1)
    hi = np.asarray(upper, dtype=np.float64).reshape(-1)
    if lo.shape != hi.shape or not (lo < hi).all():
        raise ValueError(
            f"displacement limits lower={lo.tolist()} upper={hi.tolist()}: need lower < upper"
        )
    return lo, hi


def generate_tasks(
    validity: ConfigurationValidity,
    lower: Any,
    upper: Any,
    *,
    n_tasks: int,
    seed: int = 0,
    feasible: Callable[[np.ndarray], Any] | None = None,
    min_separation: float = 0.0,
    batch_size: int = 256,
    max_samples: int = 20_000,
    max_pairs: int = 2_000,
    prefix: str = "task",
) -> list[Task]:
    """Seeded tasks whose start and goal are valid and whose straight-line motion is not.

    Configurations are drawn uniformly in ``[lower, upper]``; those that are valid (and
    ``feasible``, when given) form a pool, and pairs from the pool are kept when they are
    at least ``min_separation`` apart and ``validity.motion_valid(start, goal)`` is False.

    Args:
        validity: the planning rule (e.g. :class:`~tdcr_mdn.planning.MixtureValidity`).
        lower, upper: ``[T]`` displacement limits, m.
        n_tasks: tasks to make.
        seed: seeds every draw; same seed, same tasks.
        feasible: optional ``d [B, T] -> bool [B]`` extra test of a configuration (e.g. the
            robot reaches it within its tension limit).
        min_separation: least distance between start and goal, m of displacement.
        batch_size: configurations drawn per round.
        max_samples: most configurations drawn for the pool.
        max_pairs: most start/goal pairs tried.
        prefix: task names are ``<prefix><index:03d>``.

    Returns:
        ``n_tasks`` tasks.

    Raises:
        ValueError: bad arguments, or fewer than ``n_tasks`` tasks found within the limits
            on draws (the message says which test failed most).
    """
    lo, hi = _limits(lower, upper)
    if int(n_tasks) < 1:
        raise ValueError(f"tasks.n_tasks={n_tasks}: must be >= 1")
    if not min_separation >= 0:
        raise ValueError(f"tasks.min_separation={min_separation}: must be >= 0 (metres)")
    rng = np.random.default_rng(seed)
    pool = _draw_pool(
        rng,
        validity,
        lo,
        hi,
        size=max(2 * int(n_tasks), 8),
        feasible=feasible,
        batch_size=int(batch_size),
        max_samples=max_samples,
    )
    return _draw_pairs(
        rng,
        pool,
        validity,
        n_tasks=int(n_tasks),
        min_separation=min_separation,
        max_pairs=max_pairs,
        prefix=prefix,
    )


def _draw_pool(
    rng: np.random.Generator,
    validity: ConfigurationValidity,
    lo: np.ndarray,
    hi: np.ndarray,
    *,
    size: int,
    feasible: Callable[[np.ndarray], Any] | None,
    batch_size: int,
    max_samples: int,
) -> np.ndarray:
    """At least ``size`` valid (and feasible) uniform configurations ``[P, T]`` m, or as
    many as ``max_samples`` draws give; ValueError when fewer than two."""
    pool: list[np.ndarray] = []
    drawn = n_valid = 0
    while len(pool) < size and drawn < max_samples:
        d = rng.uniform(lo, hi, (batch_size, lo.size))
        drawn += len(d)
        ok = np.asarray(validity.states_valid(d), dtype=bool)
        n_valid += int(ok.sum())
        d = d[ok]
        if feasible is not None and len(d):
            d = d[np.asarray(feasible(d), dtype=bool).reshape(len(d))]
        pool.extend(d)
    if len(pool) < 2:
        raise ValueError(
            f"tasks: only {len(pool)} usable configurations in {drawn} draws "
            f"({n_valid} valid under the planning rule"
            + ("; the rest failed the feasibility test" if feasible is not None else "")
            + "): the environment leaves too little free space for the robot"
        )
    return np.asarray(pool)


def _draw_pairs(
    rng: np.random.Generator,
    pool: np.ndarray,
    validity: ConfigurationValidity,
    *,
    n_tasks: int,
    min_separation: float,
    max_pairs: int,
    prefix: str,
) -> list[Task]:
    """``n_tasks`` start/goal pairs of ``pool`` that are far enough apart and whose
    straight-line motion is not valid; ValueError when ``max_pairs`` tries find fewer."""
    tasks: list[Task] = []
    tried = too_close = straight_free = 0
    while len(tasks) < n_tasks and tried < max_pairs:
        i, j = rng.choice(len(pool), size=2, replace=False)
        tried += 1
        start, goal = pool[i], pool[j]
        if np.linalg.norm(goal - start) < min_separation:
            too_close += 1
            continue
        if validity.motion_valid(start, goal):
            straight_free += 1
            continue
        tasks.append(Task(f"{prefix}{len(tasks):03d}", start.copy(), goal.copy()))
    if len(tasks) < n_tasks:
        raise ValueError(
            f"tasks: found {len(tasks)} of tasks.n_tasks={n_tasks} tasks in {tried} pairs from "
            f"{len(pool)} valid configurations ({straight_free} pairs had a free straight "
            f"line, {too_close} were closer than tasks.min_separation={min_separation} m); "
            "use fewer tasks, a smaller separation or an environment with more obstacles"
        )
    return tasks


@dataclass
class TaskSetConfig:
    """Where a plan's tasks come from (``tasks:`` of ``conf/plan.yaml``; registered as the
    structured config ``schema/tasks``).

    Attributes:
        file: a JSON or CSV task file (see the module docstring); None: generate.
        n_tasks: tasks to generate.
        seed: seeds the generation.
        min_separation: least distance between a generated start and goal, m of
            displacement.

    Starts and goals, generated or read, must pass the planning rule's endpoint test
    (``endpoints_valid``: the robot rests there, so its body keeps a clearance larger than
    the hysteresis spread) where the rule has one.
    """

    file: str | None = None
    n_tasks: int = 6
    seed: int = 0
    min_separation: float = 0.0


def make_tasks(
    settings: TaskSetConfig | Mapping[str, Any],
    validity: ConfigurationValidity,
    lower: Any,
    upper: Any,
    *,
    n_tendons: int,
) -> list[Task]:
    """The task set of a plan: read from ``settings.file`` (and checked) or generated.

    Args:
        settings: :class:`TaskSetConfig` (or the ``tasks:`` block).
        validity, lower, upper: the planning rule and the ``[T]`` displacement limits, m.
        n_tendons: the robot's tendon count (the task file's columns).
    """
    settings = build(TaskSetConfig, settings, field="tasks")
    if settings.file is not None:
        tasks = load_tasks(settings.file, n_tendons)
        check_tasks(tasks, validity, lower, upper, source=f"tasks file {settings.file}")
        return tasks
    feasible = getattr(validity, "endpoints_valid", None)
    return generate_tasks(
        validity,
        lower,
        upper,
        n_tasks=settings.n_tasks,
        seed=settings.seed,
        feasible=feasible,
        min_separation=settings.min_separation,
    )


def check_tasks(
    tasks: Sequence[Task],
    validity: ConfigurationValidity,
    lower: Any,
    upper: Any,
    *,
    source: str = "tasks",
) -> None:
    """Raise ValueError naming the task when a start or goal is outside the limits or invalid."""
    lo, hi = _limits(lower, upper)
    names = [t.name for t in tasks]
    duplicate = sorted({n for n in names if names.count(n) > 1})
    if duplicate:
        raise ValueError(f"{source}: task names must be unique, repeated: {duplicate}")
    for task in tasks:
        for which in ("start", "goal"):
            d = np.asarray(getattr(task, which), dtype=np.float64)
            if d.shape != lo.shape or not np.isfinite(d).all():
                raise ValueError(
                    f"{source}: task {task.name!r}: {which}={d.tolist()} must be {lo.size} "
                    "finite displacements (m)"
                )
            out = np.flatnonzero((d < lo) | (d > hi))
            if out.size:
                k = int(out[0])
                raise ValueError(
                    f"{source}: task {task.name!r}: {which}[{k}]={float(d[k])!r} m is outside "
                    f"the displacement limits [{float(lo[k])!r}, {float(hi[k])!r}] m of tendon {k}"
                )
        test = getattr(validity, "endpoints_valid", validity.states_valid)
        ok = np.asarray(test(np.stack([task.start, task.goal])), dtype=bool)
        for which, valid in zip(("start", "goal"), ok, strict=True):
            if not valid:
                raise ValueError(
                    f"{source}: task {task.name!r}: the {which} configuration "
                    f"{getattr(task, which).tolist()} is not valid under the planning rule "
                    "(outside the training support, over the tension limit, or the nominal "
                    "body or a mixture mean too near the surface: an endpoint's body must "
                    "keep more than the hysteresis spread)"
                )


def _numbers(where: str, field: str, values: Any, n: int) -> np.ndarray:
    if isinstance(values, str) or not isinstance(values, Sequence):
        raise ValueError(f"{where}: {field} must be a list of {n} numbers, got {values!r}")
    if len(values) != n:
        raise ValueError(
            f"{where}: {field} has {len(values)} values, expected {n} (one per tendon)"
        )
    out = np.empty(n)
    for k, v in enumerate(values):
        try:
            out[k] = float(v)
        except (TypeError, ValueError):
            raise ValueError(f"{where}: {field}[{k}]={v!r} is not a number") from None
    if not np.isfinite(out).all():
        raise ValueError(f"{where}: {field}={out.tolist()} must be finite")
    return out


def _checked_name(where: str, name: str) -> None:
    try:
        path_name("name", name)
    except ValueError as err:
        raise ValueError(f"{where}: {err}") from None


def load_tasks(path: str | os.PathLike[str], n_tendons: int) -> list[Task]:
    """Read tasks from a JSON or CSV file (see the module docstring).

    Raises:
        FileNotFoundError: no such file.
        ValueError: unknown suffix, unreadable content, a bad row (named), no tasks.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"tasks.file={path}: no such file")
    suffix = path.suffix.lower()
    tasks: list[Task] = []
    if suffix == ".json":
        try:
            content = json.loads(decode_text(path.read_bytes(), f"tasks file {path}"))
        except json.JSONDecodeError as err:
            raise ValueError(f"tasks file {path}: not valid JSON ({err})") from None
        rows = content.get("tasks") if isinstance(content, dict) else content
        if not isinstance(rows, list):
            raise ValueError(
                f"tasks file {path}: expected a list of tasks or {{'tasks': [...]}}, "
                f"got {type(content).__name__}"
            )
        for i, row in enumerate(rows):
            where = f"tasks file {path}, task {i}"
            if not isinstance(row, dict):
                raise ValueError(f"{where}: expected an object with start and goal, got {row!r}")
            name = str(row.get("name", f"task{i:03d}"))
            where += f" ({name!r})"
            _checked_name(where, name)
            unknown = set(row) - {"name", "start", "goal"}
            if unknown:
                raise ValueError(
                    f"{where}: unknown keys {sorted(unknown)}; allowed name, start, goal"
                )
            for key in ("start", "goal"):
                if key not in row:
                    raise ValueError(f"{where}: missing {key!r}")
            tasks.append(
                Task(
                    name,
                    _numbers(where, "start", row["start"], n_tendons),
                    _numbers(where, "goal", row["goal"], n_tendons),
                )
            )
    elif suffix == ".csv":
        starts = [f"start_{k}" for k in range(n_tendons)]
        goals = [f"goal_{k}" for k in range(n_tendons)]
        reader = csv.DictReader(
            StringIO(decode_text(path.read_bytes(), f"tasks file {path}"), newline="")
        )
        header = reader.fieldnames or []
        missing = [c for c in [*starts, *goals] if c not in header]
        if missing:
            raise ValueError(
                f"tasks file {path}: header lacks columns {missing}; expected "
                f"name,{','.join(starts)},{','.join(goals)}"
            )
        for i, row in enumerate(reader):
            line = i + 2  # 1-based, after the header
            name = (row.get("name") or "").strip() or f"task{i:03d}"
            where = f"tasks file {path}, row {line} ({name!r})"
            _checked_name(where, name)
            if None in row:
                raise ValueError(f"{where}: more values than header columns")
            tasks.append(
                Task(
                    name,
                    _numbers(where, "start", [row[c] for c in starts], n_tendons),
                    _numbers(where, "goal", [row[c] for c in goals], n_tendons),
                )
            )
    else:
        raise ValueError(f"tasks.file={path}: unknown format {suffix!r}; use .json or .csv")
    if not tasks:
        raise ValueError(f"tasks file {path}: contains no tasks")
    return tasks
