"""The slip suite's grid search, per object: the smallest gripper opening (0..15 units after a full
grasp) at which the object slips past 90 degrees within 7 s, as the research calibrated its objects.

    python scripts/calibrate_slip.py            # all eight objects -> envs/slip/calibration.json
    python scripts/calibrate_slip.py --objects 2 --out /tmp/cal.json
    python scripts/calibrate_slip.py --smoke --out /tmp/cal.json   # object 1 only; never the suite's file
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

SMOKE_OBJECTS = [1]  # the loosest calibration (8 units), so the shortest search


def _search(index: int) -> tuple[int, int | None, list, float]:
    from mmhub.envs.slip.env import calibrate_loosening
    from mmhub.envs.slip.objects import get_object

    start = time.time()
    units, trials = calibrate_loosening(get_object(index))
    return index, units, trials, time.time() - start


def main() -> None:
    from mmhub.envs.slip.objects import CALIBRATION_FILE, OBJECTS, get_object
    from tqdm import tqdm

    from mmhub.parallel import ordered_map

    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--objects", type=int, nargs="*", default=[o.index for o in OBJECTS])
    parser.add_argument(
        "--out", type=Path, default=None, help=f"default {CALIBRATION_FILE}; --smoke: a temp dir's file"
    )
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--smoke", action="store_true", help="object 1 only, written to --out or a temp dir")
    args = parser.parse_args()
    if args.smoke:
        args.objects = SMOKE_OBJECTS
        args.out = args.out or Path(tempfile.mkdtemp(prefix="mmhub-calibration-")) / CALIBRATION_FILE.name
        if args.out.resolve() == CALIBRATION_FILE.resolve():
            raise SystemExit(f"--smoke does not write the suite's calibration {CALIBRATION_FILE}")
    out = args.out or CALIBRATION_FILE
    results = {}
    searches = ordered_map(_search, args.objects, args.workers)
    for index, units, trials, seconds in tqdm(
        searches, total=len(args.objects), desc="grid search", unit="obj"
    ):
        if units is None:
            raise SystemExit(f"object {index} does not slip past 90 degrees within 7 s at 0..15 units")
        obj = get_object(index)
        results[str(index)] = {"name": obj.name, "loosening_units": units, "trials": trials}
        print(f"object {index} ({obj.name}, {obj.mass_g:.0f} g): {units} units ({seconds:.0f} s)")
    payload = json.loads(out.read_text()) if out.exists() else {"objects": {}}
    payload["objects"].update(results)
    payload["objects"] = dict(sorted(payload["objects"].items(), key=lambda kv: int(kv[0])))
    payload["criterion"] = "smallest opening after a full grasp at which the object passes 90 deg within 7 s"
    out.write_text(json.dumps(payload, indent=1) + "\n")
    print(f"calibration written to {out}")


if __name__ == "__main__":
    main()
