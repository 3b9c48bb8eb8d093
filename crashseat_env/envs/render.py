"""Pictures of an episode: the seat and occupant beside the lumbar-load trace (``rgb_array`` / ``human``).

This module owns rendering only; it reads the simulator's state and a short
history kept by the environment and draws with Matplotlib's Agg backend.
"""
from __future__ import annotations

import numpy as np

from crashseat_env.physics import dynamics as dyn

_SEGMENT_NAMES = ("head", "thorax", "abdomen", "pelvis+thighs", "calf+foot", "seat")
# drawing heights of the bodies at 1 g (m above the floor), for the picture only
_DRAW_Z = np.array([1.25, 0.95, 0.72, 0.55, 0.08, 0.45])
_DRAW_X = np.array([0.0, 0.0, 0.0, 0.0, 0.45, 0.0])


def render_frame(model: dyn.SimModel, state: dyn.SimState, history: list, i: int = 0,
                 size=(8.0, 4.5), dpi: int = 80) -> np.ndarray:
    """An RGB frame (H, W, 3) uint8 of system ``i``: the seat and occupant on the left; on the right the
    delivered absorber force (with the device limit), the lumbar load (with IARV) and the stroke (with the
    end-stop) up to now, from ``history``'s ``(t_s, lumbar_N, stroke_m, force_N)`` rows."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    grid = fig.add_gridspec(3, 2, width_ratios=[1, 1.6])
    ax1 = fig.add_subplot(grid[:, 0])
    traces = [fig.add_subplot(grid[k, 1]) for k in range(3)]
    p = model.params
    y = state.x[i, :dyn.NDOF]
    z = _DRAW_Z + y
    limit = float(p.stroke_limit_m[i])
    seat_top = _DRAW_Z[dyn.SEAT]
    ax1.axhspan(-0.05, 0.0, color="0.4")                       # floor (frame of the floor)
    ax1.plot([-0.25, -0.25], [0.0, seat_top + 0.9], color="0.6", lw=3)   # rail
    ax1.plot([-0.32, -0.18], [seat_top - limit] * 2, color="r", lw=3)    # end-stop
    ax1.add_patch(matplotlib.patches.Rectangle((-0.22, z[dyn.SEAT] - 0.04), 0.4, 0.05, color="0.3"))
    for k, name in enumerate(_SEGMENT_NAMES[:-1]):
        ax1.plot(_DRAW_X[k], z[k], "o", ms=6 + 2 * np.sqrt(model.masses[i, k]), color=f"C{k}")
    ax1.plot(_DRAW_X[:4], z[:4], "-", color="0.5", lw=1)
    ax1.plot([0.0, 0.3, 0.45], [z[dyn.PELVIS], z[dyn.PELVIS] + 0.1, z[dyn.FOOT]], "-", color="0.5", lw=1)
    stroke = -y[dyn.SEAT]
    ax1.text(0.1, 1.68, f"{p.occupant_label[i]}, {p.pulse_name[i]}\nt={1000 * state.t[i]:.0f} ms  "
             f"stroke={round(1000 * stroke)} mm", fontsize=9, ha="center", va="top")   # inside: never clipped
    ax1.set_xlim(-0.5, 0.7)
    ax1.set_ylim(-0.1, 1.7)
    ax1.set_aspect("equal")
    ax1.axis("off")
    h = np.array(history, dtype=np.float64).reshape(-1, 4) if history else np.zeros((0, 4))
    t_ms = 1000 * h[:, 0]
    iarv, fmax = float(p.iarv_N[i]), float(p.mr_max_force_N[i])
    # (column of h, scale to the unit, unit, limit line and its label, colour)
    rows = ((3, 1e-3, "force (kN)", fmax, "device limit", "C2"),
            (1, 1e-3, "lumbar (kN)", iarv, "IARV", "C0"),
            (2, 1e3, "stroke (mm)", limit, "end-stop", "C1"))
    for ax, (col, scale, unit, line, label, colour) in zip(traces, rows):
        top, bottom = line, 0.0
        if len(h):
            ax.plot(t_ms, h[:, col] * scale, color=colour, lw=1.2)
            top = max(top, float(np.nanmax(h[:, col])))
            bottom = min(bottom, float(np.nanmin(h[:, col])))
        ax.axhline(line * scale, color="r", ls="--", lw=0.8)
        ax.text(0.99, 0.04, f"{label} {line * scale:.{0 if scale > 1 else 1}f}", transform=ax.transAxes,
                ha="right", va="bottom", fontsize=7, color="r")
        ax.set_xlim(0, 1000 * max(0.1, state.t[i]))
        ax.set_ylim(1.1 * bottom * scale, 1.1 * top * scale)   # zero, the limit line and the trace inside the axes
        ax.set_ylabel(unit, fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    for ax in traces[:-1]:
        ax.tick_params(labelbottom=False)
    traces[-1].set_xlabel("time (ms)", fontsize=8)
    fig.tight_layout()
    canvas.draw()
    frame = np.asarray(canvas.buffer_rgba())[:, :, :3].copy()
    return frame


_WINDOW = {}


def show(frame: np.ndarray) -> None:
    """Show a frame in a window (``render_mode="human"``); warns once if no display exists."""
    import os

    import gymnasium as gym

    if not os.environ.get("DISPLAY") and os.name != "nt":
        if not _WINDOW.get("warned"):
            gym.logger.warn("render_mode='human' needs a display; none found (use 'rgb_array')")
            _WINDOW["warned"] = True
        return
    import matplotlib.pyplot as plt

    if "im" not in _WINDOW:
        plt.ion()
        fig, ax = plt.subplots()
        ax.axis("off")
        _WINDOW["im"] = ax.imshow(frame)
    else:
        _WINDOW["im"].set_data(frame)
    plt.pause(0.001)
