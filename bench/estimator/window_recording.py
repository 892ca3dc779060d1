"""Shared plumbing of the per-window diagnostics (``window_speed.py``, ``window_contacts.py``): their command
line, an offline estimator run (as ``gm-estimate``) with ``WindowOptimizer`` methods wrapped to record each
window, and the Markdown table they print and optionally write."""
from __future__ import annotations

import argparse
import sys


def parse_args(doc: str, argv=None) -> argparse.Namespace:
    """--bag, --detections, --variant, --set, --weights, --out; ``doc`` is the script's module docstring."""
    ap = argparse.ArgumentParser(description=doc.split("\n")[0])
    ap.add_argument("--bag", required=True, help="PFST-style bag with /gt/ topics")
    ap.add_argument("--detections", required=True, help="recorded detections of that bag (gm-run output)")
    ap.add_argument("--variant", default="complete")
    ap.add_argument("--set", action="append", default=[], metavar="PARAM=VALUE", help="estimator parameter")
    ap.add_argument("--weights", default=None, help="cVAE weights (default: shipped)")
    ap.add_argument("--out", default=None, help="also write the table to this Markdown file")
    return ap.parse_args(argv)


def estimate_with_hooks(a: argparse.Namespace, initialise=None, optimise=None) -> None:
    """Run the offline estimator over ``a.bag`` with ``WindowOptimizer.initialise`` / ``optimise`` replaced
    by the given wrappers, each called as ``wrapper(original, self, *args, **kwargs)``; the originals are restored."""
    from gm_estimator.estimator import window as W
    from gm_eval import offline

    originals = {"initialise": W.WindowOptimizer.initialise, "optimise": W.WindowOptimizer.optimise}
    for name, hook in (("initialise", initialise), ("optimise", optimise)):
        if hook is not None:
            orig = originals[name]
            setattr(W.WindowOptimizer, name, lambda self, *args, _h=hook, _o=orig, **kw: _h(_o, self, *args, **kw))
    try:
        offline.estimate_bag(a.bag, a.detections, offline._config(a.variant, a.set), a.weights, progress=False)
    finally:
        for name, orig in originals.items():
            setattr(W.WindowOptimizer, name, orig)


def report(script: str, title: str, table: str, out: str | None, argv=None) -> None:
    """Print ``title`` and ``table``; with ``out`` also write the table under the command that made it."""
    print(title)
    print(table)
    if out:
        with open(out, "w") as fh:
            fh.write(f"`python bench/estimator/{script} {' '.join(argv if argv is not None else sys.argv[1:])}`"
                     f"\n\n{table}\n")
