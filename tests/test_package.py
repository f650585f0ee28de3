"""The top-level package: cheap import, lazy public names that resolve to the real objects."""

from __future__ import annotations

import subprocess
import sys

import pytest

import gptally


@pytest.mark.parametrize("name", sorted(n for n in gptally.__all__ if not n.startswith("_")))
def test_every_public_name_resolves(name):
    assert getattr(gptally, name) is not None


def test_lazy_names_are_the_module_objects():
    from gptally.language import estimate_gpt_factor
    from gptally.robot import UR5e
    from gptally.safety_index import danger_score

    assert gptally.estimate_gpt_factor is estimate_gpt_factor
    assert gptally.UR5e is UR5e
    assert gptally.danger_score is danger_score


def test_unknown_attribute_is_an_attribute_error():
    with pytest.raises(AttributeError):
        _ = gptally.no_such_thing


def test_import_does_not_load_the_heavy_modules():
    code = (
        "import sys, gptally; "
        "names = ('pinocchio', 'coal', 'httpx', 'osqp', 'matplotlib'); "
        "heavy = [m for m in names if m in sys.modules]; "
        "print(','.join(heavy))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
