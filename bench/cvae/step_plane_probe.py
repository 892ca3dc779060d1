"""Is the step-plane label S_t predictable from what the decoder's head sees (x_{t-1}, z_t)? (issue 7)

Usage: .venv/bin/python bench/cvae/step_plane_probe.py --data /tmp/gm_corpus/corpus.npz [--weights PATH]

Fits class-balanced logistic probes (LBFGS, L2) on the *original* train clips (no augmentation),
teacher-forced with z = posterior mean, and reports balanced accuracy on the val subjects:

* ``[h,z]``: the input of ``decoder.out``, i.e. everything a head-only fine-tune can use;
* ``x_t``: the true current state (normalised);
* ``x_t + future``: x_t and the true states 5, 10, 15 frames ahead (information the model does not have);
* the rule |z(swing foot) - z(stance foot)| < 7.5 cm on x_t's root-relative joints (stance = the slower
  foot), no fitting;

each on all val frames, at contact onsets (as ``gm-eval-cvae``), and by d = frames until the next contact onset
(d = 1: the frame before touchdown, thesis eq. 5.7's anchor). Numbers: MODEL_CARD_heads.md.
"""
import argparse

import numpy as np
import torch
import torch.nn.functional as Fnn

from gm_estimator.body.contacts import PLANE_TOL, detect_contacts
from gm_estimator.body.egocentric import FEATURE_SLICES as S
from gm_estimator.body.topology import FOOT_JOINTS
from gm_estimator.cvae import data as D
from gm_estimator.cvae.evaluate import step_plane_frames
from gm_estimator.cvae.finetune_heads import balanced_accuracy, capture_inputs
from gm_estimator.cvae.rollout import load_pretrained

FUTURE = (5, 10, 15)
BUCKETS = ((1, 1), (2, 3), (4, 8), (9, 15), (16, 10 ** 6))


@torch.no_grad()
def collect(m, clips):
    H, X, Fut, Y, dist, onset, dz = [], [], [], [], [], [], []
    for c in clips:
        x = c.feat
        T = x.shape[0] - 1
        mu, _ = m.posterior(x[:-1], x[1:])
        with capture_inputs(m.decoder.out) as cap:
            m.decode(x[:-1], mu)
        H.append(cap[0])
        X.append(m.normalize(x[1:]))
        idx = torch.arange(1, T + 1)
        Fut.append(torch.cat([m.normalize(x[torch.clamp(idx + f, max=T)]) for f in FUTURE], -1))
        Y.append(c.plane[1:])
        lab = detect_contacts(c.joints.numpy(), fps=D.FPS)
        fr = np.arange(1, T + 1) + 1  # egocentric index e -> clip frame e + 1
        kap = lab.next_contact[fr]
        dist.append(torch.as_tensor(np.where(kap >= 0, kap - fr, -1)))
        onset.append(torch.as_tensor(step_plane_frames(c)[0][1:]))  # as gm-eval-cvae
        xt = x[1:]
        zf = xt[:, S["joints_rel"]].reshape(T, -1, 3)[:, [j - 1 for j in FOOT_JOINTS], 2]
        sp = xt[:, S["joint_vel"]].reshape(T, -1, 3)[:, list(FOOT_JOINTS)].norm(dim=-1)
        st = sp.argmin(1)
        dz.append((zf.gather(1, (1 - st)[:, None]) - zf.gather(1, st[:, None]))[:, 0])
    cat = torch.cat
    return {"H": cat(H), "X": cat(X), "XF": torch.cat([cat(X), cat(Fut)], -1), "Y": cat(Y) > 0.5,
            "dist": cat(dist), "onset": cat(onset), "dz": cat(dz)}


def fit_probe(X, y, l2=1e-3, iters=300):
    mu, sd = X.mean(0), X.std(0) + 1e-6
    Xn = (X - mu) / sd
    w = torch.zeros(X.shape[1], requires_grad=True)
    b = torch.zeros(1, requires_grad=True)
    yf = y.float()
    p = yf.mean()
    wt = torch.where(y, 0.5 / p, 0.5 / (1 - p))
    opt = torch.optim.LBFGS([w, b], max_iter=iters, line_search_fn="strong_wolfe")

    def closure():
        opt.zero_grad()
        loss = (Fnn.binary_cross_entropy_with_logits(Xn @ w + b, yf, reduction="none") * wt).mean() + l2 * (w * w).sum()
        loss.backward()
        return loss
    opt.step(closure)
    return lambda Z: (((Z - mu) / sd) @ w.detach() + b.detach()) > 0


def report(name, pred_tr, pred_va, A, B):
    cols = [f"train {balanced_accuracy(pred_tr, A['Y']):.3f}", f"val {balanced_accuracy(pred_va, B['Y']):.3f}",
            f"val@onset {balanced_accuracy(pred_va[B['onset']], B['Y'][B['onset']]):.3f}"]
    for lo, hi in BUCKETS:
        s = (B["dist"] >= lo) & (B["dist"] <= hi)
        cols.append(f"d{lo}-{hi if hi < 10 ** 6 else 'inf'} {balanced_accuracy(pred_va[s], B['Y'][s]):.3f}")
    print(f"{name:28s} " + "  ".join(cols))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", required=True)
    ap.add_argument("--weights", default=None)
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    m = load_pretrained(a.weights)
    tr, va = D.prepare(a.data, augment_train=False, fixed_ground=m.config.fixed_ground)
    A, B = collect(m, tr), collect(m, va)
    for n, Z in (("val", B), ("train", A)):
        s = (Z["dist"] >= 1) & (Z["dist"] <= 1)
        print(f"{n}: {len(Z['Y'])} frames, S=0 {int((~Z['Y']).sum())} ({float((~Z['Y']).float().mean()):.3f}), "
              f"S=0 at onsets {int((~Z['Y'] & Z['onset']).sum())}, at d=1 {int((~Z['Y'] & s).sum())}")
    for key, name in (("H", "linear probe on [h,z]"), ("X", "linear probe on x_t"),
                      ("XF", "linear probe x_t + future")):
        f = fit_probe(A[key], A["Y"])
        report(name, f(A[key]), f(B[key]), A, B)
    rule = lambda Z: Z["dz"].abs() < PLANE_TOL  # noqa: E731
    report("rule |dz swing-stance|<tol", rule(A), rule(B), A, B)
    W = m.decoder.out.weight[m.config.feature_size + 2].detach()
    b0 = m.decoder.out.bias[m.config.feature_size + 2].detach()
    report("shipped head", A["H"] @ W + b0 > 0, B["H"] @ W + b0 > 0, A, B)


if __name__ == "__main__":
    main()
