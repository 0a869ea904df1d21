"""The hardware layer's errors form one hierarchy under HardwareError: no class also
derives from another package's errors, and the one ConfigError is palpation's."""
from __future__ import annotations

import builtins
import importlib
import inspect
import pkgutil

import pytest

import hw_interfaces
from hw_interfaces import (SAFETY_STOPS, HardwareError, JointLimitStop, SafetyStop, SetupError,
                           connect)


def _hw_modules() -> list:
    return [importlib.import_module(m.name)
            for m in pkgutil.walk_packages(hw_interfaces.__path__, "hw_interfaces.")]


def _hw_exceptions() -> set[type[BaseException]]:
    return {obj for mod in _hw_modules() for _, obj in inspect.getmembers(mod, inspect.isclass)
            if issubclass(obj, BaseException) and obj.__module__.startswith("hw_interfaces")}


def test_every_error_derives_from_hardware_error_and_builtins_only():
    found = _hw_exceptions()
    assert {SetupError, JointLimitStop, *SAFETY_STOPS} <= found
    for exc in found:
        assert issubclass(exc, HardwareError), exc
        for base in exc.__mro__:
            assert base.__module__.startswith("hw_interfaces") or (
                base.__module__ == "builtins" and getattr(builtins, base.__name__) is base), \
                f"{exc.__name__} inherits {base.__module__}.{base.__name__}"


def test_no_config_error_in_the_hardware_layer():
    assert not hasattr(hw_interfaces, "ConfigError")
    assert "ConfigError" not in {c.__name__ for c in _hw_exceptions()}


def test_setup_error_is_a_value_error_and_stops_are_runtime_errors():
    with pytest.raises(ValueError, match="unknown platform"):
        connect("kuka")
    assert issubclass(SetupError, ValueError)
    for stop in SAFETY_STOPS:
        assert issubclass(stop, SafetyStop) and issubclass(stop, RuntimeError)
        assert not issubclass(stop, ValueError), stop
