"""Fine-tune only the contact and step-plane heads of a trained motion cVAE (issue 7).

``python -m gm_estimator.cvae.finetune_heads --data CORPUS --weights IN.pt --out OUT.pt``

What is trained: the 3 extra output rows of the decoder's last linear layer (``decoder.out``,
outputs F, F+1 = left/right contact logits, F+2 = step-plane logit) and the last linear layer of
``state_net`` (the same 3 logits for frame 0); the step-plane rows only with ``--train-plane``
(default: kept, see below). Everything else is frozen, and the trained rows are
separate tensors written back into a copy of the model at the end, so every decoded state of the new
weights is bit-identical to the old one for the same latents (each output of a linear layer only
reads its own row; :func:`motion_params_equal` checks that all other parameters are unchanged).
Hence the estimator's motion is unaffected; only ``contact_prob`` / ``step_plane_prob`` change.

Because the frozen network feeds the rows, a head is a logistic regression on fixed inputs: the
input of ``decoder.out`` ([h, z], hidden + latent) and of ``state_net[-1]``. They are computed once:

* **data** (train clips, augmented as in training): teacher-forced one-step, z = posterior mean
  mu_q(x_{t-1}, x_t), labels from ``data.add_features`` (contact of frame t = foot static t-1 -> t,
  step-plane S_t of ``contacts.detect_contacts``);
* **own rollouts** (``--rollout-weight`` > 0): prior rollouts (z_t ~ p(z | x_{t-1})) of
  ``--rollout-seconds`` from start states of the *train* clips (seed ``--seed`` + 1; the evaluation
  uses val start states, seed 0), labelled with the same contact definition applied to the rollout's
  own joints (foot-joint speed t-1 -> t below ``contacts.C_FC``). On data the decoded step follows the
  true one, so there the two labels agree; in a free rollout the decoded feet may slide where a
  real foot would stand, and the data-only head still fires there (the "skating during predicted
  contacts" of ``gm-eval-cvae``). The rollout labels teach the head the model's own feet.

Loss: class-balanced BCE per output (each class weighted 0.5 / its frequency in the training
labels, so the rare S = 0 class counts as much as S = 1), contact rows
``(1 - w) * BCE(data) + w * BCE(own rollouts)`` (w = ``--rollout-weight``, default 1: see
``ROLLOUT_WEIGHT``), state-head contact rows on the data states; plus an L2 pull towards the input
rows. The step-plane rows are kept as they are unless ``--train-plane`` (then: balanced BCE on the
data labels only, a rollout has no terrain to label S against): on the val subjects a re-trained
row is no better (balanced accuracy 0.576 vs 0.567, plain accuracy 0.893 vs 0.916), because S_t is
about the next contact and is not predictable from x_{t-1}, z_t (MODEL_CARD_heads.md). Thresholds
stay at p = 0.5 (the balanced loss is the calibration); ``--calibrate`` instead picks a bias offset
per head on the *train* inputs (contacts: max of the mean F1 over data and own rollouts, step plane:
max balanced accuracy) and folds it into the bias.

Validation each epoch (val subjects, never used for a choice): one-step contact F1, step-plane
accuracy / balanced accuracy (all frames, at contact onsets, at the last frame before a contact), and
the foot skating during predicted contacts of val prior rollouts (same starts and seed as
``gm-eval-cvae``; the rollouts themselves do not change with the heads, so they are computed once).
"""
from __future__ import annotations

import argparse
import copy
import json
import math
import time
from contextlib import contextmanager
from dataclasses import asdict
from pathlib import Path
from typing import Optional, Sequence

import numpy as np
import torch
import torch.nn.functional as Fnn

from ..body.contacts import C_FC
from ..body.topology import FOOT_JOINTS
from . import data as D
from .model import NUM_CONTACTS, MotionCVAE

NUM_HEADS = NUM_CONTACTS + 1  # left contact, right contact, step plane
ROLLOUT_SECONDS = 10.0
ROLLOUT_STARTS = 192
ROLLOUT_STRIDE_S = 2.0
ROLLOUT_WEIGHT = 1.0
"""Weight of the own-rollout contact labels (1 - w for the data labels). Chosen on train subjects only:
the smallest of {0, 0.25, 0.5, 0.75, 1} whose train check (``train_check``: 10 s prior rollouts from
96 starts of the original train clips, a seed not used for training) skates < 2 cm/frame with a
train one-step contact F1 >= 0.9; measured 5.38 / 4.11 / 3.15 / 2.77 / 1.23 cm at F1 0.986 / 0.981 /
0.975 / 0.964 / 0.933 (MODEL_CARD_heads.md)."""
CHECK_STARTS = 96
CHECK_SEED_OFFSET = 7
L2_TO_INIT = 1e-4
LR = 3e-3
BATCH = 2048
EPOCHS = 12
VAL_ROLLOUT_SECONDS = (2.0, 10.0)


# --------------------------------------------------------------------------------------- rows
def head_slice(model: MotionCVAE) -> slice:
    """Output rows of ``decoder.out`` that are heads (contacts, step plane)."""
    F = model.config.feature_size
    return slice(F, F + NUM_HEADS)


def _head_param_names(model: MotionCVAE) -> set[str]:
    last = len(model.state_net) - 1
    return {"decoder.out.weight", "decoder.out.bias", f"state_net.{last}.weight", f"state_net.{last}.bias"}


def motion_params_equal(a: MotionCVAE, b: MotionCVAE) -> bool:
    """True when every tensor that can influence a decoded state is bit-identical in a and b:
    all parameters and buffers except the head rows (``decoder.out`` rows >= F, ``state_net``'s last
    layer, which feeds nothing but the heads)."""
    if a.config != b.config:
        return False
    sa, sb = a.state_dict(), b.state_dict()
    if sa.keys() != sb.keys():
        return False
    F = a.config.feature_size
    skip = _head_param_names(a)
    for k in sa:
        if k in ("decoder.out.weight", "decoder.out.bias"):
            if not torch.equal(sa[k][:F], sb[k][:F]):
                return False
        elif k not in skip and not torch.equal(sa[k], sb[k]):
            return False
    return True


class HeadParams(torch.nn.Module):
    """Trainable copies of the head rows: dec_w (3, H_dec), dec_b (3), st_w (3, H_state), st_b (3)."""

    def __init__(self, model: MotionCVAE):
        super().__init__()
        hs = head_slice(model)
        self.dec_w = torch.nn.Parameter(model.decoder.out.weight.detach()[hs].clone())
        self.dec_b = torch.nn.Parameter(model.decoder.out.bias.detach()[hs].clone())
        last = model.state_net[-1]
        self.st_w = torch.nn.Parameter(last.weight.detach().clone())
        self.st_b = torch.nn.Parameter(last.bias.detach().clone())
        self.init = {k: v.detach().clone() for k, v in self.named_parameters()}

    def dec_logits(self, h: torch.Tensor) -> torch.Tensor:
        return h @ self.dec_w.T + self.dec_b

    def state_logits(self, h: torch.Tensor) -> torch.Tensor:
        return h @ self.st_w.T + self.st_b

    def l2_to_init(self) -> torch.Tensor:
        return sum(((p - self.init[k]) ** 2).sum() for k, p in self.named_parameters())

    @torch.no_grad()
    def apply_to(self, model: MotionCVAE) -> MotionCVAE:
        """A deep copy of ``model`` with these head rows written in (the motion rows untouched)."""
        new = copy.deepcopy(model)
        hs = head_slice(new)
        new.decoder.out.weight[hs] = self.dec_w.detach()
        new.decoder.out.bias[hs] = self.dec_b.detach()
        new.state_net[-1].weight.copy_(self.st_w.detach())
        new.state_net[-1].bias.copy_(self.st_b.detach())
        return new.eval()


# ------------------------------------------------------------------------------------- inputs
@contextmanager
def capture_inputs(module: torch.nn.Module):
    """Collect the (detached) input tensor of every call of ``module`` while the block runs."""
    out: list[torch.Tensor] = []
    handle = module.register_forward_pre_hook(lambda _m, inp: out.append(inp[0].detach()))
    try:
        yield out
    finally:
        handle.remove()


@torch.no_grad()
def data_inputs(model: MotionCVAE, clips: Sequence[D.Clip], flags: bool = False) -> dict:
    """Teacher-forced head inputs and labels of clips with features (z = posterior mean).

    Returns dec (N, H_dec) / contact (N, 2) / plane (N,) for the decoded frames 1..T-1 of each clip,
    state (M, H_state) / state_contact / state_plane for all frames (state head), and with ``flags``
    onset / pre_onset (N,) bool (``evaluate.step_plane_frames``).
    """
    from .evaluate import step_plane_frames
    dec, st, c1, p1, c0, p0, on, pre = [], [], [], [], [], [], [], []
    for c in clips:
        x = c.feat
        if x.shape[0] < 2:
            continue
        mu, _ = model.posterior(x[:-1], x[1:])
        with capture_inputs(model.decoder.out) as cap:
            model.decode(x[:-1], mu)
        dec.append(cap[0])
        with capture_inputs(model.state_net[-1]) as cap:
            model.state_head(x)
        st.append(cap[0])
        c1.append(c.contact[1:]); p1.append(c.plane[1:]); c0.append(c.contact); p0.append(c.plane)
        if flags:
            o, p = step_plane_frames(c)
            on.append(o[1:]); pre.append(p[1:])
    out = {"dec": torch.cat(dec), "contact": torch.cat(c1), "plane": torch.cat(p1),
           "state": torch.cat(st), "state_contact": torch.cat(c0), "state_plane": torch.cat(p0)}
    if flags:
        out["onset"] = torch.as_tensor(np.concatenate(on))
        out["pre_onset"] = torch.as_tensor(np.concatenate(pre))
    return out


@torch.no_grad()
def rollout_inputs(model: MotionCVAE, clips: Sequence[D.Clip], seconds: float, max_starts: int, seed: int,
                   stride_s: float = ROLLOUT_STRIDE_S, temperature: float = 1.0) -> dict:
    """Prior rollouts from start states of ``clips`` and their own contact labels.

    Returns dec (B, T, H_dec) head inputs of decoded steps 1..T, contact (B, T, 2) = foot-joint speed
    (t-1 -> t, 3D) < C_FC of the rollout's own joints (the ``detect_contacts`` rule, shifted as the
    training labels are), disp_h (B, T, 2) horizontal foot displacement t-1 -> t (m), finite (B,) bool.
    """
    from .evaluate import start_states
    from .rollout import sample_prior
    fps = model.config.fps
    steps = int(round(seconds * fps))
    x0, ini, beta, _ = start_states(clips, steps, int(round(stride_s * fps)), max_starts)
    g = torch.Generator().manual_seed(seed)
    with capture_inputs(model.decoder.out) as cap:
        r = sample_prior(model, x0, ini, steps, generator=g, beta=beta, temperature=temperature)
    feet = r.joints[:, :, list(FOOT_JOINTS)]
    step = feet[:, 1:] - feet[:, :-1]
    finite = torch.isfinite(r.joints).flatten(1).all(1)
    return {"dec": torch.stack(cap, 1), "contact": (step.norm(dim=-1) * fps < C_FC).float(),
            "disp_h": step[..., :2].norm(dim=-1), "finite": finite}


# ------------------------------------------------------------------------------------ metrics
def f1_score(pred: torch.Tensor, true: torch.Tensor) -> float:
    pred, true = pred.bool(), true.bool()
    tp = float((pred & true).sum()); fp = float((pred & ~true).sum()); fn = float((~pred & true).sum())
    return 2 * tp / max(2 * tp + fp + fn, 1.0)


def balanced_accuracy(pred: torch.Tensor, true: torch.Tensor) -> float:
    """Mean of the recalls of both classes (a class that is absent counts as 1)."""
    pred, true = pred.bool(), true.bool()
    r1 = float(pred[true].float().mean()) if true.any() else 1.0
    r0 = float((~pred[~true]).float().mean()) if (~true).any() else 1.0
    return 0.5 * (r1 + r0)


def skate_cm_per_frame(disp_h: torch.Tensor, contact: torch.Tensor) -> float:
    """``evaluate.skating`` over rollouts: per rollout the mean horizontal foot displacement in the
    frames it predicts in contact (cm), then the mean over rollouts. (B, T, 2) m, (B, T, 2) bool."""
    vals = []
    for b in range(disp_h.shape[0]):
        d = disp_h[b][contact[b]]
        vals.append(float(d.mean()) * 100.0 if d.numel() else 0.0)
    return float(np.mean(vals)) if vals else math.nan


def class_weights(labels: torch.Tensor) -> torch.Tensor:
    """(N, K) {0,1} -> (2, K): weight of class 0 and class 1 per output, 0.5 / frequency."""
    p = labels.float().mean(0).clamp(1e-3, 1 - 1e-3)
    return torch.stack([0.5 / (1 - p), 0.5 / p])


def balanced_bce(logits: torch.Tensor, labels: torch.Tensor, cw: torch.Tensor) -> torch.Tensor:
    w = torch.where(labels > 0.5, cw[1], cw[0])
    return (Fnn.binary_cross_entropy_with_logits(logits, labels, reduction="none") * w).mean()


@torch.no_grad()
def evaluate_heads(hp: HeadParams, val: Optional[dict], val_roll: Optional[dict[str, dict]] = None) -> dict:
    out = {}
    if val is not None:
        lg = hp.dec_logits(val["dec"])
        out["contact_f1"] = f1_score(lg[:, :NUM_CONTACTS] > 0, val["contact"] > 0.5)
        sp, st = lg[:, NUM_CONTACTS] > 0, val["plane"] > 0.5
        out["step_plane_acc"] = float((sp == st).float().mean())
        out["step_plane_bacc"] = balanced_accuracy(sp, st)
        if "onset" in val:
            for k in ("onset", "pre_onset"):
                m = val[k]
                out[f"step_plane_bacc_{k}"] = balanced_accuracy(sp[m], st[m])
    for name, r in (val_roll or {}).items():
        fin = r["finite"]
        pc = hp.dec_logits(r["dec"][fin])[..., :NUM_CONTACTS] > 0
        out[f"skate_cm_{name}"] = skate_cm_per_frame(r["disp_h"][fin], pc)
        out[f"self_f1_{name}"] = f1_score(pc, r["contact"][fin] > 0.5)
    return out


# ----------------------------------------------------------------------------------- training
def finetune(model: MotionCVAE, train: dict, roll: Optional[dict] = None, *, epochs: int = EPOCHS,
             rollout_weight: float = ROLLOUT_WEIGHT, lr: float = LR, batch: int = BATCH,
             l2: float = L2_TO_INIT, seed: int = 0, train_plane: bool = False, val: Optional[dict] = None,
             val_roll: Optional[dict] = None, progress: bool = True, log=print) -> tuple[HeadParams, list]:
    """Train the head rows on precomputed inputs (:func:`data_inputs`, :func:`rollout_inputs`).

    One epoch = one pass over the data frames in batches of ``batch``, each batch paired with an
    equally large random batch of own-rollout frames and of data states (state head). The step-plane
    rows (decoder and state head) are only trained with ``train_plane``, else they keep the input
    weights exactly. Returns (HeadParams, history).
    """
    from tqdm import tqdm
    g = torch.Generator().manual_seed(seed)
    hp = HeadParams(model)
    opt = torch.optim.Adam(hp.parameters(), lr=lr)
    w_roll = float(rollout_weight) if roll is not None else 0.0
    cw_c = class_weights(train["contact"])
    cw_s = class_weights(train["plane"][:, None])[:, 0]
    n0 = NUM_HEADS if train_plane else NUM_CONTACTS  # state-head outputs that are trained
    cw_0 = class_weights(torch.cat([train["state_contact"], train["state_plane"][:, None]], 1))[:, :n0]
    if roll is not None:
        fin = roll["finite"]
        r_dec = roll["dec"][fin].flatten(0, 1)
        r_c = roll["contact"][fin].flatten(0, 1)
        cw_r = class_weights(r_c)
    N, M = train["dec"].shape[0], train["state"].shape[0]
    history = []
    for ep in range(epochs):
        perm = torch.randperm(N, generator=g)
        acc, nb = {}, 0
        bar = tqdm(range(0, N, batch), desc=f"heads epoch {ep + 1}/{epochs}", leave=False, disable=not progress,
                   mininterval=2.0)
        for s in bar:
            i = perm[s:s + batch]
            lg = hp.dec_logits(train["dec"][i])
            l_c = balanced_bce(lg[:, :NUM_CONTACTS], train["contact"][i], cw_c)
            l_s = balanced_bce(lg[:, NUM_CONTACTS], train["plane"][i], cw_s) if train_plane else torch.zeros(())
            j = torch.randint(M, (len(i),), generator=g)
            lab0 = torch.cat([train["state_contact"][j], train["state_plane"][j, None]], 1)[:, :n0]
            l_0 = balanced_bce(hp.state_logits(train["state"][j])[:, :n0], lab0, cw_0)
            l_r = torch.zeros(())
            if w_roll > 0:
                k = torch.randint(r_dec.shape[0], (len(i),), generator=g)
                l_r = balanced_bce(hp.dec_logits(r_dec[k])[:, :NUM_CONTACTS], r_c[k], cw_r)
            loss = (1 - w_roll) * l_c + w_roll * l_r + l_s + l_0 + l2 * hp.l2_to_init()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            if not train_plane:  # exactly the input rows (Adam would leave them anyway: zero gradient)
                with torch.no_grad():
                    hp.dec_w[NUM_CONTACTS] = hp.init["dec_w"][NUM_CONTACTS]
                    hp.dec_b[NUM_CONTACTS] = hp.init["dec_b"][NUM_CONTACTS]
                    hp.st_w[NUM_CONTACTS] = hp.init["st_w"][NUM_CONTACTS]
                    hp.st_b[NUM_CONTACTS] = hp.init["st_b"][NUM_CONTACTS]
            for name, v in (("loss", loss), ("contact", l_c), ("rollout_contact", l_r), ("plane", l_s),
                            ("state", l_0)):
                acc[name] = acc.get(name, 0.0) + float(v.detach())
            nb += 1
            bar.set_postfix(loss=f"{float(loss.detach()):.4f}")
        h = {"epoch": ep + 1, "train": {k: v / max(nb, 1) for k, v in acc.items()},
             "val": evaluate_heads(hp, val, val_roll)}
        history.append(h)
        vs = " ".join(f"{k} {v:.3f}" for k, v in h["val"].items())
        log(f"epoch {ep + 1}: train loss {h['train']['loss']:.4f} | val {vs}")
    return hp, history


@torch.no_grad()
def train_check(hp: HeadParams, train: dict, check: dict) -> dict:
    """Train-subject figures used to choose ``--rollout-weight``: one-step contact F1 on the train data
    inputs and the skating of extra train-start rollouts (not trained on)."""
    e = evaluate_heads(hp, None, {"train_rollouts": check})
    return {"contact_f1_train": f1_score(hp.dec_logits(train["dec"])[:, :NUM_CONTACTS] > 0, train["contact"] > 0.5),
            "skate_cm_train_rollouts": e["skate_cm_train_rollouts"]}


def _best_offset(score, grid=np.linspace(-4.0, 4.0, 81)) -> float:
    vals = [score(o) for o in grid]
    return float(grid[int(np.argmax(vals))])


@torch.no_grad()
def calibrate(hp: HeadParams, train: dict, roll: Optional[dict], train_plane: bool = False) -> dict:
    """Bias offsets chosen on the train inputs only (see module docstring); folded into the biases."""
    lg = hp.dec_logits(train["dec"])
    c_true = train["contact"] > 0.5
    if roll is not None:
        fin = roll["finite"]
        lr_ = hp.dec_logits(roll["dec"][fin])[..., :NUM_CONTACTS]
        r_true = roll["contact"][fin] > 0.5

    def c_score(o):
        s = f1_score(lg[:, :NUM_CONTACTS] > o, c_true)
        return 0.5 * (s + f1_score(lr_ > o, r_true)) if roll is not None else s

    oc = _best_offset(c_score)
    hp.dec_b[:NUM_CONTACTS] -= oc
    out = {"contact_offset": oc}
    if train_plane:
        os_ = _best_offset(lambda o: balanced_accuracy(lg[:, NUM_CONTACTS] > o, train["plane"] > 0.5))
        hp.dec_b[NUM_CONTACTS] -= os_
        out["step_plane_offset"] = os_
    return out


# --------------------------------------------------------------------------------------- main
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m gm_estimator.cvae.finetune_heads",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True, help="corpus (gm-data build output), BVH folder or procedural[:N]")
    ap.add_argument("--weights", default=None, help="input weights (default: the shipped cvae/weights/cvae.pt)")
    ap.add_argument("--out", required=True, help="output weights file (e.g. cvae/weights/cvae_heads.pt)")
    ap.add_argument("--epochs", type=int, default=EPOCHS)
    ap.add_argument("--rollout-weight", type=float, default=ROLLOUT_WEIGHT,
                    help="weight of the own-rollout contact labels vs the data labels (0 = data only)")
    ap.add_argument("--rollout-seconds", type=float, default=ROLLOUT_SECONDS)
    ap.add_argument("--rollout-starts", type=int, default=ROLLOUT_STARTS)
    ap.add_argument("--lr", type=float, default=LR)
    ap.add_argument("--batch", type=int, default=BATCH)
    ap.add_argument("--l2", type=float, default=L2_TO_INIT, help="L2 pull towards the input rows")
    ap.add_argument("--calibrate", action="store_true", help="pick bias offsets on the train inputs")
    ap.add_argument("--train-plane", action="store_true",
                    help="also re-train the step-plane rows (class-balanced); default: keep them (see MODEL_CARD_heads.md)")
    ap.add_argument("--no-augment", action="store_true", help="train clips without mirror/speed copies")
    ap.add_argument("--no-val-rollouts", action="store_true", help="skip the val rollout skating per epoch")
    ap.add_argument("--history", default=None, help="JSON of the run (default: OUT with .json under /tmp)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    from .rollout import load_pretrained
    t0 = time.time()
    model = load_pretrained(a.weights)
    for p in model.parameters():
        p.requires_grad_(False)
    fixed = bool(model.config.fixed_ground)
    train_c, val_c = D.prepare(a.data, augment_train=not a.no_augment, fixed_ground=fixed)
    print(f"data: {len(train_c)} train clips, {len(val_c)} val clips ({time.time() - t0:.0f} s)", flush=True)
    tr = data_inputs(model, train_c)
    va = data_inputs(model, val_c, flags=True) if val_c else None
    roll = None
    if a.rollout_weight > 0:
        # start states of every train clip incl. mirrored / speed copies (more variety of starts)
        roll = rollout_inputs(model, train_c, a.rollout_seconds, a.rollout_starts, a.seed + 1)
    val_roll = None
    if val_c and not a.no_val_rollouts:
        from .evaluate import MAX_STARTS, SEED, START_STRIDE_S
        val_roll = {f"{s:g}s": rollout_inputs(model, val_c, s, MAX_STARTS, SEED, START_STRIDE_S)
                    for s in VAL_ROLLOUT_SECONDS}
    print(f"inputs: {tr['dec'].shape[0]} data frames" + (f", {int(roll['finite'].sum()) * roll['dec'].shape[1]} "
          f"own-rollout frames" if roll is not None else "") + f" ({time.time() - t0:.0f} s)", flush=True)
    check = rollout_inputs(model, [c for c in train_c if not c.augment] or train_c, a.rollout_seconds,
                           CHECK_STARTS, a.seed + CHECK_SEED_OFFSET)
    ref = HeadParams(model)
    before = evaluate_heads(ref, va, val_roll)
    print("input weights | train check " + " ".join(f"{k} {v:.3f}" for k, v in train_check(ref, tr, check).items()))
    print("input weights | val " + " ".join(f"{k} {v:.3f}" for k, v in before.items()), flush=True)
    t1 = time.time()
    hp, history = finetune(model, tr, roll, epochs=a.epochs, rollout_weight=a.rollout_weight, lr=a.lr,
                           batch=a.batch, l2=a.l2, seed=a.seed, train_plane=a.train_plane, val=va,
                           val_roll=val_roll, progress=not a.quiet)
    cal = calibrate(hp, tr, roll, a.train_plane) if a.calibrate else None
    after = evaluate_heads(hp, va, val_roll)
    chk = train_check(hp, tr, check)
    print("fine-tuned  | train check " + " ".join(f"{k} {v:.3f}" for k, v in chk.items()))
    new = hp.apply_to(model)
    assert motion_params_equal(model, new), "head fine-tuning changed a motion parameter"
    info = {"input_weights": str(a.weights or "shipped cvae.pt"), "args": vars(a), "calibration": cal,
            "train_seconds": time.time() - t1, "total_seconds": time.time() - t0,
            "data_frames": int(tr["dec"].shape[0]),
            "rollout_frames": int(roll["finite"].sum()) * int(roll["dec"].shape[1]) if roll is not None else 0,
            "train_check_before": train_check(ref, tr, check), "train_check_after": chk,
            "val_before": before, "val_after": after, "history": history}
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"config": asdict(new.config), "state_dict": new.state_dict(), "heads_finetune": info}, out)
    hist = Path(a.history) if a.history else Path("/tmp/gm_cvae_heads") / (out.stem + ".json")
    hist.parent.mkdir(parents=True, exist_ok=True)
    hist.write_text(json.dumps(info, indent=1))
    print("fine-tuned  | val " + " ".join(f"{k} {v:.3f}" for k, v in after.items()))
    print(f"done in {time.time() - t0:.0f} s ({info['train_seconds']:.0f} s training); weights {out}; history {hist}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
