"""Continual-learning metrics from a score matrix c[i][j] (score on task j after training through task i).

AS  = mean_j c[K][j]
BWT = mean_{j<K} (c[K][j] - c[j][j])
FWT = mean_{j>=2} (c[j][j] - c_ST[j])      (task 1 excluded: nothing precedes it)
Task-order sensitivity = mean |c_K^(order 2)[task] - c_K^(order 1)[task]| over tasks matched by identity.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from .errors import DimensionError, MissingKeyError

__all__ = ["score_matrix", "average_score", "backward_transfer", "forward_transfer", "final_scores", "task_order_sensitivity"]


def score_matrix(scores: Sequence[Sequence[float | None]]) -> np.ndarray:
    """A K x K lower-triangular matrix; entries above the diagonal may be None (not evaluated) and become NaN."""
    rows = [list(r) for r in scores]
    k = len(rows)
    if k == 0 or any(len(r) != k for r in rows):
        raise DimensionError(f"score matrix must be K x K, got row lengths {[len(r) for r in rows]}")
    matrix = np.array([[np.nan if v is None else float(v) for v in r] for r in rows])
    lower = np.tril(np.ones((k, k), dtype=bool))
    if not np.all(np.isfinite(matrix[lower])):
        raise DimensionError("score matrix: every entry on or below the diagonal must be a finite number")
    return matrix


def average_score(scores) -> float:
    c = score_matrix(scores)
    return float(np.mean(c[-1]))


def backward_transfer(scores) -> float:
    c = score_matrix(scores)
    k = c.shape[0]
    if k < 2:
        raise DimensionError("BWT needs at least two tasks")
    return float(np.mean([c[k - 1, j] - c[j, j] for j in range(k - 1)]))


def forward_transfer(scores, single_task: Sequence[float]) -> float:
    c = score_matrix(scores)
    k = c.shape[0]
    if len(single_task) != k:
        raise DimensionError(f"FWT needs {k} single-task references, got {len(single_task)}")
    if k < 2:
        raise DimensionError("FWT needs at least two tasks")
    return float(np.mean([c[j, j] - float(single_task[j]) for j in range(1, k)]))


def final_scores(scores, tasks: Sequence[str]) -> dict[str, float]:
    c = score_matrix(scores)
    if len(tasks) != c.shape[0]:
        raise DimensionError(f"{len(tasks)} task names for a {c.shape[0]} x {c.shape[0]} score matrix")
    return {t: float(v) for t, v in zip(tasks, c[-1])}


def task_order_sensitivity(first: Mapping[str, float], second: Mapping[str, float]) -> tuple[float, dict[str, float]]:
    """Mean absolute and per-task signed (second - first) final-score differences, matched by task identity."""
    if set(first) != set(second):
        raise MissingKeyError(f"task-order sensitivity needs the same tasks in both orders: {sorted(set(first) ^ set(second))} differ")
    if not first:
        raise DimensionError("task-order sensitivity needs at least one task")
    signed = {t: float(second[t]) - float(first[t]) for t in first}
    return float(np.mean([abs(v) for v in signed.values()])), signed
