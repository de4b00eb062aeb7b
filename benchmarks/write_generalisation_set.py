"""Write the generalisation set to disk in the map_server + tasks layout of the bundled dev worlds, to look
at its maps or run them through ``p3dx-explore --emulator --world OUT/NAME.yaml``.

The benchmarks do not need the files: they build each building and its tasks from its seed
(:func:`explorer.building_tasks.generalisation_world`), the same ones this writes. Prints the index's path.

Run: ``python benchmarks/write_generalisation_set.py OUT_DIR [--worlds 40] [--tasks 6]``.
"""

from __future__ import annotations

import argparse

from explorer.building_tasks import generalisation_names, generalisation_world, write_world_set


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("out_dir")
    ap.add_argument("--worlds", type=int, default=40)
    ap.add_argument("--tasks", type=int, default=6)
    args = ap.parse_args()
    worlds = [(name, generalisation_world(name, 0)[0]) for name in generalisation_names(args.worlds)]
    print(write_world_set(args.out_dir, worlds, args.tasks, seed=0))


if __name__ == "__main__":
    main()
