"""Figures like the paper's: x(t)/y(t) per controller, top-down paths, reach-planning activity.

Every function takes arrays, writes one PNG (matplotlib Agg backend, no display needed) and
returns its path.  Coordinates are the table frame W in cm.
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping, Optional, Sequence, Union

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from neucf_hw.geometry import START_CM, TABLE_SIZE_CM  # noqa: E402

PathLike = Union[str, Path]
Trajectory = tuple[Sequence[float], Sequence[float], Sequence[float]]  # t, x, y
BEACON_COLOURS = {"target": "tab:orange", "stop": "tab:green"}


def _save(fig: "plt.Figure", path: PathLike) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return p


MARKER_COLOURS_LIGHT = ("tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:olive")
MARKER_COLOURS_DARK = ("white", "tab:red", "orange", "cyan", "magenta")  # on the viridis image


def _markers(ax: "plt.Axes", markers: Optional[Mapping[str, float]],
             colours: Sequence[str] = MARKER_COLOURS_LIGHT) -> None:
    for i, (label, t) in enumerate((markers or {}).items()):
        ax.axvline(t, color=colours[i % len(colours)], ls="--", lw=1.5, label=label)


def plot_xy_time(trajectories: Mapping[str, Trajectory], path: PathLike, *, title: str = "",
                 markers: Optional[Mapping[str, float]] = None) -> Path:
    """One panel per controller (key) with x(t) and y(t); optional vertical event markers."""
    if not trajectories:
        raise ValueError("no trajectories to plot")
    n = len(trajectories)
    fig, axes = plt.subplots(1, n, figsize=(4.5 * n, 3.2), sharey=True, squeeze=False)
    for ax, (name, (t, x, y)) in zip(axes[0], trajectories.items()):
        ax.plot(t, x, label="x")
        ax.plot(t, y, label="y")
        _markers(ax, markers)
        ax.set_title(name)
        ax.set_xlabel("time (s)")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("position (cm)")
    axes[0][0].legend(loc="best", fontsize=8)
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def plot_paths_topdown(paths: Mapping[str, tuple[Sequence[float], Sequence[float]]], path: PathLike, *,
                       beacons: Sequence[tuple[str, tuple[float, float], str]] = (),
                       start_cm: Optional[tuple[float, float]] = START_CM,
                       table_cm: tuple[float, float] = TABLE_SIZE_CM, title: str = "") -> Path:
    """Top-down view of the table (W frame as the camera sees it: +x to the left, +y up).

    paths: label -> (x, y).  beacons: (kind "target"/"stop", (x, y), label); drawn as 7.5 cm balls.
    """
    fig, ax = plt.subplots(figsize=(5.2, 4.9))
    W, H = table_cm
    ax.plot([0, W, W, 0, 0], [0, 0, H, H, 0], color="k", lw=1.5)
    for kind, (bx, by), label in beacons:
        ax.add_patch(plt.Circle((bx, by), 3.75, color=BEACON_COLOURS.get(kind, "grey"), alpha=0.5))
        ax.annotate(label, (bx, by), ha="center", va="center", fontsize=8)
    for i, (label, (x, y)) in enumerate(paths.items()):
        ax.plot(x, y, color=f"C{i}", lw=1.5, label=label)
        ax.plot(x[-1], y[-1], "x", color=f"C{i}")
    if start_cm is not None:
        ax.plot(*start_cm, "ks", ms=5, label="start")
    ax.set_xlim(W + 1, -1)  # W's +x points to the camera's left
    ax.set_ylim(-1, H + 1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (cm)")
    ax.set_ylabel("y (cm)")
    ax.legend(loc="lower left", fontsize=7)
    if title:
        ax.set_title(title)
    return _save(fig, path)


def plot_activity(activity: np.ndarray, t: Sequence[float], path: PathLike, *,
                  directions_deg: Optional[Sequence[float]] = None,
                  markers: Optional[Mapping[str, float]] = None, surface: bool = False,
                  title: str = "") -> Path:
    """Reach-planning field activity, shape (n_neurons, n_times) (e.g. 181 x T).

    Image (default) or 3-D surface; markers: label -> time (target onset, movement onset,
    stop/switch cue) drawn as vertical lines / planes.
    """
    A = np.asarray(activity, float)
    tt = np.asarray(t, float)
    if A.ndim != 2 or A.shape[1] != tt.size:
        raise ValueError(f"activity must be (n_neurons, len(t)) = (*, {tt.size}), got {A.shape}")
    d = np.asarray(directions_deg, float) if directions_deg is not None else np.linspace(0, 180, A.shape[0])
    if d.size != A.shape[0]:
        raise ValueError(f"directions_deg has {d.size} entries for {A.shape[0]} neurons")
    if surface:
        fig = plt.figure(figsize=(6.5, 4.5))
        ax = fig.add_subplot(projection="3d")
        step_t = max(1, tt.size // 200)
        step_d = max(1, d.size // 90)
        T, D = np.meshgrid(tt[::step_t], d[::step_d])
        ax.plot_surface(T, D, A[::step_d, ::step_t], cmap="viridis", linewidth=0, antialiased=False)
        top = float(np.nanmax(A)) if A.size else 1.0
        for i, (label, tm) in enumerate((markers or {}).items()):
            ax.plot([tm, tm], [d[0], d[0]], [0, top], color=f"C{i + 3}", lw=2, label=label)
            ax.plot([tm, tm], [d[-1], d[-1]], [0, top], color=f"C{i + 3}", lw=2)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("direction (deg)")
        ax.set_zlabel("activity")
        if markers:
            ax.legend(fontsize=7)
    else:
        fig, ax = plt.subplots(figsize=(6.5, 3.6))
        im = ax.imshow(A, aspect="auto", origin="lower", cmap="viridis",
                       extent=(tt[0], tt[-1], d[0], d[-1]))
        fig.colorbar(im, ax=ax, label="activity")
        _markers(ax, markers, MARKER_COLOURS_DARK)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("preferred direction (deg)")
        if markers:
            ax.legend(loc="upper right", fontsize=7)
    if title:
        ax.set_title(title)
    return _save(fig, path)
