"""Time a 60-frame decoder rollout + backward on CPU (the estimator's inner loop, ~100-200 Adam steps).

Usage: .venv/bin/python bench/cvae/bench_rollout.py [--weights PATH] [--steps 60] [--batch 1] [--iters 20]
Prints ms per forward+backward; the estimator's window cost is roughly that times its Adam steps.
"""
import argparse
import time

import torch

from gm_estimator.body import egocentric as ego
from gm_estimator.cvae.model import MotionCVAE
from gm_estimator.cvae.rollout import load_pretrained, rollout


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--weights", default=None)
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--batch", type=int, default=1)
    ap.add_argument("--iters", type=int, default=20)
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    try:
        m = load_pretrained(a.weights)
    except FileNotFoundError:
        m = MotionCVAE().eval()
    B, T, D = a.batch, a.steps, m.config.latent
    x0 = m.feat_mean[None].repeat(B, 1).clone().requires_grad_(True)
    ini = ego.InitialState(torch.eye(3).repeat(B, 1, 1), torch.tensor([[0.0, 0.0, 0.95]]).repeat(B, 1))
    z = torch.zeros(B, T, D, requires_grad=True)
    opt = torch.optim.Adam([z, x0], lr=1e-2)
    times = []
    for i in range(a.iters + 2):
        t0 = time.perf_counter()
        r = rollout(m, x0, ini, z)
        loss = r.joints.square().mean() + 1e-3 * r.prior_nll.mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        if i >= 2:  # warm-up
            times.append(time.perf_counter() - t0)
    times.sort()
    print(f"rollout {T} steps, batch {B}, {a.threads} thread(s), params {sum(p.numel() for p in m.parameters())}: "
          f"median {1000 * times[len(times) // 2]:.1f} ms forward+backward+Adam")


if __name__ == "__main__":
    main()
