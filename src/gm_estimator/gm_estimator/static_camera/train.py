"""``python -m gm_estimator.static_camera.train``: train the static-camera regressor (thesis 4.4-4.5).

    python -m gm_estimator.static_camera.train --data /tmp/gm_corpus/corpus.npz --out DIR [--minutes M]
        [--only-fc] [--no-pool] [--resume]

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
is re-synthesised), ``static_camera.pt`` (the latest weights, with metadata), ``history.json``,
``loss_curve.png``, ``data.json`` (clip lists).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch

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


def lr_at(progress: float) -> float:
    return LR_MIN + 0.5 * (LR - LR_MIN) * (1.0 + math.cos(math.pi * min(progress, 1.0)))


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
    ap.add_argument("--data", required=True, help="gm-data corpus npz (train split used; val split validates)")
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--minutes", type=float, default=None, help="training-time budget; stops cleanly")
    ap.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                    help="what --minutes counts: wall-clock time of the training steps, or this process' CPU "
                         "time (with one thread: single-core time, fair on a shared machine)")
    ap.add_argument("--epochs", type=int, default=EPOCHS)
    ap.add_argument("--steps-per-epoch", type=int, default=STEPS_PER_EPOCH)
    ap.add_argument("--only-fc", action="store_true", help="table 4.2 ablation: no temporal convs, no pooling")
    ap.add_argument("--no-pool", action="store_true", help="ablation: TCNN without global pooling")
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--batch", type=int, default=BATCH)
    ap.add_argument("--pool", type=int, default=POOL)
    ap.add_argument("--refresh", type=int, default=REFRESH)
    ap.add_argument("--val-sequences", type=int, default=VAL_SEQUENCES)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    a = ap.parse_args(argv)
    from tqdm import tqdm
    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    command = "python -m gm_estimator.static_camera.train " + " ".join(sys.argv[1:] if argv is None else argv)

    t_prep = time.time()
    train_clips = load_motion_clips(a.data, "train")
    val_clips = load_motion_clips(a.data, "val")
    overlap = {c.subject for c in train_clips} & {c.subject for c in val_clips}
    if overlap:
        raise SystemExit(f"subjects {sorted(overlap)} are in both splits")
    (out / "data.json").write_text(json.dumps({
        "train_clips": sorted(c.name for c in train_clips), "val_clips": sorted(c.name for c in val_clips),
        "train_frames": int(sum(c.num_frames for c in train_clips)),
        "val_frames": int(sum(c.num_frames for c in val_clips))}, indent=1))
    sk = SkeletonModel()
    val_seqs = make_sequences(val_clips, a.val_sequences, VAL_SEED, skeleton=sk, progress=not a.quiet)
    val_packed = [pack(s) for s in val_seqs]
    ck_path = out / "last.pt"
    resume = a.resume and ck_path.exists()
    ck = torch.load(ck_path, weights_only=False) if resume else None
    rng = np.random.default_rng(a.seed + (1000 * ck["epoch"] if ck else 0))
    pool = SequencePool(train_clips, a.pool, rng, sk, progress=not a.quiet)
    print(f"data: {len(train_clips)} train clips, {len(val_clips)} val clips; {a.val_sequences} val sequences, "
          f"pool of {a.pool}; prepared in {time.time() - t_prep:.0f} s", flush=True)

    if ck:
        cfg = StaticCameraConfig(**ck["config"])
    elif a.only_fc:
        cfg = StaticCameraConfig.only_fc()
    else:
        cfg = StaticCameraConfig(global_pool=not a.no_pool)
    model = StaticCameraNet(cfg)
    opt = torch.optim.AdamW(model.parameters(), lr=LR, weight_decay=WEIGHT_DECAY)
    epoch, elapsed, cpu, history = 0, 0.0, 0.0, []
    if ck:
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["opt"])
        epoch, elapsed, cpu, history = ck["epoch"], ck["elapsed"], ck["cpu"], ck["history"]
        torch.set_rng_state(ck["torch_rng"])
        print(f"resumed at epoch {epoch}, {elapsed / 60:.1f} min trained", flush=True)
    else:
        model.set_target_stats(pool.targets())
    print(f"model: {cfg.name}, {model.num_parameters()} parameters", flush=True)
    budget_s = a.minutes * 60.0 if a.minutes else None

    def used() -> float:
        return cpu if a.clock == "cpu" else elapsed

    def progress() -> float:
        p = epoch / a.epochs
        return min(max(p, used() / budget_s) if budget_s else p, 1.0)

    stop = budget_s is not None and used() >= budget_s
    model.train()
    while epoch < a.epochs and not stop:
        acc, n = {}, 0
        t0, c0 = time.time(), time.process_time()
        bar = tqdm(range(a.steps_per_epoch), desc=f"epoch {epoch + 1}", leave=False, disable=a.quiet)
        for _ in bar:
            lr = lr_at(progress())
            for g in opt.param_groups:
                g["lr"] = lr
            pool.refresh(a.refresh)
            k = int(pool.rng.integers(WINDOWS[0], WINDOWS[1] + 1))
            feat, targ = pool.batch(a.batch, k, cfg)
            loss, parts = regression_loss(decode(model.forward_windows(feat)), targ)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), GRAD_CLIP)
            opt.step()
            for key, val in parts.items():
                acc[key] = acc.get(key, 0.0) + val
            n += 1
            bar.set_postfix(loss=f"{parts['loss']:.1f}", root_mm=f"{1e3 * parts['root_l1_m']:.0f}",
                            view=f"{parts['view_l1']:.1f}")
            now, cnow = time.time(), time.process_time()
            elapsed += now - t0
            cpu += cnow - c0
            t0, c0 = now, cnow
            if budget_s and used() >= budget_s:
                stop = True
                break
        epoch += 1
        vl = validate(model, val_seqs, val_packed)
        h = {"epoch": epoch, "elapsed_s": elapsed, "cpu_s": cpu, "lr": lr,
             "train": {key: val / max(n, 1) for key, val in acc.items()}, "val": vl}
        history.append(h)
        print(f"epoch {epoch} {elapsed / 60:.1f} min (cpu {cpu / 60:.1f}) train {h['train']['loss']:.2f} "
              f"val {vl['val_loss']:.2f}: translation {vl['translation_mm']:.0f} mm, FoV {vl['fov_deg']:.2f}, "
              f"pitch {vl['pitch_deg']:.2f}, roll {vl['roll_deg']:.2f} deg, height {vl['camera_height_mm']:.0f} mm, "
              f"MPJPE {vl['mpjpe_mm']:.0f} mm", flush=True)
        torch.save({"model": model.state_dict(), "opt": opt.state_dict(), "epoch": epoch, "elapsed": elapsed,
                    "cpu": cpu, "history": history, "config": cfg.__dict__, "torch_rng": torch.get_rng_state()},
                   ck_path)
        model.save(out / "static_camera.pt", meta={"epoch": epoch, "elapsed_s": elapsed, "cpu_s": cpu,
                                                   "val": vl, "command": command})
        plot_curves(history, out / "loss_curve.png", f"static-camera regressor ({cfg.name})")
        (out / "history.json").write_text(json.dumps(history, indent=1))
    print(f"done: {epoch} epochs, {elapsed / 60:.1f} min ({cpu / 60:.1f} CPU min); weights {out / 'static_camera.pt'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
