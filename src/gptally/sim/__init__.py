"""Simulated experiments of Section 4.3: the layouts of Fig. 4.3, a scripted person, runs.

* :mod:`~gptally.sim.layouts` -- the three layouts (cubes, stacks, the user), in one place.
* :mod:`~gptally.sim.human` -- the person following Alg. 3 / Alg. 4 with minimum-jerk hands.
* :mod:`~gptally.sim.task` -- the robot's pick-and-place / hand-over task.
* :mod:`~gptally.sim.runner` -- :func:`simulate`: one run and its metrics (Tables 5.2-5.4).
* :mod:`~gptally.sim.thesis` -- the thesis's published values, for the side-by-side table.
* :mod:`~gptally.sim.sweep` -- every layout x GPT_f, on all cores.
* :mod:`~gptally.sim.plots` -- Figs. 5.2-5.5 redrawn.
"""

from gptally.sim.human import HandMove, ScriptedHuman, minimum_jerk
from gptally.sim.layouts import CUBE_SIZE, LAYOUTS, USER_POSE, Layout, get_layout
from gptally.sim.plots import layout_figure
from gptally.sim.runner import SimulationConfig, SimulationResult, check_gpt_factor, simulate
from gptally.sim.sweep import DEFAULT_GPT_FACTORS, SweepJob, run_sweep, sweep_table
from gptally.sim.task import StackingTask, Waypoint
from gptally.sim.thesis import THESIS_RESULTS, ThesisResult, thesis_result

__all__ = [
    "CUBE_SIZE",
    "DEFAULT_GPT_FACTORS",
    "LAYOUTS",
    "THESIS_RESULTS",
    "USER_POSE",
    "HandMove",
    "Layout",
    "ScriptedHuman",
    "SimulationConfig",
    "SimulationResult",
    "StackingTask",
    "SweepJob",
    "ThesisResult",
    "Waypoint",
    "check_gpt_factor",
    "get_layout",
    "layout_figure",
    "minimum_jerk",
    "run_sweep",
    "simulate",
    "sweep_table",
    "thesis_result",
]
