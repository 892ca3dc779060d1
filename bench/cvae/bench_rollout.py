"""Time a decoder rollout + backward + Adam step on CPU (the estimator's inner loop, ~100-200 Adam steps a window).

Usage: .venv/bin/python bench/cvae/bench_rollout.py [--weights PATH] [--steps 60] [--batch 1] [--iters 20]
    [--threads 1] [--out FILE.md]
Times both chains of ``cvae.rollout``: ``fused`` (frozen decoder weights, the estimator's case: one autograd node
with a hand-written backward, ``cvae/fused_chain.py``) and ``stepwise`` (trainable weights: the decoder chained
through autograd step by step, as in training). Prints a table of the median ms per forward+backward+Adam step;
a window's optimiser time is roughly that times its Adam steps. ``--out`` also writes the table.
"""
import argparse
import time

import torch

from gm_estimator.body import egocentric as ego
from gm_estimator.cvae.model import MotionCVAE
from gm_estimator.cvae.rollout import load_pretrained, rollout


def time_steps(m: MotionCVAE, steps: int, batch: int, iters: int) -> float:
    """Median seconds of one rollout + backward + Adam step over ``iters`` (after 2 warm-up steps)."""
    B, D = batch, m.config.latent
    x0 = m.feat_mean[None].repeat(B, 1).clone().requires_grad_(True)
    ini = ego.InitialState(torch.eye(3).repeat(B, 1, 1), torch.tensor([[0.0, 0.0, 0.95]]).repeat(B, 1))
    z = torch.zeros(B, steps, D, requires_grad=True)
    opt = torch.optim.Adam([z, x0], lr=1e-2)
    times = []
    for i in range(iters + 2):
        t0 = time.perf_counter()
        r = rollout(m, x0, ini, z)
        loss = r.joints.square().mean() + 1e-3 * r.prior_nll.mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        if i >= 2:  # warm-up
            times.append(time.perf_counter() - t0)
    times.sort()
    return times[len(times) // 2]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--weights", default=None)
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--batch", type=int, default=1)
    ap.add_argument("--iters", type=int, default=20)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", default=None, help="also write the table to this Markdown file")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    try:
        m = load_pretrained(a.weights)
    except FileNotFoundError:
        m = MotionCVAE().eval()
    rows = []
    for chain, trainable in (("fused", False), ("stepwise", True)):
        for p in m.parameters():
            p.requires_grad_(trainable)
        rows.append((chain, 1000 * time_steps(m, a.steps, a.batch, a.iters)))
    lines = [f"rollout {a.steps} steps, batch {a.batch}, {a.threads} thread(s), "
             f"{sum(p.numel() for p in m.parameters())} parameters", "",
             "| chain | ms per forward+backward+Adam (median) |", "|---|---|"]
    lines += [f"| {c} | {ms:.1f} |" for c, ms in rows]
    print("\n".join(lines))
    if a.out:
        with open(a.out, "w") as fh:
            fh.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
