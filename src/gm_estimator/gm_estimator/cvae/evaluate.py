"""``gm-eval-cvae``: validation figures of the motion cVAE on the held-out subjects.

Metrics (all on the corpus' val split, never on augmented copies):

* one-step reconstruction: z = posterior mean mu_q(x_{t-1}, x_t), x_hat_t = d(x_{t-1}, z) from the
  true previous state; root-relative joint error = mean per-joint distance (mm) between the FK of
  x_hat's rotations in the heading frame (clip's beta) and the true root-relative joints (23 joints).
  Contact F1 (both feet pooled, p > 0.5) and step-plane accuracy of the decoder heads, same pass.
  Step plane: plain accuracy over all frames (91.8 % of the val labels are S = 1, so "always 1"
  scores 0.918), balanced accuracy (mean recall of S = 1 and S = 0) over all frames, and balanced
  accuracy on the two kinds of frames where the 5.4.2 streaks read S (:func:`step_plane_frames`):
  the frames where a contact begins (``contacts.same_plane_streaks`` / the estimator link a contact to
  the previous one with S at the previous contact's onset frame, S_kappa(i) of eq. 5.8) and the last
  frame before a contact lands (the anchors of eq. 5.7, kappa(i) = i + 1). S_t is about the *next*
  contact, so away from touchdown it needs future information (issue 7, MODEL_CARD_heads.md).
* rollouts from the *prior* (z_t ~ p(z | x_{t-1})), 2 s and 10 s, from val start states every
  ``START_STRIDE_S``: fraction finite; pelvis height above its lowest joint within the range seen in
  the training data (+- HEIGHT_MARGIN_M); foot skating during predicted contacts = horizontal
  displacement of a foot joint from t-1 to t while its contact prob > 0.5 (cm per frame, and summed
  per contact segment); contact self-consistency F1 (predicted vs detected from the rollout's own
  joints); the fraction of foot-frames predicted in contact and the fraction whose foot is actually
  static (speed < c_fc, a property of the decoded motion alone, independent of the heads; real val
  motion: the "GT val: contact fraction" row); |root z drift| at the end. ``--seeds N`` repeats the
  rollouts with N seeds (the skating of one seed's 48 rollouts varies by +-1 cm between seeds).
The same skating numbers on the ground-truth val motion (true labels) are printed for reference.

A model trained with ``--fixed-ground`` (``config.fixed_ground``) is evaluated on features computed the
same way (val clips shifted to their ground level, absolute root height in the z slot), and its prior
rollouts use fixed_ground=True (``sample_prior`` follows the model's config).
"""
from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
import torch

from ..body.contacts import C_FC, detect_contacts
from ..body.egocentric import FEATURE_SLICES, InitialState, NUM_LOCAL
from ..body.skeleton import SkeletonModel
from ..body.topology import FOOT_JOINTS, PARENTS
from . import data as D
from .rollout import load_pretrained, sample_prior
from .train import heading_joints

START_STRIDE_S = 2.0
ROLLOUT_SECONDS = (2.0, 10.0)
PLOT_SECONDS = 5.0
HEIGHT_MARGIN_M = 0.05
MAX_STARTS = 48
LOW_TEMPERATURE = 0.5
SEED = 0


def _f1(pred: np.ndarray, true: np.ndarray) -> float:
    tp = float((pred & true).sum())
    fp = float((pred & ~true).sum())
    fn = float((~pred & true).sum())
    return 2 * tp / max(2 * tp + fp + fn, 1.0)


def pelvis_above_lowest(joints: np.ndarray) -> np.ndarray:
    """(..., 24, 3) -> (...) pelvis z minus the lowest joint z, m."""
    return joints[..., 0, 2] - joints[..., 2].min(-1)


def skating(joints: np.ndarray, contact: np.ndarray, fps: float = 30.0) -> tuple[float, float]:
    """Foot slide during contact. joints (T, 24, 3), contact (T, 2) bool, contact[t] = static t-1 -> t.

    Returns (mean horizontal displacement per contact frame, cm; mean summed slide per contact
    segment, cm). Frame 0 is skipped (no previous frame).
    """
    per_frame, per_seg = [], []
    for s, fj in enumerate(FOOT_JOINTS):
        d = np.linalg.norm(joints[1:, fj, :2] - joints[:-1, fj, :2], axis=-1) * 100.0
        c = contact[1:, s]
        per_frame.append(d[c])
        seg = 0.0
        for t in range(len(c)):
            if c[t]:
                seg += d[t]
            if seg > 0 and (not c[t] or t == len(c) - 1):
                per_seg.append(seg)
                seg = 0.0
    pf = np.concatenate(per_frame)
    return (float(pf.mean()) if len(pf) else 0.0, float(np.mean(per_seg)) if per_seg else 0.0)


def _balanced_acc(pred: np.ndarray, true: np.ndarray) -> float:
    """Mean recall of both classes (an absent class counts as 1)."""
    return 0.5 * (float(pred[true].mean()) if true.any() else 1.0) + \
        0.5 * (float((~pred[~true]).mean()) if (~true).any() else 1.0)


def step_plane_frames(c) -> tuple[np.ndarray, np.ndarray]:
    """(onset, pre_onset) bool (T-1,) per egocentric frame of a featurised clip.

    onset: a foot's contact label (``c.contact``, foot static t-1 -> t) switches on at t (t = 0 when
    a foot starts in contact), the frames whose S the estimator's streaks read
    (``estimator.losses.step_plane_term``). pre_onset: the next contact onset of ``detect_contacts``
    is the next frame (eq. 5.6/5.7: kappa(i) = i + 1), where S_i says whether the contact about to
    land is on the previous contact's plane (the label there is decided by the landing foot).
    """
    con = c.contact.numpy() > 0.5
    on = np.zeros_like(con)
    on[0] = con[0]
    on[1:] = con[1:] & ~con[:-1]
    lab = detect_contacts(c.joints.numpy(), fps=D.FPS)
    fr = np.arange(c.feat.shape[0]) + 1  # egocentric index e describes clip frame e + 1
    return on.any(1), lab.next_contact[fr] == fr + 1


@torch.no_grad()
def one_step(model, clips, sk) -> dict:
    errs, cp, ct, sp, st, on, pre = [], [], [], [], [], [], []
    for c in clips:
        x = c.feat[None]
        mu, _ = model.posterior(x[:, :-1], x[:, 1:])
        xh, cl, pl = model.decode(x[:, :-1], mu)
        jr = x[:, 1:, FEATURE_SLICES["joints_rel"]].reshape(1, -1, NUM_LOCAL, 3)
        errs.append((heading_joints(sk, c.beta[None], xh) - jr).norm(dim=-1).flatten())
        cp.append((torch.sigmoid(cl[0]) > 0.5).numpy()); ct.append(c.contact[1:].numpy() > 0.5)
        sp.append((torch.sigmoid(pl[0]) > 0.5).numpy()); st.append(c.plane[1:].numpy() > 0.5)
        o, p = step_plane_frames(c)
        on.append(o[1:]); pre.append(p[1:])
    e = torch.cat(errs).numpy() * 1000.0
    cp, ct, sp, st, on, pre = map(np.concatenate, (cp, ct, sp, st, on, pre))
    return {"joint_error_mm": float(e.mean()), "joint_error_p95_mm": float(np.percentile(e, 95)),
            "contact_f1": _f1(cp, ct), "step_plane_acc": float((sp == st).mean()),
            "step_plane_balanced_acc": _balanced_acc(sp, st),
            "step_plane_frac_true": float(st.mean()),
            "step_plane_balanced_acc_onset": _balanced_acc(sp[on], st[on]),
            "step_plane_n_onset": int(on.sum()), "step_plane_n_onset_false": int((on & ~st).sum()),
            "step_plane_balanced_acc_pre_onset": _balanced_acc(sp[pre], st[pre]),
            "step_plane_n_pre_onset": int(pre.sum()), "step_plane_n_pre_onset_false": int((pre & ~st).sum())}


def start_states(clips, steps: int, stride: int, max_starts: int = MAX_STARTS):
    """(x0 (N, F), InitialState, beta (N, K), names) of val start frames with ``steps`` of room."""
    xs, rr, rt, lr, beta, names = [], [], [], [], [], []
    for c in clips:
        for s in range(0, c.feat.shape[0] - 1, stride):
            f = s + 1  # egocentric index s describes clip frame s + 1
            xs.append(c.feat[s]); rr.append(c.local_rot[f, 0]); rt.append(c.root_trans[f])
            lr.append(c.local_rot[f, 1:]); beta.append(c.beta); names.append(f"{c.name}@{f}")
    idx = np.linspace(0, len(xs) - 1, min(max_starts, len(xs))).round().astype(int)
    st = lambda v: torch.stack([v[i] for i in idx])  # noqa: E731
    return st(xs), InitialState(st(rr), st(rt), st(lr)), st(beta), [names[i] for i in idx]


@torch.no_grad()
def prior_rollouts(model, clips, seconds: float, h_range, fps: float = 30.0,
                   temperature: float = 1.0, seed: int = SEED) -> tuple[dict, object]:
    steps = int(round(seconds * fps))
    x0, ini, beta, names = start_states(clips, steps, int(START_STRIDE_S * fps))
    g = torch.Generator().manual_seed(seed)
    r = sample_prior(model, x0, ini, steps, generator=g, beta=beta, temperature=temperature)
    J = r.joints.numpy()
    finite = np.isfinite(J).all(axis=(1, 2, 3))
    h = pelvis_above_lowest(J[finite])
    in_range = ((h >= h_range[0] - HEIGHT_MARGIN_M) & (h <= h_range[1] + HEIGHT_MARGIN_M)).mean()
    pf, ps, f1, static = [], [], [], []
    for b in np.nonzero(finite)[0]:
        pc = r.contact_prob[b].numpy() > 0.5
        a, s = skating(J[b], pc, fps)
        pf.append(a); ps.append(s)
        det = detect_contacts(J[b], fps=fps).in_contact  # forward difference -> shift to t-1 -> t
        f1.append(_f1(pc[1:], det[:-1]))
        static.append(det[:-1].mean())
    drift = np.abs(r.root_trans[:, -1, 2] - r.root_trans[:, 0, 2]).numpy()[finite]
    return {"n": int(len(finite)), "finite_frac": float(finite.mean()), "height_in_range_frac": float(in_range),
            "pelvis_height_min_m": float(h.min()) if h.size else math.nan,
            "pelvis_height_max_m": float(h.max()) if h.size else math.nan,
            "skate_cm_per_frame": float(np.mean(pf)), "skate_cm_per_contact": float(np.mean(ps)),
            "contact_self_f1": float(np.mean(f1)), "root_z_drift_m": float(drift.mean()),
            "contact_frac": float(r.contact_prob.gt(0.5).float().mean()),
            "static_foot_frac": float(np.mean(static)) if static else math.nan}, r


def plot_rollouts(r, path_dir: Path, n: int = 3, every: int = 6) -> list[str]:
    """Side (x-z) and top (x-y) stick figures of the first n rollouts, one pose every ``every`` frames."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    path_dir.mkdir(parents=True, exist_ok=True)
    out = []
    J = r.joints.numpy()
    idx = np.linspace(0, J.shape[0] - 1, n).round().astype(int)
    for k, b in enumerate(idx):
        j = J[b]
        fig, ax = plt.subplots(1, 2, figsize=(12, 5))
        T = j.shape[0]
        for t in range(0, T, every):
            col = plt.cm.viridis(t / max(T - 1, 1))
            for c, p in enumerate(PARENTS):
                if p < 0:
                    continue
                ax[0].plot(j[t, [p, c], 0], j[t, [p, c], 2], color=col, lw=1)
                ax[1].plot(j[t, [p, c], 0], j[t, [p, c], 1], color=col, lw=1)
        for s, fj in enumerate(FOOT_JOINTS):
            on = r.contact_prob[b, :, s].numpy() > 0.5
            ax[1].scatter(j[on, fj, 0], j[on, fj, 1], s=4, c="r" if s else "b")
        ax[0].set_title("side view (x-z), colour = time"); ax[0].set_aspect("equal"); ax[0].set_xlabel("x m")
        ax[0].set_ylabel("z m")
        ax[1].set_title("top view (x-y); dots = predicted contacts (b=left, r=right)"); ax[1].set_aspect("equal")
        ax[1].set_xlabel("x m"); ax[1].set_ylabel("y m")
        fig.suptitle(f"prior rollout {k}: {T / 30.0:.0f} s")
        fig.tight_layout()
        p = path_dir / f"rollout_{k}.png"
        fig.savefig(p, dpi=80)
        plt.close(fig)
        out.append(str(p))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="gm-eval-cvae", description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True, help="corpus (gm-data build output) or BVH folder")
    ap.add_argument("--weights", default=None, help="default: the shipped cvae/weights/cvae.pt "
                    "(cvae_fixed_ground.pt with --fixed-ground)")
    ap.add_argument("--fixed-ground", action="store_true",
                    help="without --weights: evaluate the shipped fixed_ground model (cvae_fixed_ground.pt)")
    ap.add_argument("--json", default="/tmp/gm_cvae_eval/eval.json")
    ap.add_argument("--plots", default="/tmp/gm_cvae_eval/rollouts")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seeds", type=int, default=1,
                    help="also repeat the prior rollouts with seeds 1..N-1 and print the skating mean / max "
                         "over seeds 0..N-1 (the 48 rollouts of one seed are a noisy sample, see MODEL_CARD_heads.md)")
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    t0 = time.time()
    model = load_pretrained(a.weights, fixed_ground=True) if a.fixed_ground else load_pretrained(a.weights)
    fixed = bool(model.config.fixed_ground)  # features of the variant the model was trained on
    clips = D.load_clips(a.data)
    train, val = D.split_clips(clips)
    val = [D.add_features(c, fixed) if fixed else D.add_features(c)
           for c in val if c.num_frames >= D.MIN_CLIP_FRAMES]
    h_all = np.concatenate([pelvis_above_lowest(c.joints.numpy()) for c in train])
    h_range = (float(h_all.min()), float(h_all.max()))
    sk = SkeletonModel()
    res = {"weights": str(a.weights or "shipped"), "fixed_ground": fixed, "val_clips": D.clip_list(val),
           "train_pelvis_height_range_m": h_range, "one_step": one_step(model, val, sk)}
    gt_pf, gt_ps = zip(*[skating(c.joints.numpy(), np.concatenate([c.contact[:1].numpy(), c.contact.numpy()]) > 0.5)
                         for c in val])
    res["gt_skate_cm_per_frame"] = float(np.mean(gt_pf))
    res["gt_skate_cm_per_contact"] = float(np.mean(gt_ps))
    res["gt_contact_frac"] = float(torch.cat([c.contact for c in val]).mean())
    for s in ROLLOUT_SECONDS:
        res[f"prior_{s:g}s"], _ = prior_rollouts(model, val, s, h_range)
        if a.seeds > 1:
            per = [res[f"prior_{s:g}s"]] + [prior_rollouts(model, val, s, h_range, seed=k)[0]
                                            for k in range(1, a.seeds)]
            res[f"prior_{s:g}s_seeds"] = {
                "seeds": list(range(a.seeds)),
                **{f"{k}_per_seed": [p[k] for p in per] for k in ("skate_cm_per_frame", "skate_cm_per_contact",
                                                                  "contact_self_f1", "finite_frac")}}
    # Reference only: latents drawn at half the prior's std (a common sampling temperature).
    res[f"prior_{ROLLOUT_SECONDS[-1]:g}s_temp{LOW_TEMPERATURE:g}"], _ = prior_rollouts(
        model, val, ROLLOUT_SECONDS[-1], h_range, temperature=LOW_TEMPERATURE)
    _, r5 = prior_rollouts(model, val, PLOT_SECONDS, h_range)
    res["plots"] = plot_rollouts(r5, Path(a.plots))
    res["eval_seconds"] = time.time() - t0
    Path(a.json).parent.mkdir(parents=True, exist_ok=True)
    Path(a.json).write_text(json.dumps(res, indent=1))

    o = res["one_step"]
    rows = [("one-step root-rel. joint error (mm)", o["joint_error_mm"], "< 10"),
            ("one-step joint error p95 (mm)", o["joint_error_p95_mm"], ""),
            ("contact F1 (one-step, val labels)", o["contact_f1"], ">= 0.9"),
            ("step-plane accuracy (one-step)", o["step_plane_acc"], ">= 0.9"),
            ("  step-plane balanced accuracy", o["step_plane_balanced_acc"], ""),
            ("  (fraction S=1 in val labels)", o["step_plane_frac_true"], ""),
            (f"  balanced acc. at contact onsets (n={o['step_plane_n_onset']}, "
             f"S=0: {o['step_plane_n_onset_false']})", o["step_plane_balanced_acc_onset"], ""),
            (f"  balanced acc. before touchdown (n={o['step_plane_n_pre_onset']}, "
             f"S=0: {o['step_plane_n_pre_onset_false']})", o["step_plane_balanced_acc_pre_onset"], "")]
    for s in ROLLOUT_SECONDS:
        p = res[f"prior_{s:g}s"]
        rows += [(f"prior {s:g} s: finite fraction", p["finite_frac"], "1"),
                 (f"prior {s:g} s: pelvis height in data range", p["height_in_range_frac"], "1"),
                 (f"prior {s:g} s: foot skate (cm/frame in contact)", p["skate_cm_per_frame"], "< 2"),
                 (f"prior {s:g} s: foot skate (cm per contact)", p["skate_cm_per_contact"], ""),
                 (f"prior {s:g} s: contact self-consistency F1", p["contact_self_f1"], ""),
                 (f"prior {s:g} s: predicted contact fraction (foot-frames)", p["contact_frac"], ""),
                 (f"prior {s:g} s: static foot fraction (own joints)", p["static_foot_frac"], ""),
                 (f"prior {s:g} s: |root z drift| at end (m)", p["root_z_drift_m"], "")]
        ps = res.get(f"prior_{s:g}s_seeds")
        if ps:
            v = ps["skate_cm_per_frame_per_seed"]
            rows += [(f"prior {s:g} s: skate cm/frame, mean of {len(v)} seeds", float(np.mean(v)), "< 2"),
                     (f"prior {s:g} s: skate cm/frame, max of {len(v)} seeds", float(np.max(v)), "")]
    p = res[f"prior_{ROLLOUT_SECONDS[-1]:g}s_temp{LOW_TEMPERATURE:g}"]
    rows += [(f"prior {ROLLOUT_SECONDS[-1]:g} s, temperature {LOW_TEMPERATURE:g}: skate (cm/frame)",
              p["skate_cm_per_frame"], "ref"),
             (f"prior {ROLLOUT_SECONDS[-1]:g} s, temperature {LOW_TEMPERATURE:g}: |root z drift| (m)",
              p["root_z_drift_m"], "ref"),
             (f"prior {ROLLOUT_SECONDS[-1]:g} s, temperature {LOW_TEMPERATURE:g}: contact self-F1",
              p["contact_self_f1"], "ref")]
    rows += [("GT val: foot skate (cm/frame in contact)", res["gt_skate_cm_per_frame"], "ref"),
             ("GT val: foot skate (cm per contact)", res["gt_skate_cm_per_contact"], "ref"),
             ("GT val: contact fraction (foot-frames)", res["gt_contact_frac"], "ref")]
    print(f"{'metric':52s} {'value':>10s}  target")
    for name, v, tgt in rows:
        print(f"{name:52s} {v:10.3f}  {tgt}")
    print(f"json: {a.json}; plots: {', '.join(res['plots'])}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
