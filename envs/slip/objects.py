"""The slip suite's objects and each one's calibrated loosening.

Objects 1-8 are the research's table (mass, radius and deformability of its Table 2.1); 1 and 2 are
its training objects, and every evaluation runs on these eight. Objects 9 and 10 are ours, training
objects beyond the table: a light soft one and a firm heavy one, so that training spans the
softness and squeeze of the unseen objects (with only 1 and 2, the soft unseen objects read 5-7
degrees ahead of their true angle and the firm ones behind).

Every object is held across two ridges 2 x its radius apart, with its centre of mass above the grip,
so gravity turns it about the grip axis once the grip is loose enough. The loosening (how many
gripper units to open after a full grasp) is measured by the grid search of
`mmhub.envs.slip.env.calibrate_loosening` and stored in `calibration.json` (`python
scripts/calibrate_slip.py` rewrites it).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

CALIBRATION_FILE = Path(__file__).with_name("calibration.json")


@dataclass(frozen=True)
class SlipObject:
    index: int  # 1..8 the research's numbering, 9 and 10 ours
    name: str
    mass_g: float
    radius_cm: float
    deformable: bool
    rgba: tuple[float, float, float, float]

    @property
    def mass(self) -> float:
        return self.mass_g / 1000

    @property
    def radius(self) -> float:
        return self.radius_cm / 100


OBJECTS = (
    SlipObject(1, "soft box", 519, 4.6, True, (0.85, 0.35, 0.25, 1)),
    SlipObject(2, "slim rod", 99, 1.6, False, (0.25, 0.55, 0.85, 1)),
    SlipObject(3, "wide tube", 174, 3.2, False, (0.9, 0.75, 0.2, 1)),
    SlipObject(4, "foam bar", 119, 2.0, True, (0.6, 0.3, 0.7, 1)),
    SlipObject(5, "marker", 124, 2.2, False, (0.2, 0.7, 0.4, 1)),
    SlipObject(6, "sponge roll", 121, 3.8, True, (0.95, 0.55, 0.7, 1)),
    SlipObject(7, "heavy pen", 194, 2.1, False, (0.4, 0.4, 0.45, 1)),
    SlipObject(8, "bottle", 104, 2.5, False, (0.3, 0.75, 0.8, 1)),
    SlipObject(9, "light sponge", 150, 3.0, True, (0.9, 0.6, 0.3, 1)),
    SlipObject(10, "firm rod", 250, 2.8, False, (0.3, 0.3, 0.6, 1)),
)
TRAINING_OBJECTS = (1, 2)  # the research's "Training A" and "Training B"
EXTRA_TRAINING_OBJECTS = (9, 10)  # ours, for training only
BENCHMARK_OBJECTS = tuple(o.index for o in OBJECTS if o.index not in EXTRA_TRAINING_OBJECTS)


def get_object(index: int | str) -> SlipObject:
    try:
        index = int(index)
    except ValueError:
        raise ValueError(f"slip object must be a number 1..{len(OBJECTS)}, got {index!r}") from None
    if not 1 <= index <= len(OBJECTS):
        raise ValueError(f"slip object must be 1..{len(OBJECTS)}, got {index}")
    return OBJECTS[index - 1]


def read_calibration(path: Path = CALIBRATION_FILE) -> dict[int, int]:
    """Object index -> loosening units, as the last grid search measured them."""
    if not path.exists():
        raise FileNotFoundError(f"{path} is missing: run `python scripts/calibrate_slip.py` to measure it")
    return {int(k): int(v["loosening_units"]) for k, v in json.loads(path.read_text())["objects"].items()}


def loosening(obj: SlipObject) -> int:
    calibration = read_calibration()
    if obj.index not in calibration:
        raise KeyError(f"{CALIBRATION_FILE} has no loosening for object {obj.index}; recalibrate")
    return calibration[obj.index]
