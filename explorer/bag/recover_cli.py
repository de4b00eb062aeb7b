"""``p3dx-bag-recover``: make a bag whose writer was killed (SIGKILL, power loss) readable again.

    p3dx-bag-recover runs/2024-05-01_bag            # -> runs/2024-05-01_bag_recovered/
    p3dx-bag-recover run.bag -o fixed.bag           # ROS 1
    p3dx-bag-recover runs/2024-05-01_bag --list     # topics and counts of the result

A bag that already opens is left as it is. Exit status 0 on success, 1 when nothing could be recovered.
"""

from __future__ import annotations

import argparse
import logging
import sys

from explorer.bag import iter_topics, recover_bag
from p3dx_driver.errors import P3dxError


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="p3dx-bag-recover", description=__doc__.split("\n")[0])
    parser.add_argument("bag", help="rosbag2 directory, bare .mcap file, or ROS 1 .bag")
    parser.add_argument("-o", "--output", default=None, help="where to write the recovered bag (must not exist)")
    parser.add_argument("--list", action="store_true", help="print the topics and message counts afterwards")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    try:
        out = recover_bag(args.bag, args.output)
    except P3dxError as exc:
        print(f"p3dx-bag-recover: {exc}", file=sys.stderr)
        return 1
    print(f"{'readable' if str(out) == str(args.bag) else 'recovered'}: {out}")
    if args.list:
        for topic, count in iter_topics(out):
            print(f"  {topic:28s} {count}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
