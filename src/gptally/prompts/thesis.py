"""Prompts 1-6 of the thesis (Appendix 8.1-8.4), version ``thesis-1``.

The texts are transcribed from the appendix. Each prompt is split into a ``system``
message (the role paragraph that opens the prompt) and a ``user`` message (the rest: state,
notes, the user's words and the output format); joined with a blank line they give the
thesis text. The example values printed in the appendix (positions, the user's words) are
replaced by the typed arguments of each render function, formatted with
:mod:`gptally.prompts.format`.

Transcription choices (documented deviations, all typographic):

* The appendix is typeset: positions and formulas appear in LaTeX math and the user's
  words in italics. The rendered text uses plain text (``[x: 0.3m, y: 0.0m, z: 0.4m]``,
  ``sqrt(x^2 + y^2 + z^2)``, ``z <= 0``) and no italics markers.
* One formatter is used for every position, so Prompt 4's stack ``[x: 0.3m, y: 0.3, z:
  0.1m]`` and Prompt 6's ``z: 0.1 m`` are printed like every other position.
* Prompt 3 is printed for a robot that is picking; for placing, the first state sentence
  reads "trying to place a block". With no condition, the "Special request from the user"
  section is left out (Tables 5.6's "no condition" runs).
* Prompt 3 as printed does not state the human's position although Eq. 3.5 lists
  P_human; ``human_position`` is therefore optional and, when given, adds one sentence
  (a gptally extension; leave it out to reproduce the thesis).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from gptally._checks import finite_scalar, finite_vectors
from gptally.errors import InvalidInputError
from gptally.llm.base import ChatMessage
from gptally.prompts.base import PromptRegistry, PromptTemplate
from gptally.prompts.format import format_distance, format_duration, format_number, format_point

__all__ = [
    "DECISION",
    "FULL_WITHDRAWAL",
    "GPT_FACTOR",
    "MODIFIED_WITHDRAWAL",
    "OBJECTIVE",
    "PROMPTS",
    "ROUTER",
    "THESIS_VERSION",
    "render_decision",
    "render_full_withdrawal",
    "render_gpt_factor",
    "render_modified_withdrawal",
    "render_objective",
    "render_router",
]

THESIS_VERSION = "thesis-1"

#: Defaults of the thesis's scene: the user and the robot base (Prompts 4-6) [m].
USER_POSITION = (0.7, 0.0, 0.1)
BASE_POSITION = (0.0, 0.0, 0.0)
STACK_POSITION = (0.3, 0.3, 0.1)

Point = Sequence[float]


def _point(name: str, value: Point) -> tuple[float, float, float]:
    array = finite_vectors(name, value)
    if array.shape != (3,):
        raise InvalidInputError(name, value, f"expected one point of shape (3,), got {array.shape}")
    return float(array[0]), float(array[1]), float(array[2])


def _text(name: str, value: str) -> str:
    if not isinstance(value, str):
        raise InvalidInputError(name, value, "expected a string")
    return value.strip()


def _distance(a: Sequence[float], b: Sequence[float]) -> float:
    return math.dist(a, b)


def _messages(system: str, user: str) -> list[ChatMessage]:
    return [ChatMessage("system", system), ChatMessage("user", user)]


# --------------------------------------------------------------------------- Prompt 1
_ROUTER_SYSTEM = (
    "You are a robot stack maker which has to interpret the message from a user and guess "
    "which action he is speaking about."
)
_ROUTER_OUTPUT = (
    "Note on the output process:\n\n"
    "There are 4 possible actions that the user might be referring to: [1] The perception "
    "of safety of the user (with respect to the robot or just his feelings), [2] Condition "
    "on the input for the decision to make (decision is either wait, withdraw or change "
    "objective), [3] Information on the direction where the robot should withdraw (this "
    "withdrawal is where the robot should move to), [4] Information on the direction where "
    "the robot should pick up a block (which block he should pick and/or where). If you "
    "believe that the input has absolutely nothing to do with any of these answers, please "
    "send [5]."
)
_ROUTER_FORMAT = (
    "Output formatting:\n\n"
    "Which action is this prompt describing? Your answer should be only the number of the "
    "action formatted as follows (with no other text): [x] where x is the number of the "
    "action."
)


def render_router(text: str) -> list[ChatMessage]:
    """Prompt 1 (Appendix 8.1): which module an utterance is for.

    Args:
        text: what the user said (the speech transcript).

    Returns:
        The chat messages; the model answers ``[1]``-``[5]`` (safety, condition,
        withdrawal direction, objective, nothing).
    """
    text = _text("text", text)
    user = (
        f"{_ROUTER_OUTPUT}\n\n"
        "Special request from the user:\n\n"
        f"The message of the user is: {text}\n\n"
        f"{_ROUTER_FORMAT}"
    )
    return _messages(_ROUTER_SYSTEM, user)


# --------------------------------------------------------------------------- Prompt 2
_GPT_FACTOR_SYSTEM = (
    "You are a collaborative robot that has as objective to pick up and stack all the blocks "
    "on the table. The robot (you) is working with a human collaborator on the same task and "
    "in the same workspace. The human collaborator is also stacking blocks with the robot. "
    "The human collaborator should give you a sentence that expresses how safe he feels "
    "around robots. Based on that sentence, you need to suggest a safety index that ranges "
    "from 0 to 2. 2 means that the robot is going to act in a very safe way by moving much "
    "slower than usual and 0 is going to make the robot move much quicker than usual."
)
_GPT_FACTOR_NOTE = (
    "Note on the output process:\n\n"
    "The lower the safety index, the less safe the user will be. Similarly, the higher the "
    "safety index, the safer the user will be. If you feel like the user is not in his right "
    "state of mind, you should make sure he is protected and adjust the safety index "
    "accordingly. You should only give 0 or 2 in rare occasions, instead, you should try to "
    "stay in the range of 0.5 to 1.5. But of course, if the user expresses that he wants the "
    "maximum, you should give it to him. For example, Safety Index = 1.0 is a totally "
    "neutral use, someone who is confident could be safety index = 0.8 and someone who is "
    "not confident could be safety index = 1.2."
)
_GPT_FACTOR_FORMAT = (
    "Output formatting:\n\n"
    "What safety index would you suggest for this user? When you answer, only give me the "
    "new value in the format: [x] where x is the safety index and not any other text."
)


def render_gpt_factor(text: str) -> list[ChatMessage]:
    """Prompt 2 (Appendix 8.2): the perceived-safety factor GPT_f in [0, 2].

    Args:
        text: how the user says they feel, e.g. ``"I am very afraid of robots"``.

    Returns:
        The chat messages; the model answers ``[x]`` with x in [0, 2].
    """
    text = _text("text", text)
    user = (
        f"{_GPT_FACTOR_NOTE}\n\n"
        "Special request from the user:\n\n"
        f"The way the user is feeling is: {text}\n\n"
        f"{_GPT_FACTOR_FORMAT}"
    )
    return _messages(_GPT_FACTOR_SYSTEM, user)


# --------------------------------------------------------------------------- Prompt 3
_DECISION_SYSTEM = (
    "You are a collaborative robot that has as objective to pick up and stack all the blocks "
    "on the table. The robot (you) is working with a human collaborator on the same task and "
    "in the same workspace. The human collaborator is also stacking blocks with the robot "
    "(sometimes on the same stack, sometimes not). You are going to get stuck because the "
    "situation is unsafe for the human or because there is an obstacle in your way. Based "
    "on three propositions, you need to decide what is the best possible action. When the "
    "user speaks about blocks, objects, or boxes, they all describe the same object. The end "
    "effector used to collect the boxes is a gripper."
)
_DECISION_NOTE = (
    "Note on the decision-making process:\n\n"
    "A situation that prompts safety concerns is usually due to a close distance between "
    "the human collaborator and the robot end-effector. An increase in the speed of the "
    "robot or the human can also prompt safety concerns. Waiting is advantageous if the "
    "distance with the current objective is rather small. Less than 0.2m is considered very "
    "small. If you have been stuck in a situation for more than 5 seconds, you should not "
    "wait anymore! Switching the objective is advantageous if the distance with other boxes "
    "is smaller than the current distance to the objective."
)
_DECISION_FORMAT = (
    "Decisions possible:\n\n"
    "When you are placing, you should stick to your objective. You need to choose whether "
    "the robot should wait [1], go to an intermediate location, and try again to go to the "
    "objective [2] or try to go for another objective [3]. An intermediate location is "
    "computed via a withdrawal method which is considered to be a safe point. What is the "
    "best decision the robot could make? You need to choose one of the three functions. "
    "Your answer should be only the number of the function formatted as follows (with no "
    "other text): [x] where x is the number of the function."
)


def _box_list(boxes: Sequence[tuple[float, float, float]], ee: Sequence[float]) -> str:
    items = [
        f"box{i}: {format_point(box)} dist = ({format_distance(_distance(box, ee))})"
        for i, box in enumerate(boxes, start=1)
    ]
    return ", ".join(items) + ","


def render_decision(
    *,
    picking: bool,
    objective: Point,
    end_effector: Point,
    remaining_blocks: Sequence[Point],
    time_stopped_s: float,
    condition: str | None = None,
    human_position: Point | None = None,
) -> list[ChatMessage]:
    """Prompt 3 (Appendix 8.3): wait [1], withdraw [2] or change objective [3] (Eq. 3.5).

    Args:
        picking: ``True`` while picking a block, ``False`` while placing (A_flag).
        objective: position of the current objective P_init [m].
        end_effector: position of the end effector P_robot [m].
        remaining_blocks: positions of the *other* blocks on the table ready to be picked
            up, the current objective excluded (P_O_i) [m]; their distances to the end
            effector are computed here.
        time_stopped_s: time since the arm stopped, t_elapsed [s].
        condition: the user's condition in plain language (the "special request"), or
            ``None`` for no condition.
        human_position: the closest human body part P_human [m]; not part of the printed
            thesis prompt (see the module notes), omitted when ``None``.

    Returns:
        The chat messages; the model answers ``[1]``, ``[2]`` or ``[3]``.
    """
    objective_p = _point("objective", objective)
    ee = _point("end_effector", end_effector)
    blocks = [_point(f"remaining_blocks[{i}]", b) for i, b in enumerate(remaining_blocks)]
    elapsed = finite_scalar("time_stopped_s", time_stopped_s)
    if elapsed < 0.0:
        raise InvalidInputError("time_stopped_s", time_stopped_s, "must be >= 0")
    n = len(blocks)
    action = "pick up" if picking else "place"
    left = (
        f"There is currently {n} block left" if n == 1 else f"There are currently {n} blocks left"
    )
    sentences = [
        f"The robot (you) is currently trying to {action} a block.",
        f"The position of the current objective block is: {format_point(objective_p)}.",
        f"The robot has been stuck in this position for: {format_duration(elapsed)}.",
        f"{left} on the table ready to be picked up.",
    ]
    if n:
        sentences.append(
            f"The positions of the {n} objects are the following: {_box_list(blocks, ee)}"
        )
    sentences += [
        "The distance between the end effector of the robot and the current objective is "
        f"{format_distance(_distance(ee, objective_p))}.",
        "The robot is stuck because it is in a dangerous situation which prevents him from "
        "moving closer to the objective.",
        f"The position of the end-effector is {format_point(ee)}.",
    ]
    if human_position is not None:
        human = _point("human_position", human_position)
        sentences.append(f"The position of the closest human body part is {format_point(human)}.")
    parts = ["The current state of the robot is:\n\n" + " ".join(sentences), _DECISION_NOTE]
    if condition is not None and _text("condition", condition):
        parts.append(f"Special request from the user:\n\n{_text('condition', condition)}")
    parts.append(_DECISION_FORMAT)
    return _messages(_DECISION_SYSTEM, "\n\n".join(parts))


# --------------------------------------------------------------------------- Prompt 4
_MODIFIED_WITHDRAWAL_SYSTEM = (
    "You are a robot path planner who has to suggest a new position that the robot is going "
    "to be attracted to based on a language prompt. The reason you are needed is because "
    "there is currently an obstacle in the trajectory that doesn't allow the robot to "
    "continue its current trajectory. This position is called a parking position and it is "
    "considered a safe position."
)
_WITHDRAWAL_REQUEST = (
    "Special request from the user:\n\n"
    "The special request for this prompt that you must follow in addition to the angle "
    "requirement: {request}"
)


def render_modified_withdrawal(
    *,
    request: str,
    parking_position: Point,
    user_position: Point = USER_POSITION,
    base_position: Point = BASE_POSITION,
    stack_position: Point = STACK_POSITION,
) -> list[ChatMessage]:
    """Prompt 4 (Appendix 8.4.1): move the parking position of the withdrawal (Eq. 3.7-3.8).

    Args:
        request: the user's words, e.g. ``"Move toward the left side of the stack!"``.
        parking_position: the current attraction (parking) point P_parking [m].
        user_position: where the user is (P_head) [m].
        base_position: the robot's base [m].
        stack_position: the stack [m].

    Returns:
        The chat messages; the model answers ``[x: X, y: Y, z: Z]`` in metres.
    """
    request = _text("request", request)
    parking = format_point(_point("parking_position", parking_position))
    user_p = format_point(_point("user_position", user_position))
    base = format_point(_point("base_position", base_position))
    stack = format_point(_point("stack_position", stack_position))
    note = (
        "Note on the decision making process:\n\n"
        f"The current position of the attraction point is: {parking}. The user is located in "
        f"{user_p}. This means that if he asks the point to be closer to him, x, y, and z "
        "should be closer to the user location. On the other hand, if he asks to go further "
        "away, the distance should increase. The distance is computed as sqrt(x^2 + y^2 + "
        "z^2). The robot's base is located in front of the user in position: "
        f"{base}. The right side of the user is aligned with an increasing y. His other "
        "side, left, is aligned with a decreasing y. If the user asks to move more to the "
        "left, y should decrease. If the user asks to move more to the right, y should "
        "increase. Similarly, higher means z bigger, and lower means z smaller. It is "
        "important that the point that you suggest doesn't move the robot too close to the "
        f"ground. The ground means z <= 0. There is a stack located in: {stack}. Similarly "
        "to what was explained before, the user might ask about the position relative to the "
        "position of the stack. You must take the position of the stack into account.."
    )
    output = (
        "Output formatting:\n\n"
        "What in your opinion is the best intermediate point for the robot? Your answer "
        "should be only your final proposition of the position formatted as follows (with "
        "no other text): [x: XXX, y: XXX, z: XXX] where XXX are the actual value you need to "
        "give in meters."
    )
    user = "\n\n".join([note, _WITHDRAWAL_REQUEST.format(request=request), output])
    return _messages(_MODIFIED_WITHDRAWAL_SYSTEM, user)


# --------------------------------------------------------------------------- Prompt 5
_FULL_WITHDRAWAL_SYSTEM = (
    "You are a robot path planner who has to suggest an intermediate position (withdrawal "
    "position) where the robot should go before going to the initial goal position. The "
    "reason you are needed is because there is currently an obstacle in the trajectory that "
    "doesn't allow the robot to continue its current trajectory. However, you don't know the "
    "size or the shape. We suppose that the robot is moving in a linear trajectory from the "
    "current point to the objective."
)


def render_full_withdrawal(
    *,
    request: str,
    end_effector: Point,
    obstacle_position: Point,
    phi_lim_rad: float = 1.57,
    min_height_m: float = 0.2,
    user_position: Point = USER_POSITION,
    base_position: Point = BASE_POSITION,
    stack_position: Point = STACK_POSITION,
) -> list[ChatMessage]:
    """Prompt 5 (Appendix 8.4.1): the model suggests the withdrawal point (Eq. 3.9-3.10).

    The obstacle direction d_obs = obstacle - end effector and the distance between them
    are computed here.

    Args:
        request: the user's words, e.g. ``"Move toward the left side of the stack!"``.
        end_effector: position of the end effector P_robot [m].
        obstacle_position: the closest human body part P_human [m].
        phi_lim_rad: the angle limit phi_lim of Eq. 3.9 [rad] (thesis: 1.57).
        min_height_m: the lowest allowed z of the suggested point [m] (thesis: 0.2).
        user_position: where the user is (P_head) [m].
        base_position: the robot's base [m].
        stack_position: the stack [m].

    Returns:
        The chat messages; the model answers ``[x: X, y: Y, z: Z]`` in metres.
    """
    request = _text("request", request)
    ee = _point("end_effector", end_effector)
    obstacle = _point("obstacle_position", obstacle_position)
    phi_lim = finite_scalar("phi_lim_rad", phi_lim_rad)
    if not 0.0 < phi_lim < math.pi:
        raise InvalidInputError("phi_lim_rad", phi_lim_rad, "must lie in (0, pi)")
    z_min = finite_scalar("min_height_m", min_height_m)
    direction = tuple(o - e for o, e in zip(obstacle, ee, strict=True))
    user_p = format_point(_point("user_position", user_position))
    base = format_point(_point("base_position", base_position))
    stack = format_point(_point("stack_position", stack_position))
    state = (
        "The current state of the robot is:\n\n"
        f"The current obstacle direction is: {format_point(direction)}. The position of the "
        f"end-effector is: {format_point(ee)}. The position of the obstacle is: "
        f"{format_point(obstacle)}. The distance between the end-effector and the obstacle "
        f"is: {format_distance(_distance(ee, obstacle))}."
    )
    angle = (
        "Note on the angle and ground restriction:\n\n"
        "Just a reminder, the formula to compute the angle between two 3D vectors is "
        "cos^-1((a . b) / (norm(a) * norm(b))). It is important that when you suggest a new "
        "position, the angle between the direction vector of this new trajectory position "
        "(which is computed as the new position goal - current position of the end-effector) "
        "and the current obstacle direction vector you propose should be bigger than "
        f"{format_number(phi_lim, digits=2)} rad. In other words, it should move in the "
        "opposite direction. You must always check your suggestion with this condition and "
        "if it doesn't meet the requirement, you should suggest another position that "
        "matches this requirement. It is important that the point that you propose doesn't "
        "move the robot too close to the ground as it might be stuck between the obstacle "
        "and the ground. This can be verified with the value in the z axis which must be "
        f"bigger than {format_distance(z_min)}."
    )
    locations = (
        "Note on the user and object locations:\n\n"
        f"The user is located in {user_p}. This means that if he asks the point to be closer "
        "to him, the distance between him and the obstacle should decrease. On the other "
        "hand, if he asks to go further away, the distance should increase. The distance is "
        "computed as sqrt(x^2 + y^2 + z^2). The robot's base is located in front of the user "
        f"in position: {base}. The right side of the user is aligned with an increasing y "
        "(right = y increase). His other side, left, is aligned with a decreasing y (left = y "
        "decrease). Similarly, higher means z bigger, and lower means z smaller. There is a "
        f"stack located in: {stack}. Similarly to what was explained before, the user might "
        "ask about the position relative to the position of the stack. You must take the "
        "position of the stack into account."
    )
    output = (
        "Output formatting:\n\n"
        "What in your opinion is the best intermediate point for the robot? Your answer "
        "should be only your final proposition of the position formatted as follows (with "
        "no other text): [x: X, y: X, z: X] where X are the actual value you need to give in "
        "meters."
    )
    user = "\n\n".join(
        [state, angle, locations, _WITHDRAWAL_REQUEST.format(request=request), output]
    )
    return _messages(_FULL_WITHDRAWAL_SYSTEM, user)


# --------------------------------------------------------------------------- Prompt 6
_OBJECTIVE_SYSTEM = (
    "You are a robot stack maker who has to suggest which cube to collect next. You are "
    "going to be given a natural language input describing the desire of the user regarding "
    "which cube you should be picking next. You will also be provided with the location of "
    "each cube. When the user speaks about blocks, objects, cubes, or boxes, they all "
    "describe the same type of objects."
)


def render_objective(
    *,
    request: str,
    boxes: Sequence[Point],
    end_effector: Point,
    user_position: Point = USER_POSITION,
    base_position: Point = BASE_POSITION,
) -> list[ChatMessage]:
    """Prompt 6 (Appendix 8.4.2): which box to pick next (Eq. 3.11).

    Args:
        request: the user's words, e.g. ``"Take a block between the robot and me!"``.
        boxes: positions of the candidate boxes P_O_i [m]; the model answers their 1-based
            index; distances to the end effector are computed here.
        end_effector: position of the end effector P_robot [m].
        user_position: where the user is (P_head) [m].
        base_position: the robot's base [m].

    Returns:
        The chat messages; the model answers ``[i]`` with i in 1..len(boxes).
    """
    request = _text("request", request)
    ee = _point("end_effector", end_effector)
    points = [_point(f"boxes[{i}]", b) for i, b in enumerate(boxes)]
    if not points:
        raise InvalidInputError("boxes", boxes, "at least one box is needed")
    user_p = format_point(_point("user_position", user_position))
    base = format_point(_point("base_position", base_position))
    state = (
        "The current state of the robot is:\n\n"
        "The list with the position of each box and the distance between each box and the "
        f"current position of the end-effector of the robot is {_box_list(points, ee)}"
    )
    note = (
        "Note on the position of the user and objects:\n\n"
        f"The user is located in {user_p}. This means that if he asks to pick up stacks "
        "closer to him, the x and y of the block should be closer to the user location (x "
        "increase and y closer to zero). On the other hand, if he asks to go further away, "
        "the distance between the user and the block should increase (x decreases and y "
        "further from zero). The robot's base is located in front of the user in position: "
        f"{base}. The right side of the user is aligned with an increasing y. His other side, "
        "left, is aligned with a decreasing y. If the user asks to move more to the left, y "
        "should decrease. If the user asks to move more to the right, y should increase."
    )
    special = (
        "Special request from the user:\n\n"
        f"The request of the user that you must apply for your decision is: {request}"
    )
    output = (
        "Output formatting:\n\n"
        "Which object (box) should the robot pick up? Your answer should be only the number "
        "of the box formatted as follows (with no other text): [x] where x is the number of "
        "the box."
    )
    return _messages(_OBJECTIVE_SYSTEM, "\n\n".join([state, note, special, output]))


# --------------------------------------------------------------------------- registry
PROMPTS = PromptRegistry()
ROUTER = PROMPTS.register(
    PromptTemplate("router", THESIS_VERSION, "Appendix 8.1, Prompt 1", render_router)
)
GPT_FACTOR = PROMPTS.register(
    PromptTemplate("gpt_factor", THESIS_VERSION, "Appendix 8.2, Prompt 2", render_gpt_factor)
)
DECISION = PROMPTS.register(
    PromptTemplate("decision", THESIS_VERSION, "Appendix 8.3, Prompt 3", render_decision)
)
MODIFIED_WITHDRAWAL = PROMPTS.register(
    PromptTemplate(
        "modified_withdrawal",
        THESIS_VERSION,
        "Appendix 8.4.1, Prompt 4",
        render_modified_withdrawal,
    )
)
FULL_WITHDRAWAL = PROMPTS.register(
    PromptTemplate(
        "full_withdrawal", THESIS_VERSION, "Appendix 8.4.1, Prompt 5", render_full_withdrawal
    )
)
OBJECTIVE = PROMPTS.register(
    PromptTemplate("objective", THESIS_VERSION, "Appendix 8.4.2, Prompt 6", render_objective)
)
