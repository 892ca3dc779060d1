"""Plain plotting functions for evaluation figures (PNG, matplotlib's Agg canvas; no pyplot state).

No ROS and no gm types: inputs are numpy arrays, so any tool can reuse them.

* `plot_birds_eye`: trajectories seen from above (world x-y, z up, docs/CONVENTIONS.md).
* `plot_error_over_time`: per-frame error series against frame index (or seconds).

NaN rows (frames without an estimate) leave gaps in the lines instead of being bridged.
"""
from __future__ import annotations

import pathlib
from typing import Iterable, Mapping

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

FIGSIZE_IN = (7.0, 6.0)
"""Figure size (width, height) in inches."""

ERROR_FIGSIZE_IN = (8.0, 4.0)
"""Figure size of the error-over-time plot, inches."""

DPI = 120
"""Resolution of written PNGs, dots per inch."""

START_MARKER_SIZE = 7.0
"""Size (points) of the marker at the first finite point of every trajectory."""

LINE_WIDTH = 1.5
"""Line width (points) of trajectories and error series."""


def _new_figure(size) -> Figure:
    fig = Figure(figsize=size, dpi=DPI)
    FigureCanvasAgg(fig)  # attach the Agg canvas explicitly: no global backend is touched
    return fig


def _save(fig: Figure, path) -> pathlib.Path:
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, format="png")
    return path


def plot_birds_eye(path, trajectories: Mapping[str, np.ndarray], *, title: str = "",
                   styles: Mapping[str, dict] | None = None,
                   markers: Mapping[str, tuple[np.ndarray, dict]] | None = None,
                   arrows: Iterable[tuple[np.ndarray, np.ndarray, dict]] = (),
                   mark_end: bool = False) -> pathlib.Path:
    """Bird's-eye view (world x right, y up on the page) of several trajectories; writes a PNG.

    path: output file (.png); parent folders are created.
    trajectories: label -> (T, 2) or (T, 3) positions in metres (world frame; only x and y
        are drawn). Rows with NaN break the line. Empty or all-NaN entries are skipped.
    styles: optional label -> matplotlib line keyword arguments (color, linestyle, ...).
    markers: optional label -> ((M, 2|3) points, matplotlib keyword arguments, e.g. marker, color):
        single points (e.g. frames without a detection), no line; non-finite points are skipped.
    arrows: optional (origins (M, 2|3), vectors (M, 2|3) in metres, arrowprops keyword arguments)
        groups, e.g. viewing directions; rows with a non-finite or zero vector are skipped.
    mark_end: also mark the last finite point of each trajectory (a square).
    The axes have equal scale, so shapes and distances are not distorted. A dot marks the
    first finite point of each trajectory. Returns the written path.
    """
    fig = _new_figure(FIGSIZE_IN)
    ax = fig.add_subplot(1, 1, 1)
    drawn = 0
    for label, pts in trajectories.items():
        pts = _xy_points(label, pts)
        finite = np.isfinite(pts).all(axis=1)
        if not finite.any():
            continue
        style = {"linewidth": LINE_WIDTH, **dict((styles or {}).get(label, {}))}
        (line,) = ax.plot(pts[:, 0], pts[:, 1], label=label, **style)
        ends = (np.argmax(finite), len(finite) - 1 - np.argmax(finite[::-1]))
        for end, marker in zip(ends, ("o", "s") if mark_end else ("o",)):
            ax.plot(pts[end, 0], pts[end, 1], marker, color=line.get_color(), markersize=START_MARKER_SIZE)
        drawn += 1
    for label, (pts, style) in (markers or {}).items():
        pts = _xy_points(label, pts)
        pts = pts[np.isfinite(pts).all(axis=1)]
        if len(pts):
            ax.plot(pts[:, 0], pts[:, 1], linestyle="none", label=label, **{"marker": "o", **dict(style)})
            drawn += 1
    for origins, vectors, style in arrows:
        o, v = _xy_points("arrow origins", origins), _xy_points("arrow vectors", vectors)
        keep = np.isfinite(o).all(axis=1) & np.isfinite(v).all(axis=1) & (np.linalg.norm(v, axis=1) > 0)
        for (x, y), (dx, dy) in zip(o[keep], v[keep]):
            ax.annotate("", xy=(x + dx, y + dy), xytext=(x, y), arrowprops={"arrowstyle": "->", "lw": 1, **style})
    ax.set_xlabel("world x (m)")
    ax.set_ylabel("world y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    if drawn:
        ax.legend(loc="best", fontsize="small")
    ax.set_title(title or "bird's-eye view (dot: first frame)")
    return _save(fig, path)


def _xy_points(label: str, pts) -> np.ndarray:
    """(T, 2) or (T, 3) positions -> (T, 2) float x, y; anything else is a ValueError naming ``label``."""
    pts = np.asarray(pts, dtype=float)
    if pts.ndim != 2 or pts.shape[1] < 2:
        raise ValueError(f"plot_birds_eye: {label!r} must have shape (T, 2) or (T, 3), got {pts.shape}")
    return pts[:, :2]


def plot_error_over_time(path, frame_index, series: Mapping[str, np.ndarray], *, fps: float | None = None,
                         title: str = "", ylabel: str = "position error (mm)") -> pathlib.Path:
    """Per-frame error series over time; writes a PNG.

    frame_index: (T,) frame indices shared by every series.
    series: label -> (T,) values (NaN = no value for that frame, drawn as a gap).
    fps: when given, the x axis is seconds (frame_index / fps) instead of frame index.
    Returns the written path.
    """
    x = np.asarray(frame_index, dtype=float).ravel()
    if fps is not None:
        if not fps > 0:
            raise ValueError(f"plot_error_over_time: fps must be positive, got {fps}")
        x = x / fps
    fig = _new_figure(ERROR_FIGSIZE_IN)
    ax = fig.add_subplot(1, 1, 1)
    drawn = 0
    for label, values in series.items():
        y = np.asarray(values, dtype=float).ravel()
        if y.shape != x.shape:
            raise ValueError(f"plot_error_over_time: {label!r} has {y.shape[0]} values for {x.shape[0]} frames")
        if not np.isfinite(y).any():
            continue
        ax.plot(x, y, label=label, linewidth=LINE_WIDTH)
        drawn += 1
    ax.set_xlabel("time (s)" if fps is not None else "frame index")
    ax.set_ylabel(ylabel)
    ax.set_ylim(bottom=0.0)
    ax.grid(True, alpha=0.3)
    if drawn:
        ax.legend(loc="best", fontsize="small")
    else:
        ax.text(0.5, 0.5, "no finite values", transform=ax.transAxes, ha="center", va="center")
    ax.set_title(title or "error over time")
    return _save(fig, path)
