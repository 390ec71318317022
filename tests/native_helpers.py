"""What the tests of the three C layers share: a layer built from another source is refused in one line."""

from __future__ import annotations

import importlib
import sys
import types

import pytest


def assert_stale_build_refused(monkeypatch, extension: str, native: str, version_name: str) -> None:
    """Importing ``native`` (e.g. ``cosim.fmi.native``) with ``extension`` built at another interface version
    raises an ImportError that names both versions and says to run `make setup`; the real modules come back."""
    checker = importlib.import_module(native)
    package_name, _, attribute = extension.rpartition(".")
    package = importlib.import_module(package_name)
    needed = getattr(checker, version_name)
    stale = types.ModuleType(extension)
    stale.VERSION = needed + 1
    monkeypatch.setitem(sys.modules, extension, stale)
    monkeypatch.setattr(package, attribute, stale)
    monkeypatch.delitem(sys.modules, native)
    expected = rf"interface version {stale.VERSION}, this checkout needs {needed}\): run `make setup`"
    with pytest.raises(ImportError, match=expected):
        importlib.import_module(native)
    monkeypatch.undo()  # (the real modules back, before anything else imports them)
    assert importlib.import_module(native) is checker
