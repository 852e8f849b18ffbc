"""hogan.utils.checks: the debug switch for value scans (off by default, env var, setter, context
manager) and the scans themselves."""
import importlib
import os

import pytest
import torch

import hogan.utils.checks as checks
from hogan.utils.checks import (
    check_binary,
    check_finite,
    check_range,
    debug_checks,
    debug_checks_enabled,
    set_debug_checks,
)


def _reload_with_env(value):
    """Reload hogan.utils.checks with HOGAN_DEBUG_CHECKS set to ``value`` (None = unset); returns the
    switch it started with. Functions imported elsewhere before the reload share the module state."""
    if value is None:
        os.environ.pop(checks.DEBUG_ENV, None)
    else:
        os.environ[checks.DEBUG_ENV] = value
    importlib.reload(checks)
    return debug_checks_enabled()


@pytest.fixture
def restore_env():
    original = os.environ.get("HOGAN_DEBUG_CHECKS")
    yield
    _reload_with_env(original)


def test_off_by_default(restore_env):
    assert checks.DEBUG_ENV == "HOGAN_DEBUG_CHECKS"
    assert _reload_with_env(None) is False


@pytest.mark.parametrize("value,enabled", [("1", True), ("true", True), ("yes", True), ("0", False),
                                           ("false", False), ("OFF", False), ("", False)])
def test_environment_variable_is_read_at_import(restore_env, value, enabled):
    assert _reload_with_env(value) is enabled
    assert checks.debug_checks_enabled() is enabled


def test_setter_and_context_manager_restore_the_previous_setting():
    start = debug_checks_enabled()
    assert set_debug_checks(True) is start
    try:
        assert debug_checks_enabled()
        with debug_checks(False):
            assert not debug_checks_enabled()
        assert debug_checks_enabled()
        assert set_debug_checks(False) is True
        with pytest.raises(RuntimeError, match="boom"):
            with debug_checks():
                assert debug_checks_enabled()
                raise RuntimeError("boom")
        assert not debug_checks_enabled()
    finally:
        set_debug_checks(start)
    with pytest.raises(TypeError, match="bool"):
        set_debug_checks(1)


def test_value_scans():
    check_binary(torch.tensor([0.0, 1.0, 1.0]), "m")
    with pytest.raises(ValueError, match=r"m must contain only 0 and 1, found e.g. \[0.5\]"):
        check_binary(torch.tensor([0.0, 0.5, 1.0]), "m")
    check_range(torch.tensor([-1.0, 1.0]), "x", -1, 1)
    check_range(torch.tensor([-1.0 - 1e-5, 1.0]), "x", -1, 1, tol=1e-4)
    check_range(torch.zeros(0), "x", -1, 1)
    with pytest.raises(ValueError, match=r"x must lie in \[-1, 1\], got values in \[-1, 1.5\]"):
        check_range(torch.tensor([-1.0, 1.5]), "x", -1, 1)
    with pytest.raises(ValueError, match="x must lie in"):
        check_range(torch.tensor([0.0, float("nan")]), "x", -1, 1)
    check_finite(torch.tensor([1e30, -1e30]), "f")
    for bad in (float("nan"), float("inf"), -float("inf")):
        with pytest.raises(ValueError, match="f contains NaN or inf"):
            check_finite(torch.tensor([0.0, bad]), "f")
