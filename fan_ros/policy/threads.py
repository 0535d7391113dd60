"""How many CPU threads torch uses, per role, with one override.

torch's default is one intra-op thread per core. For the small models here that is the wrong choice on a
machine with other work: the threads of one matrix product wait for each other, and one of them waits for a core
that another process holds. Measured on a 2-core machine (bench/thread_policy.py, bench/results/thread_policy.md):
the demo's learner trains at about the same rate on 1 thread as on 2 when idle, and beside one CPU-bound process
2 threads fell to a small fraction of that while 1 thread kept most of it; a policy tick's p99 behaved alike.
So every role takes 1 thread unless told otherwise: `FAN_ROS_TORCH_THREADS=N` in the environment, or a command's
own `--threads`, which wins over both.
"""

from __future__ import annotations

import os

from .errors import PolicyError

__all__ = ["ROLE_THREADS", "THREADS_ENV", "torch_threads"]

#: threads per role: training (`fan_ros train`, the demo), inference (the policy node, `fan_ros serve`, offline
#: evaluation) and study jobs (one process per job, side by side)
ROLE_THREADS = {"training": 1, "inference": 1, "study": 1}
THREADS_ENV = "FAN_ROS_TORCH_THREADS"


def torch_threads(role: str, override: int | None = None) -> int:
    """Set torch's intra-op threads for `role` and return the count: `override` (a command's --threads), else
    $FAN_ROS_TORCH_THREADS, else ROLE_THREADS[role]."""
    if role not in ROLE_THREADS:
        raise PolicyError(f"unknown thread role {role!r}; roles: {sorted(ROLE_THREADS)}")
    n: object = override
    if n is None and os.environ.get(THREADS_ENV, "").strip():
        raw = os.environ[THREADS_ENV].strip()
        try:
            n = int(raw)
        except ValueError:
            raise PolicyError(f"{THREADS_ENV}={raw!r}: must be a whole number of threads (>= 1)") from None
    if n is None:
        n = ROLE_THREADS[role]
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        source = "--threads" if override is not None else THREADS_ENV
        raise PolicyError(f"{source}: must be a whole number of threads (>= 1), got {n!r}")
    import torch

    torch.set_num_threads(n)
    return n
