"""The plumbing shared by the two training commands (``known_camera.train``, ``static_camera.train``).

What is the same in both, whatever is trained: the common flags (``--data --out --minutes --clock --epochs
--steps-per-epoch``; ``--threads --seed --quiet``), the corpus split check and ``data.json``, the resumable
``last.pt`` (counters, history, torch RNG state), the ``--minutes`` budget on wall or CPU time and the
schedule "progress" it drives, the per-epoch progress bar, running means of the step's loss parts, the
``history.json`` record of an epoch and the weights' metadata. What a step does (the losses, the optimiser
steps, the learning-rate schedule) and what is validated, printed and plotted stay with each command.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np
import torch

CHECKPOINT = "last.pt"
HISTORY = "history.json"
DATA = "data.json"


def add_run_arguments(ap: argparse.ArgumentParser, *, data_help: str, clock_help: str, epochs: int,
                      steps_per_epoch: int) -> None:
    """``--data --out --minutes --clock --epochs --steps-per-epoch``."""
    ap.add_argument("--data", required=True, help=data_help)
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--minutes", type=float, default=None, help="training-time budget; stops cleanly")
    ap.add_argument("--clock", choices=("wall", "cpu"), default="wall", help=clock_help)
    ap.add_argument("--epochs", type=int, default=epochs)
    ap.add_argument("--steps-per-epoch", type=int, default=steps_per_epoch)


def add_process_arguments(ap: argparse.ArgumentParser) -> None:
    """``--threads --seed --quiet``."""
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quiet", action="store_true", help="no progress bar")


def start(a: argparse.Namespace, module: str, argv) -> tuple[Path, str]:
    """Threads, torch seed, the output folder -> (out, the command line that is stored with the weights)."""
    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    return out, f"python -m {module} " + " ".join(sys.argv[1:] if argv is None else argv)


def check_disjoint_subjects(train_clips, val_clips) -> None:
    overlap = {c.subject for c in train_clips} & {c.subject for c in val_clips}
    if overlap:
        raise SystemExit(f"subjects {sorted(overlap)} are in both splits")


def write_data_json(out: Path, train_clips, val_clips) -> None:
    """``data.json``: the clips (and their frames) that train and that validate."""
    (out / DATA).write_text(json.dumps({
        "train_clips": sorted(c.name for c in train_clips), "val_clips": sorted(c.name for c in val_clips),
        "train_frames": int(sum(c.num_frames for c in train_clips)),
        "val_frames": int(sum(c.num_frames for c in val_clips))}, indent=1))


def load_checkpoint(out: Path, resume: bool) -> tuple[Path, dict | None]:
    """-> (path of ``last.pt``, its contents when ``resume`` and it exists, else None)."""
    ck_path = out / CHECKPOINT
    return ck_path, (torch.load(ck_path, weights_only=False) if resume and ck_path.exists() else None)


def data_rng(seed: int, ck: dict | None) -> np.random.Generator:
    """The data RNG; a resumed run draws new data (seed + 1000 x epoch)."""
    return np.random.default_rng(seed + (1000 * ck["epoch"] if ck else 0))


def set_lr(optimizers: Iterable[torch.optim.Optimizer], lr: float) -> None:
    for o in optimizers:
        for g in o.param_groups:
            g["lr"] = lr


class TrainingRun:
    """Epoch counter, training time (wall and CPU), history and the ``--minutes`` budget of one run.

    Made after the networks (their initialisation draws from the torch RNG); from a checkpoint it restores
    the counters, the history and the torch RNG state. ``steps`` runs one epoch's steps under the budget."""

    def __init__(self, epochs: int, minutes: float | None, clock: str, ck: dict | None = None):
        self.epochs, self.clock = epochs, clock
        self.budget_s = minutes * 60.0 if minutes else None
        self.epoch, self.elapsed, self.cpu, self.history = 0, 0.0, 0.0, []
        if ck:
            self.epoch, self.elapsed, self.cpu, self.history = ck["epoch"], ck["elapsed"], ck["cpu"], ck["history"]
            torch.set_rng_state(ck["torch_rng"])
            print(f"resumed at epoch {self.epoch}, {self.elapsed / 60:.1f} min trained", flush=True)
        self.stop = self.budget_s is not None and self.used() >= self.budget_s
        self.acc: dict[str, float] = {}
        self.n = 0
        self.bar = None

    def used(self) -> float:
        """Training seconds as ``--clock`` counts them."""
        return self.cpu if self.clock == "cpu" else self.elapsed

    def progress(self) -> float:
        """The schedule's progress: the larger of epoch / epochs and used / budget, at most 1."""
        p = self.epoch / self.epochs
        return min(max(p, self.used() / self.budget_s) if self.budget_s else p, 1.0)

    def running(self) -> bool:
        return self.epoch < self.epochs and not self.stop

    def steps(self, steps_per_epoch: int, quiet: bool) -> Iterator[None]:
        """One epoch: yields once a step, counts the step's wall and CPU time after it, ends early (and for
        good) when the budget is used up; then the epoch is counted."""
        from tqdm import tqdm
        self.acc, self.n = {}, 0
        t0, c0 = time.time(), time.process_time()
        self.bar = tqdm(range(steps_per_epoch), desc=f"epoch {self.epoch + 1}", leave=False, disable=quiet)
        for _ in self.bar:
            yield
            now, cnow = time.time(), time.process_time()
            self.elapsed += now - t0
            self.cpu += cnow - c0
            t0, c0 = now, cnow
            if self.budget_s and self.used() >= self.budget_s:
                self.stop = True
                break
        self.epoch += 1

    def record(self, parts: dict[str, float], **postfix: str) -> None:
        """Adds a step's loss parts to the epoch's running means; ``postfix`` goes on the progress bar."""
        for k, val in parts.items():
            self.acc[k] = self.acc.get(k, 0.0) + val
        self.n += 1
        self.bar.set_postfix(**postfix)

    def end_epoch(self, lr: float, val: dict, **extra) -> dict:
        """Appends the epoch's history entry (``extra`` after ``lr``) and returns it."""
        h = {"epoch": self.epoch, "elapsed_s": self.elapsed, "cpu_s": self.cpu, "lr": lr, **extra,
             "train": {k: v / max(self.n, 1) for k, v in self.acc.items()}, "val": val}
        self.history.append(h)
        return h

    def status(self) -> str:
        """The head of an epoch's log line: ``epoch E M min (cpu C)``."""
        return f"epoch {self.epoch} {self.elapsed / 60:.1f} min (cpu {self.cpu / 60:.1f})"

    def save_checkpoint(self, path: Path, states: dict, config: dict, **extra) -> None:
        """``last.pt``: the networks' and optimisers' ``states``, the counters, history, config, torch RNG."""
        torch.save({**states, "epoch": self.epoch, "elapsed": self.elapsed, "cpu": self.cpu, "history": self.history,
                    "config": config, "torch_rng": torch.get_rng_state(), **extra}, path)

    def meta(self, val: dict, **extra) -> dict:
        """The metadata saved with the weights."""
        return {"epoch": self.epoch, "elapsed_s": self.elapsed, "cpu_s": self.cpu, "val": val, **extra}

    def write_history(self, out: Path) -> None:
        (out / HISTORY).write_text(json.dumps(self.history, indent=1))

    def done(self, weights: Path) -> None:
        print(f"done: {self.epoch} epochs, {self.elapsed / 60:.1f} min ({self.cpu / 60:.1f} CPU min); weights {weights}")
