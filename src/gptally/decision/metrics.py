"""Balanced accuracy, the measure of Section 4.4.2 and Table 5.5."""

from __future__ import annotations

from collections.abc import Sequence

from gptally.decision.decision import Decision
from gptally.errors import InvalidInputError

__all__ = ["accuracy", "balanced_accuracy"]


def _check(predictions: Sequence[Decision | None], labels: Sequence[Decision]) -> None:
    if len(predictions) != len(labels):
        raise InvalidInputError(
            "predictions", len(predictions), f"expected {len(labels)} predictions, one per label"
        )
    if not labels:
        raise InvalidInputError("labels", labels, "needs at least one label")
    if any(label is None for label in labels):
        raise InvalidInputError("labels", labels, "a label cannot be None")


def balanced_accuracy(predictions: Sequence[Decision | None], labels: Sequence[Decision]) -> float:
    """Mean per-class recall over the classes present in ``labels``.

    A prediction of None (*no answer*) is always wrong, never correct.

    Raises:
        InvalidInputError: different lengths, no labels, or a None label.
    """
    _check(predictions, labels)
    recalls: list[float] = []
    for cls in sorted(set(labels)):
        idx = [i for i, label in enumerate(labels) if label == cls]
        hits = sum(1 for i in idx if predictions[i] is not None and predictions[i] == cls)
        recalls.append(hits / len(idx))
    return sum(recalls) / len(recalls)


def accuracy(predictions: Sequence[Decision | None], labels: Sequence[Decision]) -> float:
    """Fraction of predictions equal to their label (None is wrong).

    Raises:
        InvalidInputError: different lengths, no labels, or a None label.
    """
    _check(predictions, labels)
    return sum(
        1 for p, y in zip(predictions, labels, strict=True) if p is not None and p == y
    ) / len(labels)
