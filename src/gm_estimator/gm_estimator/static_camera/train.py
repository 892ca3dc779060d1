"""``python -m gm_estimator.static_camera.train``: train the static-camera regressor (thesis 4.4-4.5).

    python -m gm_estimator.static_camera.train --data /tmp/gm_corpus/corpus.npz --out DIR [--minutes M]
        [--only-fc] [--no-pool] [--resume] [--init WEIGHTS [--lr-start LR]]

Data: synthetic sequences (:mod:`.data`) of the corpus' training subjects only, generated on the fly
into a pool of ``--pool`` sequences of 15-75 s; every step replaces ``--refresh`` of them with new ones
(new body shape, clips, placement, camera) and draws a batch of ``--batch`` sequences x K windows
(K ~ U{16..64} per step, centred on detected frames; the thesis samples 16). Loss:
:func:`.model.regression_loss` (weighted L1, no adversarial term). AdamW, cosine learning-rate decay
over the run ("progress" = the larger of epoch / epochs and elapsed / minutes, so a ``--minutes``
budget runs the whole schedule; ``--clock cpu`` counts this process' CPU time instead of wall time),
gradient-norm clipping.

Validation after every epoch: ``VAL_SEQUENCES`` fixed 60 s sequences of the held-out subjects
(07, 36), run one shot through ``inference.predict`` (the API path): loss and the evaluation metrics.
Writes into ``--out``: ``last.pt`` (resumable checkpoint; ``--resume`` continues it, the sequence pool
is re-synthesised; ``--init`` starts a new run from trained weights with a fresh optimiser, a warm restart
whose cosine schedule runs from ``--lr-start`` over this run's budget, on data the earlier run never drew),
``static_camera.pt`` (the latest weights, with metadata), ``history.json``,
``loss_curve.png``, ``data.json`` (clip lists).
"""
from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np
import torch

from .. import training_loop as tl
from ..body.skeleton import SkeletonModel
from .data import FPS, CameraRanges, ClipCycle, PackedSequence, load_motion_clips, make_sequences, pack, \
    synthesize_sequence
from .evaluate import evaluate_model
from .inference import raw_outputs
from .model import StaticCameraConfig, StaticCameraNet, decode, frame_features, regression_loss

BATCH = 16                 # sequences per step
WINDOWS = (16, 64)         # K, windows per sequence per step, drawn uniformly (inclusive)
POOL = 128                 # synthetic sequences held at a time
REFRESH = 2                # sequences replaced by new ones per step
SEQ_SECONDS = (15.0, 75.0)  # training sequence length range
MIN_DETECTED = 32          # a pool sequence needs at least this many detected frames
STEPS_PER_EPOCH = 250
EPOCHS = 1000              # upper bound; --minutes usually ends the run
LR = 1e-3
LR_MIN = 3e-5
WEIGHT_DECAY = 1e-4
GRAD_CLIP = 1.0
VAL_SEQUENCES = 24
VAL_SEED = 7


class SequencePool:
    """A refreshing pool of packed synthetic training sequences (module docstring)."""

    def __init__(self, clips, size: int, rng: np.random.Generator, skeleton: SkeletonModel,
                 ranges: CameraRanges = CameraRanges(), seconds: tuple[float, float] = SEQ_SECONDS,
                 progress: bool = False):
        from tqdm import tqdm
        self.rng, self.sk, self.ranges, self.seconds = rng, skeleton, ranges, seconds
        self.cycle = ClipCycle(clips, rng)
        self.items: list[PackedSequence] = [self._new() for _ in tqdm(range(size), desc="pool", unit="seq",
                                                                       disable=not progress, leave=False)]

    def _new(self) -> PackedSequence:
        while True:
            n = int(self.rng.uniform(*self.seconds) * FPS)
            p = pack(synthesize_sequence(self.cycle, self.rng, n, self.sk, self.ranges))
            if int(p.detected.sum()) >= MIN_DETECTED:
                return p

    def refresh(self, n: int) -> None:
        for _ in range(n):
            self.items[int(self.rng.integers(len(self.items)))] = self._new()

    def targets(self) -> torch.Tensor:
        """(N, OUT_DIM) the targets of all detected frames of the pool (for the output statistics)."""
        return torch.cat([p.target[p.detected] for p in self.items])

    def batch(self, batch: int, windows: int, cfg: StaticCameraConfig) -> tuple[torch.Tensor, torch.Tensor]:
        """-> features (B, K, window, FEATURE_DIM), targets (B, K, OUT_DIM) of K windows per sequence,
        centred on detected frames (taps outside the sequence are zero)."""
        seqs = self.rng.choice(len(self.items), size=min(batch, len(self.items)), replace=False)
        offs = cfg.tap_offsets
        feats, targs = [], []
        for i in seqs:
            p = self.items[int(i)]
            det = torch.nonzero(p.detected)[:, 0].numpy()
            c = torch.as_tensor(self.rng.choice(det, size=windows, replace=len(det) < windows))
            idx = c[:, None] + offs[None]
            inside = (idx >= 0) & (idx < p.num_frames)
            x = p.x[idx.clamp(0, p.num_frames - 1)] * inside[..., None, None]
            feats.append(frame_features(x, p.aspect))
            targs.append(p.target[c])
        return torch.stack(feats), torch.stack(targs)


def validate(model: StaticCameraNet, seqs, packed) -> dict:
    """One-shot metrics (evaluate.evaluate_model) + the loss on the valid frames of the val sequences."""
    model.eval()
    m = evaluate_model(model, seqs)
    preds, targs = [], []
    for p in packed:
        out = torch.as_tensor(raw_outputs(model, p.x.numpy(), p.aspect, p.detected.numpy()), dtype=torch.float32)
        preds.append(decode(out[p.detected]))
        targs.append(p.target[p.detected])
    _, parts = regression_loss(torch.cat(preds), torch.cat(targs))
    model.train()
    m.update({f"val_{k}": v for k, v in parts.items()})
    return m


def lr_at(progress: float, start: float = LR) -> float:
    """Cosine decay from ``start`` at progress 0 to ``LR_MIN`` at 1."""
    return LR_MIN + 0.5 * (start - LR_MIN) * (1.0 + math.cos(math.pi * min(progress, 1.0)))


def plot_curves(history: list[dict], path: Path, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    if not history:
        return
    x = [h["cpu_s"] / 60.0 for h in history]  # single-core time (one thread), fair on a shared machine
    xlabel = "training CPU minutes (1 thread)"
    v = [h["val"] for h in history]
    fig, ax = plt.subplots(1, 3, figsize=(15, 4))
    ax[0].semilogy(x, [h["train"]["loss"] for h in history], label="train loss (windows)")
    ax[0].semilogy(x, [r["val_loss"] for r in v], "--", label="val loss (one shot, held-out subjects)")
    ax[0].set_title(title); ax[0].set_xlabel(xlabel); ax[0].legend()
    ax[1].plot(x, [r["translation_mm"] for r in v], label="translation (mm)")
    ax[1].plot(x, [r["mpjpe_mm"] for r in v], label="MPJPE (mm)")
    ax[1].plot(x, [r["camera_height_mm"] for r in v], label="camera height (mm)")
    ax[1].set_xlabel(xlabel); ax[1].set_ylim(bottom=0); ax[1].legend(); ax[1].set_title("val errors")
    for k, lab in (("fov_deg", "FoV"), ("pitch_deg", "pitch"), ("roll_deg", "roll")):
        ax[2].plot(x, [r[k] for r in v], label=f"{lab} (deg)")
    ax[2].set_xlabel(xlabel); ax[2].set_ylim(bottom=0); ax[2].legend(); ax[2].set_title("val camera errors")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="gm-train-static-camera", description=__doc__.split("\n")[0])
    tl.add_run_arguments(ap, data_help="gm-data corpus npz (train split used; val split validates)",
                         clock_help="what --minutes counts: wall-clock time of the training steps, or this process' "
                                    "CPU time (with one thread: single-core time, fair on a shared machine)",
                         epochs=EPOCHS, steps_per_epoch=STEPS_PER_EPOCH)
    ap.add_argument("--only-fc", action="store_true", help="table 4.2 ablation: no temporal convs, no pooling")
    ap.add_argument("--no-pool", action="store_true", help="ablation: TCNN without global pooling")
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--init", default=None, metavar="WEIGHTS",
                    help="start from these trained weights (their config) with a fresh optimiser: a warm restart")
    ap.add_argument("--lr-start", type=float, default=LR,
                    help="learning rate the cosine schedule starts from (a warm restart from --init uses less)")
    ap.add_argument("--batch", type=int, default=BATCH)
    ap.add_argument("--pool", type=int, default=POOL)
    ap.add_argument("--refresh", type=int, default=REFRESH)
    ap.add_argument("--val-sequences", type=int, default=VAL_SEQUENCES)
    tl.add_process_arguments(ap)
    a = ap.parse_args(argv)
    if a.init and a.resume:
        raise SystemExit("--init starts a new run and --resume continues one; pass one of them")
    out, command = tl.start(a, "gm_estimator.static_camera.train", argv)

    t_prep = time.time()
    train_clips = load_motion_clips(a.data, "train")
    val_clips = load_motion_clips(a.data, "val")
    tl.check_disjoint_subjects(train_clips, val_clips)
    tl.write_data_json(out, train_clips, val_clips)
    sk = SkeletonModel()
    val_seqs = make_sequences(val_clips, a.val_sequences, VAL_SEED, skeleton=sk, progress=not a.quiet)
    val_packed = [pack(s) for s in val_seqs]
    ck_path, ck = tl.load_checkpoint(out, a.resume)
    init = StaticCameraNet.load(a.init) if a.init else None
    # A warm restart must not replay the sequences its weights were trained on: the data seed moves on by
    # the epochs they saw (as a resumed run's does).
    rng = tl.data_rng(a.seed, ck or ({"epoch": int(init.meta.get("epoch", 0))} if init else None))
    pool = SequencePool(train_clips, a.pool, rng, sk, progress=not a.quiet)
    print(f"data: {len(train_clips)} train clips, {len(val_clips)} val clips; {a.val_sequences} val sequences, "
          f"pool of {a.pool}; prepared in {time.time() - t_prep:.0f} s", flush=True)

    if ck:
        cfg = StaticCameraConfig(**ck["config"])
    elif init is not None:
        cfg = init.config
    elif a.only_fc:
        cfg = StaticCameraConfig.only_fc()
    else:
        cfg = StaticCameraConfig(global_pool=not a.no_pool)
    model = StaticCameraNet(cfg)
    opt = torch.optim.AdamW(model.parameters(), lr=LR, weight_decay=WEIGHT_DECAY)
    if ck:
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["opt"])
    elif init is not None:
        model.load_state_dict(init.state_dict())  # the output statistics come with it
    else:
        model.set_target_stats(pool.targets())
    run = tl.TrainingRun(a.epochs, a.minutes, a.clock, ck)
    # What the initial weights had already cost, so that a model card can add the legs up (a resumed run
    # carries its own; --init and --resume exclude each other).
    if ck:
        init_meta = ck.get("init")
    elif init is not None:
        init_meta = {"weights": str(a.init), "epoch": init.meta.get("epoch"), "cpu_s": init.meta.get("cpu_s"),
                     "elapsed_s": init.meta.get("elapsed_s"), "init": init.meta.get("init")}
    else:
        init_meta = None
    print(f"model: {cfg.name}, {model.num_parameters()} parameters", flush=True)
    model.train()
    while run.running():
        for _ in run.steps(a.steps_per_epoch, a.quiet):
            lr = lr_at(run.progress(), a.lr_start)
            tl.set_lr([opt], lr)
            pool.refresh(a.refresh)
            k = int(pool.rng.integers(WINDOWS[0], WINDOWS[1] + 1))
            feat, targ = pool.batch(a.batch, k, cfg)
            loss, parts = regression_loss(decode(model.forward_windows(feat)), targ)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), GRAD_CLIP)
            opt.step()
            run.record(parts, loss=f"{parts['loss']:.1f}", root_mm=f"{1e3 * parts['root_l1_m']:.0f}",
                       view=f"{parts['view_l1']:.1f}")
        vl = validate(model, val_seqs, val_packed)
        h = run.end_epoch(lr, vl)
        print(f"{run.status()} train {h['train']['loss']:.2f} "
              f"val {vl['val_loss']:.2f}: translation {vl['translation_mm']:.0f} mm, FoV {vl['fov_deg']:.2f}, "
              f"pitch {vl['pitch_deg']:.2f}, roll {vl['roll_deg']:.2f} deg, height {vl['camera_height_mm']:.0f} mm, "
              f"MPJPE {vl['mpjpe_mm']:.0f} mm", flush=True)
        run.save_checkpoint(ck_path, {"model": model.state_dict(), "opt": opt.state_dict()}, cfg.__dict__,
                            init=init_meta)
        model.save(out / "static_camera.pt", meta=run.meta(vl, command=command, init=init_meta))
        plot_curves(run.history, out / "loss_curve.png", f"static-camera regressor ({cfg.name})")
        run.write_history(out)
    run.done(out / "static_camera.pt")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
