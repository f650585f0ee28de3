"""The thesis's published figures, shipped as package data (``gptally/data/thesis/``).

* ``table_5_1.json`` -- Table 5.1: twelve utterances, GPT-4's GPT_f, the user study's mean
  and standard deviation (Section 5.1.1), and the RMSE the text reports (0.144).
* ``emergent.json`` -- Tables 5.6-5.8: GPT-4's decision in the 24 states of Section 4.4
  with no condition, the ambiguous condition and the contradictory one (Section 5.2.2).
* :func:`table_5_5` -- Table 5.5 (Section 5.2.1): GPT-4's mean balanced accuracy, execution
  time and tokens per decision for the paraphrasing, adjustment and scalability tests (six
  numbers, kept in code below).
* ``table_5_9.json`` -- Table 5.9: the objective-choice prompts with the Error and Var of
  Eq. 5.1 (Section 5.3.2), the 25-cube scene gptally reconstructs, and gptally's geometric
  ground truth (the thesis does not print its users' answers).

Source: *GPTAlly: A Safety-Oriented System for Human-Robot Collaboration based on
Foundation Models*, master thesis, Ecole polytechnique de Louvain (UCLouvain), Chapter 5.
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass
from importlib import resources
from typing import Any

from gptally.decision.decision import Decision

__all__ = [
    "EMERGENT_RUNS",
    "EmergentTable",
    "ObjectiveCase",
    "ObjectiveTable",
    "Table51Row",
    "Table55Column",
    "emergent_tables",
    "load_thesis_json",
    "objective_table",
    "table_5_1",
    "table_5_1_reported_rmse",
    "table_5_5",
]

#: The three emergent-property runs, in the thesis's order (Tables 5.6, 5.7, 5.8).
EMERGENT_RUNS: tuple[str, str, str] = ("no_condition", "ambiguous", "contradictory")

Point2 = tuple[float, float]
Point3 = tuple[float, float, float]


@functools.cache
def load_thesis_json(name: str) -> Any:
    """The decoded ``gptally/data/thesis/NAME`` (cached; treat as read-only)."""
    resource = resources.files("gptally") / "data" / "thesis" / name
    return json.loads(resource.read_text(encoding="utf-8"))


@dataclass(frozen=True)
class Table51Row:
    """One row of Table 5.1.

    Attributes:
        id: ``"P1"`` .. ``"P12"``.
        prompt: the user's words.
        gpt4: GPT-4's GPT_f.
        user_mean: mean GPT_f of the user study.
        user_std: its standard deviation.
    """

    id: str
    prompt: str
    gpt4: float
    user_mean: float
    user_std: float


def table_5_1() -> tuple[Table51Row, ...]:
    """The twelve rows of Table 5.1, in order."""
    rows = load_thesis_json("table_5_1.json")["rows"]
    return tuple(
        Table51Row(
            str(r["id"]),
            str(r["prompt"]),
            float(r["gpt4"]),
            float(r["user_mean"]),
            float(r["user_std"]),
        )
        for r in rows
    )


def table_5_1_reported_rmse() -> float:
    """The RMSE of GPT-4 against the user means that Section 5.1.1 reports (0.144)."""
    return float(load_thesis_json("table_5_1.json")["reported_rmse_gpt4"])


@dataclass(frozen=True)
class EmergentTable:
    """GPT-4's 24 answers for one emergent-property run.

    Attributes:
        name: ``"no_condition"``, ``"ambiguous"`` or ``"contradictory"``.
        table: the thesis's table number (``"5.6"``).
        condition: the user's condition ("" for none).
        decisions: GPT-4's decision per state, in the order of
            :func:`gptally.decision.decision_states` (action, band, layout).
        keys: (action, distance band, layout) per state, as the table prints them.
    """

    name: str
    table: str
    condition: str
    decisions: tuple[Decision, ...]
    keys: tuple[tuple[str, int, int], ...]


def emergent_tables() -> dict[str, EmergentTable]:
    """Tables 5.6-5.8 by run name."""
    runs = load_thesis_json("emergent.json")["runs"]
    out: dict[str, EmergentTable] = {}
    for name in EMERGENT_RUNS:
        run = runs[name]
        rows = run["rows"]
        out[name] = EmergentTable(
            name=name,
            table=str(run["table"]),
            condition=run["condition"] or "",
            decisions=tuple(Decision.from_label(r["decision"]) for r in rows),
            keys=tuple((str(r["action"]), int(r["distance_band"]), int(r["layout"])) for r in rows),
        )
    return out


@dataclass(frozen=True)
class ObjectiveCase:
    """One prompt of Table 5.9.

    Attributes:
        prompt: the user's request.
        thesis_error_m: Eq. 5.1's error of GPT-4's choice [m].
        thesis_var_m2: Var(x_gt + y_gt) of the users' answers [m^2].
        ground_truth: gptally's geometric ground truth, (x, y) of the blocks that satisfy
            the words [m]; None when undefined.
        reading: the rule that gave the ground truth, in words.
    """

    prompt: str
    thesis_error_m: float | None
    thesis_var_m2: float | None
    ground_truth: tuple[Point2, ...] | None
    reading: str = ""


@dataclass(frozen=True)
class ObjectiveTable:
    """Table 5.9 and its scene.

    Attributes:
        blocks: the 25 cubes (x, y, z) [m], in the order Prompt 6 lists them.
        end_effector: where the arm stopped [m].
        user_position: the user [m].
        robot_base: the robot base [m].
        cases: the prompts.
    """

    blocks: tuple[Point3, ...]
    end_effector: Point3
    user_position: Point3
    robot_base: Point3
    cases: tuple[ObjectiveCase, ...]


def _p3(value: Any) -> Point3:
    return (float(value[0]), float(value[1]), float(value[2]))


def objective_table() -> ObjectiveTable:
    """Table 5.9 with gptally's 25-cube scene."""
    data = load_thesis_json("table_5_9.json")
    scene = data["scene"]
    cases = tuple(
        ObjectiveCase(
            prompt=str(r["prompt"]),
            thesis_error_m=float(r["thesis_error_m"]),
            thesis_var_m2=float(r["thesis_var_m2"]),
            ground_truth=tuple((float(p[0]), float(p[1])) for p in r["ground_truth"]),
            reading=str(r.get("ground_truth_reading", "")),
        )
        for r in data["rows"]
    )
    return ObjectiveTable(
        blocks=tuple(_p3(b) for b in scene["blocks"]),
        end_effector=_p3(scene["end_effector"]),
        user_position=_p3(scene["user_position"]),
        robot_base=_p3(scene["robot_base"]),
        cases=cases,
    )


@dataclass(frozen=True)
class Table55Column:
    """One column of Table 5.5 (GPT-4, Prompt 3 at every state).

    Attributes:
        suite: gptally's suite name (``"paraphrasing"``, ``"adjustment"``, ``"scalability"``).
        heading: the thesis's column heading.
        balanced_accuracy: mean balanced accuracy [-].
        time_s: mean execution time per decision [s].
        time_std_s: its standard deviation [s].
        tokens: mean tokens per decision [-].
        tokens_std: its standard deviation [-].
        thesis_list: True when gptally's suite is the thesis's own condition list (only
            adjustment: Appendix 8.3, Table 8.1); the other two lists are not printed in the
            thesis, so gptally's suites of those names are its own.
    """

    suite: str
    heading: str
    balanced_accuracy: float
    time_s: float
    time_std_s: float
    tokens: float
    tokens_std: float
    thesis_list: bool


_TABLE_5_5 = (
    Table55Column("paraphrasing", "Lexical variation", 0.79, 0.82, 0.50, 649.5, 54.0, False),
    Table55Column("adjustment", "Condition adjustment", 0.85, 0.83, 0.46, 658.4, 54.3, True),
    Table55Column("scalability", "Condition scalability", 0.70, 0.87, 0.50, 660.2, 54.7, False),
)


def table_5_5() -> dict[str, Table55Column]:
    """Table 5.5 of the thesis (Section 5.2.1), by gptally suite name."""
    return {c.suite: c for c in _TABLE_5_5}
