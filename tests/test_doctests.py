"""The examples in the modules' docstrings run and print what they say."""

import doctest
import importlib
import pkgutil

import pytest

import data_tools
import scrnn_lite

MODULES = [
    f"{pkg.__name__}.{m.name}"
    for pkg in (data_tools, scrnn_lite)
    for m in pkgutil.iter_modules(pkg.__path__)
]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.failed == 0
