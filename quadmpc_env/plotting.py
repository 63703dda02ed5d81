"""Figures of a flight in the style of the paper's Figs. 5-10 (matplotlib, Agg backend, PNG files)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from quadmpc_env.flight import Flight
    from quadmpc_env.trajectories import Trajectory


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def plot_timeseries(flight: Flight, path: str | Path, title: str | None = None) -> Path:
    """Figs. 5/7/9: x, y, z and phi, theta, psi against their references; returns the PNG path."""
    plt = _pyplot()
    fig, axes = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    labels = [("x [m]", "phi [rad]"), ("y [m]", "theta [rad]"), ("z [m]", "psi [rad]")]
    for i in range(3):
        ax = axes[i, 0]
        ax.plot(flight.t, flight.reference[:, i], "k--", lw=1.2, label="reference")
        ax.plot(flight.t, flight.position[:, i], "C0", lw=1.0, label="actual")
        ax.set_ylabel(labels[i][0])
        ax = axes[i, 1]
        ax.plot(flight.t, flight.attitude_ref[:, i], "k--", lw=1.0, label="reference")
        ax.plot(flight.t, flight.attitude[:, i], "C1", lw=1.0, label="actual")
        ax.set_ylabel(labels[i][1])
    axes[0, 0].legend(loc="best", fontsize=8)
    axes[0, 1].legend(loc="best", fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    m = flight.metrics
    fig.suptitle(
        title
        or f"{flight.trajectory}: fitness {m['fitness']:.2f} (sampled every {m['sample_period']} s), "
        f"RMSE {m['rmse']:.3f} m"
        + (f", DIVERGED: {m['crash_reason']}" if m["crashed"] else "")
    )
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def plot_path3d(flight: Flight, path: str | Path, title: str | None = None) -> Path:
    """Figs. 6/8/10: the 3-D path against the reference; returns the PNG path."""
    plt = _pyplot()
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    r = flight.reference
    p = flight.position
    ax.plot(r[:, 0], r[:, 1], r[:, 2], "k--", lw=1.2, label="reference")
    ax.plot(p[:, 0], p[:, 1], p[:, 2], "C0", lw=1.0, label="actual")
    ax.scatter([p[0, 0]], [p[0, 1]], [p[0, 2]], c="C3", s=20, label="start")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.legend(loc="best", fontsize=8)
    ax.set_title(title or f"{flight.trajectory}: 3-D path")
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def plot_inputs(flight: Flight, path: str | Path, title: str | None = None) -> Path:
    """The four inputs U1..U4 against their saturation limits (U1B, +-U2B..U4B), and the position error norm."""
    plt = _pyplot()
    fig, axes = plt.subplots(5, 1, figsize=(10, 10), sharex=True)
    p = flight.params.to_dict()
    limits = [(0.0, p.get("U1B")), *((-p[n], p[n]) if n in p else (None, None) for n in ("U2B", "U3B", "U4B"))]
    names = ("U1 [N]", "U2 [N m]", "U3 [N m]", "U4 [N m]")
    for i, ax in enumerate(axes[:4]):
        ax.plot(flight.t, flight.inputs[:, i], "C0", lw=0.9)
        lo, hi = limits[i]
        for v in (lo, hi):
            if v is not None:
                ax.axhline(v, color="C3", ls="--", lw=0.8)
        ax.set_ylabel(names[i])
        ax.grid(True, alpha=0.3)
    err = np.linalg.norm(flight.position - flight.reference, axis=1)
    axes[4].plot(flight.t, err, "k", lw=0.9)
    axes[4].set_ylabel("|error| [m]")
    axes[4].set_yscale("log" if np.nanmin(err[1:]) > 0 else "linear")
    axes[4].set_xlabel("t [s]")
    axes[4].grid(True, alpha=0.3)
    axes[0].set_title(title or f"{flight.trajectory}: inputs against their limits (dashed), and the tracking error")
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def render_frame(flight: Flight, width: int = 800, height: int = 400) -> np.ndarray:  # type: ignore[type-arg]
    """An RGB frame ``(height, width, 3)`` uint8 of a flight: the 3-D path against the reference, and the attitude."""
    plt = _pyplot()
    fig = plt.figure(figsize=(width / 100, height / 100), dpi=100)
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    r, pos = flight.reference, flight.position
    ax.plot(r[:, 0], r[:, 1], r[:, 2], "k--", lw=1.0, label="reference")
    ax.plot(pos[:, 0], pos[:, 1], pos[:, 2], "C0", lw=1.0, label="flown")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("z")
    ax.legend(loc="upper left", fontsize=7)
    ax2 = fig.add_subplot(1, 2, 2)
    for i, name in enumerate(("roll", "pitch", "yaw")):
        ax2.plot(flight.t, flight.attitude[:, i], f"C{i}", lw=0.8, label=name)
    ax2.set_xlabel("t [s]")
    ax2.set_ylabel("attitude [rad]")
    ax2.legend(fontsize=7)
    m = flight.metrics
    status = " (diverged)" if m["crashed"] else ""
    fig.suptitle(f"{flight.trajectory}: fitness {m['fitness']:.3g}{status}", fontsize=9)
    fig.tight_layout()
    fig.canvas.draw()
    frame = np.asarray(fig.canvas.buffer_rgba())[:, :, :3].copy()
    plt.close(fig)
    return frame


def render_reference(trajectory: Trajectory, width: int = 800, height: int = 400) -> np.ndarray:  # type: ignore[type-arg]
    """An RGB frame of a trajectory before any flight: its 3-D reference path."""
    plt = _pyplot()
    fig = plt.figure(figsize=(width / 100, height / 100), dpi=100)
    ax = fig.add_subplot(1, 1, 1, projection="3d")
    t = np.linspace(0.0, trajectory.duration, 500)
    r = trajectory.position(t)
    ax.plot(r[:, 0], r[:, 1], r[:, 2], "k--", lw=1.0, label="reference")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("z")
    ax.legend(loc="upper left", fontsize=7)
    fig.suptitle(f"{trajectory.name}: not flown yet", fontsize=9)
    fig.tight_layout()
    fig.canvas.draw()
    frame = np.asarray(fig.canvas.buffer_rgba())[:, :, :3].copy()
    plt.close(fig)
    return frame


def finite_rows(a: np.ndarray) -> np.ndarray:  # type: ignore[type-arg]
    """Rows of ``a`` without NaN (recorded arrays of a divergent flight end early)."""
    rows: np.ndarray = a[np.all(np.isfinite(a), axis=1)]  # type: ignore[type-arg]
    return rows


__all__ = ["plot_inputs", "plot_path3d", "plot_timeseries", "render_frame", "render_reference"]
