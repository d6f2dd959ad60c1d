"""Every ``Examples:`` block in the package runs and prints what it says (doctest)."""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import firl_torchrl

SKIP = {"firl_torchrl.cost_demo", "firl_torchrl.cli"}
MODULES = sorted(
    m.name
    for m in pkgutil.walk_packages(firl_torchrl.__path__, prefix="firl_torchrl.")
    if m.name not in SKIP
)


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(name)
    result = doctest.testmod(
        module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, verbose=False
    )
    assert result.failed == 0, f"{result.failed} doctest example(s) failed in {name}"
