"""The hardware layer's errors form one hierarchy under HardwareError: no class also
derives from another package's errors, and the one ConfigError is palpation's. A closed
adapter refuses queries (no stale readings); connect refuses a tissue it cannot touch."""
from __future__ import annotations

import builtins
import importlib
import inspect
import pkgutil

import numpy as np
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


# -- a closed adapter; a tissue that cannot be touched --------------------------------------

QUERIES = ["measured_js", "measured_jv", "measured_cp", "measured_cf", "setpoint_js", "bias_sensor",
           "pause", "resume", "home", "enable"]


@pytest.mark.parametrize("query", QUERIES)
def test_a_closed_adapter_refuses_queries_instead_of_returning_stale_values(query):
    from hw_interfaces import StateError

    with connect("dvrk_psm") as arm:
        arm.measured_js()
    with pytest.raises(StateError, match="adapter is closed") as e:
        getattr(arm, query)()
    assert "connect() again" in str(e.value)


def test_hold_disable_and_estop_after_close_do_nothing():
    arm = connect("dvrk_psm")
    arm.close()
    state = arm.operating_state
    for cmd in ("hold", "disable", "estop"):
        assert getattr(arm, cmd)() is None
    assert arm.operating_state is state


class _NoMethod:
    pass


class _NotCallable:
    stiffness_at = 300.0


class _Raises:
    def stiffness_at(self, uv):
        return uv["u"]                       # indexes an array with a string: IndexError


class _Returns:
    def __init__(self, value):
        self.value = value

    def stiffness_at(self, uv):
        return self.value


@pytest.mark.parametrize("tissue, match", [
    (_NoMethod(), "must have a method stiffness_at"),
    (_NotCallable(), "must have a method stiffness_at"),
    ("2tumors", "must have a method stiffness_at"),
    (_Raises(), r"stiffness_at failed at the test point .*IndexError"),
    (_Returns(float("nan")), r"gave \[nan\]"),
    (_Returns(float("inf")), r"gave \[inf\]"),
    (_Returns(-5.0), r"gave \[-5.0\]; it must give one finite stiffness >= 0"),
    (_Returns([1.0, 2.0]), r"gave \[1.0, 2.0\]; it must give one"),
    (_Returns("soft"), "stiffness_at failed"),
])
def test_connect_refuses_a_tissue_it_cannot_touch_before_anything_is_opened(tmp_path, tissue, match):
    log = tmp_path / "run.mcap"
    with pytest.raises(SetupError, match=match):
        connect("ur5", tissue=tissue, log=log)
    assert not log.exists()


def test_connect_probes_the_tissue_at_the_organ_centre():
    from hw_interfaces.platforms import check_tissue
    from robots import Scene, load_robot

    seen = []

    class Recording:
        def stiffness_at(self, uv):
            seen.append(np.array(uv))
            return np.full(len(uv), 250.0)

    scene = Scene.default(load_robot("irep"))
    with connect("irep", tissue=Recording(), scene=scene, auto_enable=False):
        pass
    np.testing.assert_allclose(seen[0], [0.5 * np.asarray(scene.surface.extent)])
    assert check_tissue(Recording(), None) == 250.0 and np.all(seen[-1] == 0.0)
