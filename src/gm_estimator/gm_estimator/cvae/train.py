"""``gm-train-cvae``: train the motion cVAE (thesis 5.4, HuMoR-style) on the mocap corpus.

Loss per decoded frame (means over batch and time):
  rec    = mean_F ((x_hat - x) / feat_std)^2                   normalised feature error
  joint  = mean ||FK_heading(x_hat) - joints_rel(x)||^2 / JOINT_SCALE_M^2   (23 joints, heading frame)
  kl     = KL(q(z|x_{t-1},x_t) || p(z|x_{t-1}))  summed over latent dims, weight annealed 0 -> KL_WEIGHT
  bce    = contact BCE (2 feet) + step-plane BCE (+ the frame-0 state head on the true states)
  cvel   = mean_{t,foot} w_t ||v_foot,t||^2 / CONTACT_VEL_SCALE^2, the world velocity of the decoded foot
           (FK of the decoded rotations, root velocity and yaw rate against the decoder's input state),
           w_t = max(true contact label, predicted contact probability (no gradient into the head)):
           HuMoR's contact-velocity regulariser, so a foot the model puts down stays down in rollouts
Scheduled sampling (HuMoR): the decoder's previous state is the ground truth for the first
TF_FRACTION of training, then each sample of the batch uses its own prediction with a probability
rising linearly to 1 at SS_END_FRACTION, and own predictions only after that. Gradients flow through
the chain. "Progress" is the larger of epoch/epochs and elapsed/minutes, so a --minutes budget runs
the whole schedule.

``--finetune WEIGHTS`` starts from a trained model and runs only the schedule's own-prediction tail
(progress SS_END_FRACTION .. 1: own predictions, full KL weight, the cosine learning rate from there
down), e.g. to add a loss term to a shipped model in minutes instead of retraining it.

``--fixed-ground`` trains the HuMoR / thesis-chapter-3 variant (thesis table 5.1 "fixed_ground", no
z-traversal): the z slot of the root velocity carries the absolute root height above the clip's start
ground level (``data.add_features``), and the saved model has ``config.fixed_ground = True``, which
``rollout`` / ``gm-eval-cvae`` / the estimator require for a rollout with ``fixed_ground=True``.
"""
from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as Fnn

from ..body.egocentric import FEATURE_SLICES, NUM_LOCAL, from_features, rotate_z
from ..body.skeleton import SkeletonModel
from ..body.topology import FOOT_JOINTS
from . import data as D
from .model import CVAEConfig, MotionCVAE, kl_gaussians

WINDOW = 30            # decoded frames per training window (1 s at 30 fps)
BATCH = 64
LR = 1e-3
LR_MIN = 2e-5          # cosine decay floor
WEIGHT_DECAY = 1e-4
GRAD_CLIP = 1.0
KL_WEIGHT = 5e-4       # per nat, against rec (a per-feature mean): ~ a gaussian likelihood with sigma 0.27 std
KL_ANNEAL_FRACTION = 0.25
JOINT_SCALE_M = 0.05   # 5 cm heading-frame joint error counts like 1 std of feature error
W_JOINT = 1.0
W_CONTACT = 0.1
W_PLANE = 0.1
W_STATE_HEAD = 0.05
W_CONTACT_VEL = 0.1
CONTACT_VEL_SCALE = 0.3  # m/s: the contact label's own speed threshold (contacts.C_FC)
TF_FRACTION = 0.2      # teacher forcing only
SS_END_FRACTION = 0.55  # own predictions only from here on
VAL_BATCH = 128


def heading_joints(sk: SkeletonModel, beta: torch.Tensor, feats: torch.Tensor) -> torch.Tensor:
    """FK of the rotations in features (B, T, F) in each frame's heading frame, pelvis at the origin.

    Returns joints 1..23 relative to the pelvis (B, T, 23, 3) m, comparable with ``joints_rel``.
    """
    st = from_features(feats)
    B, T = feats.shape[:2]
    local = torch.cat([st.root_pr[:, :, None], st.local_rot], 2)
    j, _ = sk.forward_kinematics(beta, local, feats.new_zeros(B, T, 3))
    return j[:, :, 1:] - j[:, :, :1]


def foot_velocity(x_in: torch.Tensor, x_out: torch.Tensor, j_in: torch.Tensor, j_out: torch.Tensor,
                  fixed_ground: bool, fps: float = D.FPS) -> torch.Tensor:
    """World velocity of the two foot joints from a decoder input state to its output, (B, T, 2, 3) m/s in
    the input frame's heading frame: root velocity + the yaw-rotated change of the heading-frame foot.

    x_in, x_out (B, T, F) features; j_in, j_out (B, T, 23, 3) their heading_joints (pelvis-relative).
    fixed_ground: the z slot of trans_vel is the absolute root height, so its velocity is a difference.
    """
    tv = x_out[..., FEATURE_SLICES["trans_vel"]]
    if fixed_ground:
        tv = torch.cat([tv[..., :2], (tv[..., 2:] - x_in[..., FEATURE_SLICES["trans_vel"]][..., 2:]) * fps], -1)
    feet = [j - 1 for j in FOOT_JOINTS]  # heading_joints drops the pelvis
    yaw = x_out[..., 0] / fps
    moved = rotate_z(yaw[..., None], j_out[:, :, feet]) - j_in[:, :, feet]
    return tv[:, :, None] + moved * fps


def window_loss(model: MotionCVAE, sk: SkeletonModel, batch: dict, p_own: float, kl_w: float,
                sample_z: bool = True, w_contact_vel: float = W_CONTACT_VEL) -> tuple[torch.Tensor, dict]:
    """Loss of one batch of windows (B, L+1, F) (see module docstring). Returns (loss, parts)."""
    x = batch["feat"]
    B, L1, F = x.shape
    if p_own <= 0.0:  # teacher forcing: all steps are independent -> one batched call
        xp, xc = x[:, :-1], x[:, 1:]
        x_in = xp
        mu_q, lv_q = model.posterior(xp, xc)
        z = mu_q + torch.exp(0.5 * lv_q) * torch.randn_like(mu_q) if sample_z else mu_q
        mu_p, lv_p = model.prior(xp)
        xh, cl, pl = model.decode(xp, z)
    else:
        xprev = x[:, 0]
        outs, ins = [], []
        for t in range(1, L1):
            ins.append(xprev)
            mq, lq = model.posterior(xprev, x[:, t])
            zt = mq + torch.exp(0.5 * lq) * torch.randn_like(mq) if sample_z else mq
            mp, lp = model.prior(xprev)
            xt, c, s = model.decode(xprev, zt)
            outs.append((mq, lq, mp, lp, xt, c, s))
            own = (torch.rand(B, 1) < p_own).to(x)
            xprev = own * xt + (1 - own) * x[:, t]
        mu_q, lv_q, mu_p, lv_p, xh, cl, pl = [torch.stack(v, 1) for v in zip(*outs)]
        x_in = torch.stack(ins, 1)
    xt = x[:, 1:]
    rec = (((xh - xt) / model.feat_std) ** 2).mean()
    jr_true = xt[..., FEATURE_SLICES["joints_rel"]].reshape(B, L1 - 1, NUM_LOCAL, 3)
    j_out = heading_joints(sk, batch["beta"], xh)
    joint = ((j_out - jr_true) ** 2).sum(-1).mean() / JOINT_SCALE_M ** 2
    v_foot = foot_velocity(x_in, xh, heading_joints(sk, batch["beta"], x_in), j_out, model.config.fixed_ground)
    w_c = torch.maximum(batch["contact"][:, 1:], torch.sigmoid(cl).detach())
    cvel = (w_c * (v_foot ** 2).sum(-1)).mean() / CONTACT_VEL_SCALE ** 2
    kl = kl_gaussians(mu_q, lv_q, mu_p, lv_p).mean()
    bce_c = Fnn.binary_cross_entropy_with_logits(cl, batch["contact"][:, 1:])
    bce_s = Fnn.binary_cross_entropy_with_logits(pl, batch["plane"][:, 1:])
    c0, s0 = model.state_head(x)
    bce_0 = Fnn.binary_cross_entropy_with_logits(c0, batch["contact"]) + \
        Fnn.binary_cross_entropy_with_logits(s0, batch["plane"])
    loss = rec + W_JOINT * joint + kl_w * kl + W_CONTACT * bce_c + W_PLANE * bce_s + W_STATE_HEAD * bce_0 \
        + w_contact_vel * cvel
    parts = {"loss": loss.item(), "rec": rec.item(), "joint": joint.item(), "kl": kl.item(),
             "bce_contact": bce_c.item(), "bce_plane": bce_s.item(), "contact_vel": cvel.item()}
    return loss, parts


@torch.no_grad()
def validate(model: MotionCVAE, sk: SkeletonModel, sampler: D.WindowSampler) -> dict:
    """Teacher-forced one-step losses on the val windows, z = posterior mean (deterministic)."""
    model.eval()
    acc, n = {}, 0
    for b in sampler.sequential(VAL_BATCH):
        _, p = window_loss(model, sk, b, 0.0, 1.0, sample_z=False)
        w = b["feat"].shape[0]
        for k, v in p.items():
            acc[k] = acc.get(k, 0.0) + v * w
        n += w
    model.train()
    out = {k: v / max(n, 1) for k, v in acc.items()}
    out["joint_rmse_mm"] = math.sqrt(out["joint"]) * JOINT_SCALE_M * 1000.0
    return out


def schedule(progress: float) -> tuple[float, float, float]:
    """(p_own, kl weight, lr) at training progress in [0, 1]."""
    p_own = float(np.clip((progress - TF_FRACTION) / (SS_END_FRACTION - TF_FRACTION), 0.0, 1.0))
    kl_w = KL_WEIGHT * min(1.0, progress / KL_ANNEAL_FRACTION)
    lr = LR_MIN + 0.5 * (LR - LR_MIN) * (1 + math.cos(math.pi * min(progress, 1.0)))
    return p_own, kl_w, lr


def plot_curves(history: list[dict], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    if not history:
        return
    ep = [h["epoch"] for h in history]
    fig, ax = plt.subplots(1, 3, figsize=(14, 4))
    for k in ("loss", "rec", "joint"):
        ax[0].semilogy(ep, [h["train"][k] for h in history], label=f"train {k}")
        ax[0].semilogy(ep, [h["val"][k] for h in history], "--", label=f"val {k}")
    ax[0].set_xlabel("epoch"); ax[0].legend(fontsize=7); ax[0].set_title("loss (val: teacher-forced)")
    ax[1].plot(ep, [h["train"]["kl"] for h in history], label="train KL")
    ax[1].plot(ep, [h["val"]["kl"] for h in history], "--", label="val KL")
    ax[1].set_xlabel("epoch"); ax[1].set_ylabel("nats / frame"); ax[1].legend()
    ax[2].plot(ep, [h["p_own"] for h in history], label="p(own prediction)")
    ax[2].plot(ep, [h["kl_w"] / KL_WEIGHT for h in history], label="KL weight / max")
    ax[2].plot(ep, [h["val"]["joint_rmse_mm"] / 100 for h in history], label="val joint RMSE / 100 mm")
    ax[2].set_xlabel("epoch"); ax[2].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def normalization_stats(clips) -> tuple[torch.Tensor, torch.Tensor]:
    feats = torch.cat([c.feat for c in clips])
    deltas = torch.cat([c.feat[1:] - c.feat[:-1] for c in clips if c.feat.shape[0] > 1])
    return feats, deltas


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="gm-train-cvae", description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True, help="BVH folder, Motion npz folder/file, or procedural[:N]")
    ap.add_argument("--out", required=True, help="output folder (checkpoints, cvae.pt, curves)")
    ap.add_argument("--epochs", type=int, default=200)
    ap.add_argument("--minutes", type=float, default=None, help="wall-clock budget; stops cleanly")
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--w-contact-vel", type=float, default=W_CONTACT_VEL,
                    help="weight of the contact-velocity term (0 = off, the loss before it existed)")
    ap.add_argument("--finetune", default=None, metavar="WEIGHTS",
                    help="start from these weights and run only the own-prediction tail of the schedule")
    ap.add_argument("--window", type=int, default=WINDOW)
    ap.add_argument("--batch", type=int, default=BATCH)
    ap.add_argument("--latent", type=int, default=CVAEConfig.latent)
    ap.add_argument("--dec-hidden", type=int, default=CVAEConfig.dec_hidden)
    ap.add_argument("--enc-hidden", type=int, default=CVAEConfig.enc_hidden)
    ap.add_argument("--batches-per-epoch", type=int, default=None, help="default: ~one pass over the frames")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--no-augment", action="store_true")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    ap.add_argument("--fixed-ground", action="store_true",
                    help="HuMoR variant (no z-traversal): absolute root height above the clip's ground level "
                         "in the z slot; saves config.fixed_ground=True")
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    from tqdm import tqdm

    t_load = time.time()
    train, val = D.prepare(a.data, augment_train=not a.no_augment, fixed_ground=a.fixed_ground)
    if not val:
        raise SystemExit("no validation clips (check VAL_SUBJECTS / the corpus split)")
    info = D.describe(train, val)
    if a.fixed_ground:
        gz = np.array([c.meta.get("ground_z", 0.0) for c in train + val if not c.augment])
        info["fixed_ground"] = True
        info["ground_z_m_min_median_max"] = [float(gz.min()), float(np.median(gz)), float(gz.max())]
    (out / "data.json").write_text(json.dumps(info, indent=1))
    print(f"data: {len(train)} train clips ({info['train_frames_with_aug']} frames with augmentation), "
          f"{len(val)} val clips ({info['val_frames']} frames); loaded in {time.time() - t_load:.0f} s")
    tr_s = D.WindowSampler(train, a.window, seed=a.seed)
    va_s = D.WindowSampler(val, a.window, seed=a.seed + 1)
    bpe = a.batches_per_epoch or max(1, tr_s.num_frames // (a.batch * a.window))

    cfg = CVAEConfig(latent=a.latent, dec_hidden=a.dec_hidden, enc_hidden=a.enc_hidden)
    if a.fixed_ground:
        cfg.fixed_ground = True
    if a.finetune:
        model = MotionCVAE.load(a.finetune)
        if bool(model.config.fixed_ground) != bool(a.fixed_ground):
            raise SystemExit(f"{a.finetune} has fixed_ground={model.config.fixed_ground}; pass the same --fixed-ground")
        cfg = model.config
    else:
        model = MotionCVAE(cfg)
        model.set_normalization(*normalization_stats([c for c in train]))
    sk = SkeletonModel()
    opt = torch.optim.AdamW(model.parameters(), lr=LR, weight_decay=WEIGHT_DECAY)
    epoch, elapsed, history = 0, 0.0, []
    ck_path = out / "last.pt"
    if a.resume and ck_path.exists():
        ck = torch.load(ck_path, weights_only=False)
        if bool(ck.get("config", {}).get("fixed_ground", False)) != bool(cfg.fixed_ground):
            raise SystemExit(f"{ck_path} was trained with fixed_ground={ck['config'].get('fixed_ground')}; "
                             f"resume it with the same --fixed-ground setting")
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["opt"])
        epoch, elapsed, history = ck["epoch"], ck["elapsed"], ck["history"]
        tr_s.rng = np.random.default_rng(a.seed + 1000 * epoch)
        torch.manual_seed(a.seed + epoch)
        print(f"resumed at epoch {epoch}, {elapsed / 60:.1f} min trained")
    budget_s = a.minutes * 60.0 if a.minutes else None

    def progress() -> float:
        p = epoch / a.epochs
        if budget_s:
            p = max(p, elapsed / budget_s)
        p = min(p, 1.0)
        return SS_END_FRACTION + (1.0 - SS_END_FRACTION) * p if a.finetune else p

    best = min([h["val"]["rec"] + h["val"]["joint"] for h in history], default=float("inf"))
    stop = False
    model.train()
    while epoch < a.epochs and not stop:
        t0 = time.time()
        acc, n = {}, 0
        p_own, kl_w, lr = schedule(progress())
        bar = tqdm(range(bpe), desc=f"epoch {epoch + 1}", leave=False, disable=a.quiet)
        for _ in bar:
            p_own, kl_w, lr = schedule(progress())
            for g in opt.param_groups:
                g["lr"] = lr
            loss, parts = window_loss(model, sk, tr_s.sample(a.batch), p_own, kl_w,
                                      w_contact_vel=a.w_contact_vel)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), GRAD_CLIP)
            opt.step()
            for k, v in parts.items():
                acc[k] = acc.get(k, 0.0) + v
            n += 1
            bar.set_postfix(loss=f"{parts['loss']:.3f}", joint=f"{parts['joint']:.3f}", p_own=f"{p_own:.2f}")
            now = time.time()
            elapsed += now - t0
            t0 = now
            if budget_s and elapsed >= budget_s:
                stop = True
                break
        n = max(1, n)  # (not bar.n: a disabled bar, --quiet, does not count)
        epoch += 1
        vl = validate(model, sk, va_s)
        h = {"epoch": epoch, "elapsed_s": elapsed, "p_own": p_own, "kl_w": kl_w, "lr": lr,
             "train": {k: v / n for k, v in acc.items()}, "val": vl}
        history.append(h)
        print(f"epoch {epoch} {elapsed / 60:.1f} min p_own {p_own:.2f} train {h['train']['loss']:.4f} "
              f"val rec {vl['rec']:.4f} joint {vl['joint_rmse_mm']:.1f} mm kl {vl['kl']:.1f}", flush=True)
        torch.save({"model": model.state_dict(), "opt": opt.state_dict(), "epoch": epoch, "elapsed": elapsed,
                    "history": history, "config": cfg.__dict__}, ck_path)
        model.save(out / "cvae.pt")  # the latest model: the schedule's end state is what we ship
        if vl["rec"] + vl["joint"] < best:
            best = vl["rec"] + vl["joint"]
            model.save(out / "best_one_step.pt")
        plot_curves(history, out / "loss_curve.png")
        (out / "history.json").write_text(json.dumps(history, indent=1))
    print(f"done: {epoch} epochs, {elapsed / 60:.1f} min; weights {out / 'cvae.pt'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
