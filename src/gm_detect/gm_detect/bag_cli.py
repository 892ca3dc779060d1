"""`gm-bag`: inspect and repair bags without ROS tools.

    gm-bag info BAG           topics, types, counts, duration
    gm-bag recover BAG [OUT]  rebuild a bag whose writer was killed (keeps every flushed chunk)
"""
from __future__ import annotations

import argparse
import sys

from gm_detect.bag import BagError, BagReader, recover


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="gm-bag", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    p_info = sub.add_parser("info", help="print topics, types and message counts")
    p_info.add_argument("bag")
    p_rec = sub.add_parser("recover", help="rebuild an unclosed bag")
    p_rec.add_argument("bag")
    p_rec.add_argument("out", nargs="?")
    args = ap.parse_args(argv)
    try:
        if args.cmd == "info":
            with BagReader(args.bag) as r:
                topics = r.topics()
                print(f"bag: {r.path}\nduration: {r.duration_ns / 1e9:.3f} s\n"
                      f"messages: {sum(t.count for t in topics.values())}")
                width = max((len(t) for t in topics), default=5)
                for t in sorted(topics):
                    print(f"  {t:<{width}}  {topics[t].count:>8}  {topics[t].msgtype}")
                # Reading every message proves the data section is intact, not just the index.
                n = sum(1 for _ in r.raw_messages())
                print(f"readable messages: {n}")
        else:
            counts = recover(args.bag, args.out)
            print(f"recovered {sum(counts.values())} messages: " +
                  ", ".join(f"{t} {n}" for t, n in counts.items()))
    except BagError as exc:
        print(f"gm-bag: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
