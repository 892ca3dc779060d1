"""``python -m gm_estimator.known_camera.train``: unpaired adversarial training of the known-camera G (thesis 3.3.7).

    python -m gm_estimator.known_camera.train --data /tmp/gm_corpus/corpus.npz --out DIR [--minutes M]
        [--resume] [--no-motion-disc] [--no-pose-disc]

Data (:mod:`.data`), both from the corpus' **training** subjects, drawn independently of each other:

* 2D inputs: a pool of ``--pool`` synthetic target-camera sequences (one clip, a random body, a random
  static camera, simulated detector noise); every step replaces ``--refresh`` of them. Only their 2D
  detections and cameras are kept (:class:`.data.PackedInput`): the generator never sees the 3D truth
  of its input (unpaired, as chapter 3 requires).
* real motion for the critics: every training clip on its own random body (:class:`.data.RealMotionPool`),
  ``--refresh`` clips re-bodied per step.

One iteration (thesis 3.3.7: "one iteration trains D_Motion five times, D_Pose three times and G one
time"; here 2 and 1 by default, :data:`CRITIC_MOTION`): G generates a batch of ``--batch`` windows;
D_Motion takes ``--critic-motion`` steps and D_Pose ``--critic-pose`` steps on that (detached) batch, each
against a fresh real batch, with loss D(real) - D(fake) + c_pen R_pen (eq. 3.8, 3.9); D_Motion sees every
3rd frame (10 fps) from an offset drawn per iteration. Then G takes one step on
``D_Motion(fake) + D_Pose(fake) + c_rep L_rep + c_beta L_beta`` (eq. 3.10). Re-using one generated batch
for all critic steps (instead of generating one per critic step) is ours: it saves a generator forward
pass per critic step. Adam (lr ``LR``, betas ``ADAM_BETAS``, the usual WGAN-GP setting) for all three,
cosine decay to ``LR_MIN_FRACTION`` x LR over the run ("progress" = the larger of epoch / epochs and
used / minutes, so a ``--minutes`` budget runs the whole schedule; ``--clock cpu`` counts this process'
CPU time). A step whose loss or gradient is not finite is skipped and counted (``skipped_steps`` in the
history).

No bone-length or ground loss (the thesis has none): bone lengths are fixed by the skeleton's forward
kinematics, as SMPL's are, and the ground enters through the motion critic, which sees the absolute
root height (listing 3.1's ``trans_heights``). The thesis' shape term c_beta is :func:`.model.shape_stability`.

Validation after every epoch: ``--val-cameras`` sequences per clip of the held-out subjects (07, 36),
run through :func:`.inference.predict_known` (the API path) and scored against their ground truth
(:mod:`.evaluate`; here, and only here, the 3D truth is used). Writes into ``--out``: ``last.pt``
(resumable checkpoint: G, both critics, optimisers, history, RNG state; ``--resume`` continues it, the
pools are re-synthesised), ``known_camera.pt`` (latest generator, with metadata), ``history.json``,
``loss_curve.png``, ``data.json`` (clip lists).
"""
from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import torch

from .. import training_loop as tl
from ..body.skeleton import SkeletonModel
from ..static_camera.data import load_motion_clips
from .data import InputPool, RealMotionPool, clips_for_windows
from .evaluate import evaluate_model, make_eval_sequences
from .model import (MOTION_FRAME_STEP, BodyDecoder, KnownCameraConfig, MotionDiscriminator, PoseDiscriminator,
                    UNetGenerator,
                    decode_output, gradient_penalty, motion_features, pose_features, reprojection_loss,
                    shape_stability)

BATCH = 16               # windows per step (thesis: 32; halved for one CPU core)
POOL = 128               # target-camera sequences held at a time
REFRESH = 2              # input sequences and real clips renewed per step
CRITIC_MOTION = 2        # D_Motion steps per iteration (thesis 3.3.7: 5; fewer, for more G steps on one core)
CRITIC_POSE = 1          # D_Pose steps per iteration (thesis 3.3.7: 3)
POSE_FRAMES = 512        # frames per D_Pose step (of the B x 64 generated / real frames)
C_REP = 10000.0
"""Weight of L_rep (in image-height units, :func:`.model.reprojection_loss`): 1 px of mean L1 error on a
1000 px high image costs 10 (thesis: c_rep = 10 000, its units unstated). With 1000 (and 5 / 3 critic
steps, an earlier version of this code) the motion critic dominated the first minute and pushed the person
metres along its rays (val translation 7.9 m after one 60-step epoch; measured)."""
C_BETA = 100.0           # shape stability (thesis: c_beta = 100)
C_PEN_MOTION = 10.0
C_PEN_POSE = 10.0
"""Gradient-penalty weights. The thesis prints c_pen = 10 and 0.0001 with the labels of eq. 3.8 / 3.9
swapped; 10 is Gulrajani et al.'s value and 0.0001 would leave the pose critic unconstrained, so both 10."""
LR = 2e-4
LR_MIN_FRACTION = 0.1
ADAM_BETAS = (0.5, 0.9)
GRAD_CLIP = 10.0         # gradient-norm clip of every network (a guard, rarely active)
STEPS_PER_EPOCH = 200
EPOCHS = 1000            # upper bound; --minutes usually ends the run
VAL_CAMERAS = 2          # validation sequences per held-out clip (14 clips -> 28 sequences)
VAL_SEED = 11


def lr_at(progress: float) -> float:
    return LR * (LR_MIN_FRACTION + 0.5 * (1.0 - LR_MIN_FRACTION) * (1.0 + math.cos(math.pi * min(progress, 1.0))))


def _finite_step(opt: torch.optim.Optimizer, params, loss: torch.Tensor) -> bool:
    """backward + clip + step; False (and no step) when the loss or the gradient is not finite."""
    opt.zero_grad(set_to_none=True)
    if not torch.isfinite(loss):
        return False
    loss.backward()
    norm = torch.nn.utils.clip_grad_norm_(params, GRAD_CLIP)
    if not torch.isfinite(norm):
        opt.zero_grad(set_to_none=True)
        return False
    opt.step()
    return True


def plot_curves(history: list[dict], path: Path, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    if not history:
        return
    x = [h["cpu_s"] / 60.0 for h in history]
    xl = "training CPU minutes (1 thread)"
    tr = [h["train"] for h in history]
    v = [h["val"] for h in history]
    fig, ax = plt.subplots(1, 3, figsize=(16, 4))
    ax[0].semilogy(x, [t["rep_px1000"] for t in tr], label="train L_rep (px at H = 1000)")
    ax[0].semilogy(x, [r["reproj_px"] for r in v], "--", label="val reprojection vs detections (px)")
    ax[0].set_title(title); ax[0].set_xlabel(xl); ax[0].legend()
    for k, lab in (("w_motion", "D_Motion: D(fake) - D(real)"), ("w_pose", "D_Pose: D(fake) - D(real)")):
        if any(k in t for t in tr):
            ax[1].plot(x, [t.get(k, float("nan")) for t in tr], label=lab)
    if ax[1].lines:
        ax[1].legend()
    ax[1].set_xlabel(xl); ax[1].set_title("critics' Wasserstein estimates (train)")
    ax[2].plot(x, [r["translation_mm"] for r in v], label="translation (mm)")
    ax[2].plot(x, [r["mpjpe_mm"] for r in v], label="MPJPE (mm)")
    ax[2].plot(x, [10 * r["accel_mm"] for r in v], label="accel x10 (mm/frame²)")
    ax[2].set_xlabel(xl); ax[2].set_ylim(bottom=0); ax[2].legend(); ax[2].set_title("val, held-out subjects")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="gm-train-known-camera", description=__doc__.split("\n")[0])
    tl.add_run_arguments(ap, data_help="gm-data corpus npz (train split trains; val split validates)",
                         clock_help="what --minutes counts: wall-clock time of the training steps or this process' "
                                    "CPU time", epochs=EPOCHS, steps_per_epoch=STEPS_PER_EPOCH)
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--no-motion-disc", action="store_true", help="ablation: no D_Motion (table 3.1 row 3)")
    ap.add_argument("--no-pose-disc", action="store_true", help="ablation: no D_Pose (with --no-motion-disc: only L_rep)")
    ap.add_argument("--batch", type=int, default=BATCH)
    ap.add_argument("--pool", type=int, default=POOL)
    ap.add_argument("--refresh", type=int, default=REFRESH)
    ap.add_argument("--critic-motion", type=int, default=CRITIC_MOTION)
    ap.add_argument("--critic-pose", type=int, default=CRITIC_POSE)
    ap.add_argument("--c-rep", type=float, default=C_REP)
    ap.add_argument("--c-beta", type=float, default=C_BETA)
    ap.add_argument("--val-cameras", type=int, default=VAL_CAMERAS)
    ap.add_argument("--max-clips", type=int, default=None, help="use only the first N training clips (tests)")
    tl.add_process_arguments(ap)
    a = ap.parse_args(argv)
    out, command = tl.start(a, "gm_estimator.known_camera.train", argv)
    use_m, use_p = not a.no_motion_disc, not a.no_pose_disc
    variant = ("L_rep + D_Motion + D_Pose" if use_m and use_p else "L_rep + D_Pose (no D_Motion)" if use_p
               else "L_rep + D_Motion (no D_Pose)" if use_m else "only L_rep")

    t_prep = time.time()
    train_clips = load_motion_clips(a.data, "train")
    if a.max_clips:
        train_clips = train_clips[:a.max_clips]
    val_clips = load_motion_clips(a.data, "val")
    tl.check_disjoint_subjects(train_clips, val_clips)
    used = clips_for_windows(train_clips)
    tl.write_data_json(out, used, clips_for_windows(val_clips))
    sk = SkeletonModel()
    val_seqs = make_eval_sequences(val_clips, a.val_cameras, VAL_SEED, sk, progress=not a.quiet)
    ck_path, ck = tl.load_checkpoint(out, a.resume)
    rng = tl.data_rng(a.seed, ck)
    inputs = InputPool(train_clips, a.pool, rng, sk, progress=not a.quiet)
    real = RealMotionPool(train_clips, rng, sk)
    print(f"data: {len(used)} train clips (>= 64 frames), {len(val_seqs)} val sequences, input pool of {a.pool}; "
          f"prepared in {time.time() - t_prep:.0f} s", flush=True)

    cfg = KnownCameraConfig(**ck["config"]) if ck else KnownCameraConfig()
    G, DM, DP = UNetGenerator(cfg), MotionDiscriminator(cfg), PoseDiscriminator(cfg)
    body = BodyDecoder(sk)
    opts = {n: torch.optim.Adam(m.parameters(), lr=LR, betas=ADAM_BETAS) for n, m in (("G", G), ("DM", DM), ("DP", DP))}
    if ck:
        for n, m in (("G", G), ("DM", DM), ("DP", DP)):
            m.load_state_dict(ck[n])
            opts[n].load_state_dict(ck["opt_" + n])
    else:
        # Normalisations: G's from 2D input features only; the critics' and the start pose from real motion.
        G.set_input_stats(inputs.features())
        rb = real.batch(256)
        G.set_init_pose(rb.local_rot.flatten(0, 1))
        DM.set_stats(motion_features(rb.local_rot, rb.root, rb.joints))
        DP.set_stats(pose_features(rb.local_rot))
    run = tl.TrainingRun(a.epochs, a.minutes, a.clock, ck)
    print(f"model: {variant}; G {G.num_parameters()} parameters, window {cfg.window} frames", flush=True)
    while run.running():
        skipped = 0
        for _ in run.steps(a.steps_per_epoch, a.quiet):
            lr = lr_at(run.progress())
            tl.set_lr(opts.values(), lr)
            inputs.refresh(a.refresh)
            real.refresh(a.refresh)
            b = inputs.batch(a.batch)
            p = decode_output(G(b.features), b.base, b.height_m, G.rot6_init)
            joints, _, lm = body(p)
            l_rep = reprojection_loss(lm, b.obs, b.conf, b.R_Gc, b.height_m, b.f_unit)
            parts = {"rep_px1000": 1000.0 * l_rep.item()}
            off = int(inputs.rng.integers(MOTION_FRAME_STEP))  # which of the 30 fps frames the 10 fps critic sees
            fake_m = motion_features(p.local_rot, p.root, joints, offset=off)
            fake_p = pose_features(p.local_rot).flatten(0, 1)
            if use_m:
                for _ in range(a.critic_motion):
                    r = real.batch(a.batch)
                    real_m = motion_features(r.local_rot, r.root, r.joints, offset=off)
                    fm = fake_m.detach()
                    w = DM(fm).mean() - DM(real_m).mean()
                    gp = gradient_penalty(DM, real_m, fm)
                    skipped += not _finite_step(opts["DM"], DM.parameters(), -w + C_PEN_MOTION * gp)
                parts.update(w_motion=w.item(), gp_motion=gp.item())
            if use_p:
                for _ in range(a.critic_pose):
                    r = real.batch(max(1, POSE_FRAMES // cfg.window))
                    real_p = pose_features(r.local_rot).flatten(0, 1)
                    sel = torch.as_tensor(inputs.rng.choice(fake_p.shape[0], size=real_p.shape[0], replace=False))
                    fp = fake_p.detach()[sel]
                    w = DP(fp).mean() - DP(real_p).mean()
                    gp = gradient_penalty(DP, real_p, fp)
                    skipped += not _finite_step(opts["DP"], DP.parameters(), -w + C_PEN_POSE * gp)
                parts.update(w_pose=w.item(), gp_pose=gp.item())
            l_beta = shape_stability(p.beta)
            loss_g = a.c_rep * l_rep + a.c_beta * l_beta
            if use_m:
                loss_g = loss_g + DM(fake_m).mean()
            if use_p:
                loss_g = loss_g + DP(fake_p).mean()
            skipped += not _finite_step(opts["G"], G.parameters(), loss_g)
            parts.update(loss_g=loss_g.item(), beta_var=l_beta.item())
            run.record(parts, rep_px=f"{parts['rep_px1000']:.1f}", wm=f"{parts.get('w_motion', float('nan')):.2f}",
                       wp=f"{parts.get('w_pose', float('nan')):.2f}")
        G.eval()
        vl = evaluate_model(G, val_seqs)
        G.train()
        h = run.end_epoch(lr, vl, skipped_steps=skipped)
        print(f"{run.status()} L_rep {h['train']['rep_px1000']:.2f} px@1000 "
              f"W_m {h['train'].get('w_motion', float('nan')):.3f} W_p {h['train'].get('w_pose', float('nan')):.3f} | "
              f"val translation {vl['translation_mm']:.0f} mm, MPJPE {vl['mpjpe_mm']:.0f} mm, accel "
              f"{vl['accel_mm']:.1f}, reproj {vl['reproj_px']:.1f} px (truth {vl['reproj_true_px']:.1f})"
              + (f", {skipped} non-finite steps skipped" if skipped else ""), flush=True)
        run.save_checkpoint(ck_path, {"G": G.state_dict(), "DM": DM.state_dict(), "DP": DP.state_dict(),
                                      **{"opt_" + k: o.state_dict() for k, o in opts.items()}},
                            cfg.__dict__, variant=variant)
        G.save(out / "known_camera.pt", meta=run.meta(vl, variant=variant, command=command))
        plot_curves(run.history, out / "loss_curve.png", f"known-camera generator ({variant})")
        run.write_history(out)
    run.done(out / "known_camera.pt")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
