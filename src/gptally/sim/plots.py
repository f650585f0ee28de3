"""Figs. 5.2-5.5 redrawn from simulated runs: distance, SI and end-effector speed over time.

One line per GPT_f (per run), three panels stacked: the distance between the arm and the
closest human body part, the Safety Index (with the stop threshold SI = 0.2) and the TCP
speed. matplotlib is optional (``pip install 'gptally[plot]'``).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from gptally.plots import require_matplotlib
from gptally.sim.runner import SimulationResult

__all__ = ["layout_figure"]


def layout_figure(
    results: Sequence[SimulationResult],
    path: str | Path | None = None,
    *,
    title: str | None = None,
    stop_si: float = 0.2,
) -> Any:
    """Draw distance, SI and EE speed against time, one line per run (Figs. 5.2-5.5).

    Args:
        results: runs of one layout (typically GPT_f = 0.5, 1.0, 1.5).
        path: where to save the figure (PNG); None only returns it.
        title: the figure title (default: the layout number).
        stop_si: SI below which the arm stops (drawn as a dashed line).

    Returns:
        The matplotlib ``Figure``.

    Raises:
        BackendNotInstalledError: matplotlib is not installed.
    """
    plt = require_matplotlib()
    fig, axes = plt.subplots(3, 1, figsize=(8.0, 8.0), sharex=True, layout="constrained")
    for result in results:
        series = result.series
        t = series.column("time")
        end = "" if result.completed else " (TIMEOUT)"
        label = f"GPT_f = {result.gpt_factor:g}{end}"
        axes[0].plot(t, series.column("distance"), label=label, linewidth=1.1)
        axes[1].plot(t, series.column("si"), label=label, linewidth=1.1)
        axes[2].plot(t, series.column("ee_speed"), label=label, linewidth=1.1)
    axes[1].axhline(stop_si, color="grey", linestyle="--", linewidth=0.8)
    axes[0].set_ylabel("distance to closest\nhuman part [m]")
    axes[1].set_ylabel("Safety Index [-]")
    axes[1].set_ylim(0.0, 1.02)
    axes[2].set_ylabel("end-effector\nspeed [m/s]")
    axes[2].set_xlabel("time [s]")
    axes[0].legend(loc="upper right", fontsize="small")
    layouts = sorted({r.layout for r in results})
    fig.suptitle(title or "Layout " + ", ".join(str(n) for n in layouts) + " (simulated)")
    if path is not None:
        fig.savefig(path, dpi=110)
        plt.close(fig)
    return fig
