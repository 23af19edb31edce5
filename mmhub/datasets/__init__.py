"""mmhub datasets: LeRobot v3.0 datasets with mmhub's per-episode metadata, written crash-safely.

One job per module, imports pointing one way (format <- validation <- card <- hub <- loading;
format <- recorder):
- `format`: paths and mmhub's own metadata readers, what an interrupted write leaves;
- `recorder`: crash-safe episode writing through LeRobot's own writer (staged, swapped in whole);
- `validation`: `mmhub info` / `mmhub validate`, and the same checks for the loaders;
- `card`: the dataset card from `dataset_cards/<suite>.md`;
- `hub`: publish, pull, and resolving a path or an ORG/NAME repo id;
- `loading`: stock LeRobot access, episode splits, and the fast in-memory windowed path.
"""

from mmhub.datasets.format import DatasetError, read_episode_info, read_suite_info
from mmhub.datasets.hub import resolve_dataset
from mmhub.datasets.loading import (
    FrameTable,
    WindowedDataset,
    iterate_batches,
    open_lerobot,
    select_episodes,
    split_episodes,
)

__all__ = [
    "DatasetError",
    "FrameTable",
    "WindowedDataset",
    "iterate_batches",
    "open_lerobot",
    "read_episode_info",
    "read_suite_info",
    "resolve_dataset",
    "select_episodes",
    "split_episodes",
]
