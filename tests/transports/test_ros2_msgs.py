"""The ros2 transport's message types against the ROS 2 definitions: field lists and CDR
bytes equal to those of rosbags' ROS 2 serializer (pure Python, its own Jazzy type store;
crtk_msgs registered from the .msg definitions of crtk_msgs 1.3)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

from hw_interfaces.transports import ros2_msgs as M

#: crtk_msgs/msg/*.msg (crtk_msgs 1.3 builds the same files for ROS 1 and ROS 2)
CRTK_MSGS = {
    "crtk_msgs/msg/OperatingState": "std_msgs/Header header\nstring state\nbool is_homed\n"
                                    "bool is_busy\n",
    "crtk_msgs/msg/StringStamped": "std_msgs/Header header\nstring string\n",
}
ROS_NAME = {cls: name for name, cls in M.ROS_TYPES.items()}


@pytest.fixture(scope="module")
def store():
    ts = get_typestore(Stores.ROS2_JAZZY)
    for name, text in CRTK_MSGS.items():
        ts.register(get_types_from_msg(text, name))
    return ts


def _sample(cls, rng, ts):
    """(ours, theirs): the same random message as our struct and as rosbags' class."""
    ours, theirs = {}, {}
    msgdef = ts.get_msgdef(ROS_NAME[cls])
    for f, (name, (kind, spec)) in zip(dataclasses.fields(cls), msgdef.fields):
        assert f.name == name, f"{cls.__name__}: field {f.name} where ROS 2 has {name}"
        if kind.name == "NAME":  # a nested message
            assert ROS_NAME[f.default_factory] == spec
            ours[name], theirs[name] = _sample(f.default_factory, rng, ts)
        elif kind.name == "BASE":
            ours[name] = theirs[name] = _base(spec[0], rng)
        elif kind.name == "SEQUENCE":
            (ekind, espec), _ = spec
            n = int(rng.integers(0, 4))
            if ekind.name == "NAME":
                elem = next(c for c, r in ROS_NAME.items() if r == espec)
                pairs = [_sample(elem, rng, ts) for _ in range(n)]
                ours[name], theirs[name] = [p[0] for p in pairs], [p[1] for p in pairs]
            elif espec[0] == "float64":
                ours[name] = rng.normal(size=n).tolist()
                theirs[name] = np.array(ours[name])
            else:
                ours[name] = theirs[name] = [_base(espec[0], rng) for _ in range(n)]
        else:
            raise AssertionError(f"{cls.__name__}.{name}: unexpected field kind {kind}")
    return cls(**ours), ts.types[ROS_NAME[cls]](**theirs)


def _base(kind, rng):
    if kind == "float64":
        return float(rng.normal())
    if kind == "string":
        return "".join(rng.choice(list("abcxyz_/")) for _ in range(int(rng.integers(0, 9))))
    if kind == "bool":
        return bool(rng.integers(0, 2))
    if kind == "uint8":
        return int(rng.integers(0, 256))
    if kind == "uint32":
        return int(rng.integers(0, 2**32))
    if kind == "int32":
        return int(rng.integers(-2**31, 2**31))
    raise AssertionError(f"no sample for base type {kind}")


@pytest.mark.parametrize("ros_name", sorted(M.ROS_TYPES))
def test_cdr_bytes_equal_rosbags(store, ros_name):
    cls = M.ROS_TYPES[ros_name]
    rng = np.random.default_rng(len(ros_name))
    for _ in range(20):
        ours, theirs = _sample(cls, rng, store)
        raw = bytes(store.serialize_cdr(theirs, ros_name))
        assert ours.serialize() == raw
        assert cls.deserialize(raw) == ours


def test_dds_type_names():
    for ros_name, cls in M.ROS_TYPES.items():
        pkg, kind, name = ros_name.split("/")
        assert cls.__idl_typename__ == f"{pkg}::{kind}::dds_::{name}_"


def test_stamps():
    for t in (0.0, 1.5, 1797472109.758435, 2.9999999999):
        s = M.to_time(t)
        assert 0 <= s.nanosec < 1_000_000_000
        assert M.from_time(s) == pytest.approx(t, abs=1e-9)
    assert M.to_time(2.9999999999) == M.Time(3, 0)  # the nanoseconds carry into the second
    assert M.header(12.25, "base").stamp == M.Time(12, 250_000_000)
