"""The examples in the modules' docstrings run and print what they say."""

import doctest
import importlib
import pkgutil

import pytest

import data_tools
import scrnn_lite

# subpackages too (teaching/, viz/, fast/): a package's doctest sees only its own __init__
MODULES = [
    m.name
    for pkg in (data_tools, scrnn_lite)
    for m in pkgutil.walk_packages(pkg.__path__, prefix=f"{pkg.__name__}.")
]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.failed == 0
