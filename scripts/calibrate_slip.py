"""The slip suite's grid search, per object: the smallest gripper opening (0..15 units after a full
grasp) at which the object slips past 90 degrees within 7 s, as the research calibrated its objects.

    python scripts/calibrate_slip.py            # all eight objects -> envs/slip_calibration.json
    python scripts/calibrate_slip.py --objects 2 --out /tmp/cal.json
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")


def _search(index: int) -> tuple[int, int | None, list, float]:
    from mmhub.envs.slip.env import calibrate_loosening
    from mmhub.envs.slip.objects import get_object

    start = time.time()
    units, trials = calibrate_loosening(get_object(index))
    return index, units, trials, time.time() - start


def main() -> None:
    from mmhub.envs.slip.objects import CALIBRATION_FILE, OBJECTS, get_object
    from tqdm import tqdm

    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--objects", type=int, nargs="*", default=[o.index for o in OBJECTS])
    parser.add_argument("--out", type=Path, default=CALIBRATION_FILE)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    results = {}
    with mp.get_context("spawn").Pool(args.workers) as pool:
        for index, units, trials, seconds in tqdm(
            pool.imap_unordered(_search, args.objects),
            total=len(args.objects),
            desc="grid search",
            unit="obj",
        ):
            if units is None:
                raise SystemExit(f"object {index} does not slip past 90 degrees within 7 s at 0..15 units")
            obj = get_object(index)
            results[str(index)] = {"name": obj.name, "loosening_units": units, "trials": trials}
            print(f"object {index} ({obj.name}, {obj.mass_g:.0f} g): {units} units ({seconds:.0f} s)")
    payload = json.loads(args.out.read_text()) if args.out.exists() else {"objects": {}}
    payload["objects"].update(results)
    payload["objects"] = dict(sorted(payload["objects"].items(), key=lambda kv: int(kv[0])))
    payload["criterion"] = "smallest opening after a full grasp at which the object passes 90 deg within 7 s"
    args.out.write_text(json.dumps(payload, indent=1) + "\n")
    print(f"calibration written to {args.out}")


if __name__ == "__main__":
    main()
