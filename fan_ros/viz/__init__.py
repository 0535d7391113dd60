"""Pictures of recorded bags: a rollout's joint plot (PNG, matplotlib) and a camera's video (GIF, Pillow).

Both read only MCAP bags (any the nodes record), so they work on a robot's recordings as on the simulator's:
`fan_ros bag plot BAG... -o out.png`, `fan_ros bag video BAG... --camera cam_front -o out.gif`.
"""

from .plot import JointPlot, plot_rollout
from .video import VideoReport, write_video

__all__ = ["JointPlot", "plot_rollout", "VideoReport", "write_video"]
