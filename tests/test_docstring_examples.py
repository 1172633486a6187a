"""Every ``Example:`` in the library's docstrings runs and prints what it says (the docs
of a function are read before its code; a stale example misleads)."""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import lanetorch
import synthetic_data
import training


def _modules() -> list[str]:
    names = []
    for pkg in (lanetorch, training, synthetic_data):
        names.append(pkg.__name__)
        for info in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."):
            if not info.name.endswith("__main__"):   # importing it runs the CLI
                names.append(info.name)
    return sorted(names)


@pytest.mark.parametrize("name", _modules())
def test_docstring_examples(name):
    try:
        module = importlib.import_module(name)
    except ImportError as exc:     # an optional backend (rospy, rclpy) not installed here
        pytest.skip(f"{name}: {exc}")
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples failed"
