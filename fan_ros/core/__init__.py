"""The FAN core: numpy and the standard library only (no rclpy, torch or pybullet)."""

from .embodiment import Embodiment
from .errors import (
    CalibrationError,
    DegenerateDimensionWarning,
    DimensionError,
    EmbodimentError,
    FanError,
    FingerprintMismatchError,
    MissingKeyError,
    NonFiniteError,
    ProtocolError,
    StatsFileError,
)
from .metrics import average_score, backward_transfer, final_scores, forward_transfer, score_matrix, task_order_sensitivity
from .normalizer import DEFAULT_EPS, QuantileNormalizer
from .protocols import EXPANSION_FACTOR, Episode, Protocol, ProtocolPlanner, StagePlan, stats_from_episodes
from .replay import BatchSourceSampler, ReplayBuffer, buffer_allocation
from .statistics import QUANTILE_LEVELS, KeyStats, StreamingStats, compute_key_stats
from .stats_file import FORMAT, NormStats, fingerprint_of, sha256_file

__all__ = [
    "Embodiment", "CalibrationError", "DegenerateDimensionWarning", "DimensionError", "EmbodimentError", "FanError",
    "FingerprintMismatchError", "MissingKeyError", "NonFiniteError", "ProtocolError", "StatsFileError",
    "average_score", "backward_transfer", "final_scores", "forward_transfer", "score_matrix", "task_order_sensitivity",
    "DEFAULT_EPS", "QuantileNormalizer", "EXPANSION_FACTOR", "Episode", "Protocol", "ProtocolPlanner", "StagePlan",
    "stats_from_episodes", "BatchSourceSampler", "ReplayBuffer", "buffer_allocation", "QUANTILE_LEVELS", "KeyStats",
    "StreamingStats", "compute_key_stats", "FORMAT", "NormStats", "fingerprint_of", "sha256_file",
]
