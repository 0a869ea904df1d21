"""Force/torque sensor mounting and tool calibration (bias, sensor frame -> tip frame).

Frames: `base` (robot base), `tip` (centre of the palpation sphere, z along the tool
axis towards the tissue, `robot.fk(q)`), `sensor` (the F/T sensor's own frame, fixed
on the tool: origin `p` in tip coordinates, axes `R` = R_tip_sensor).

A raw sensor sample is [f; tau] in the sensor frame with a constant bias added. The
calibrated wrench the adapters report (`measured_cf`) is the wrench the environment
exerts on the tool, expressed in base axes, torque taken about the tip centre.
For a frictionless contact on the sphere that torque is zero.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of two 3-vectors (np.cross costs ~20x more for one pair)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def rot_z(angle: float) -> np.ndarray:
    """3x3 rotation about z by `angle` (rad)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class SensorMount:
    """Where the F/T sensor sits on the tool: rotation R_tip_sensor (3x3) and the
    sensor origin `p` (m) in tip coordinates (negative z = behind the tip)."""

    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    p: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def sensor_pose(self, T_base_tip: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(R_base_sensor, p_base_sensor) for a tip pose."""
        R_bt = T_base_tip[:3, :3]
        return R_bt @ self.R, T_base_tip[:3, 3] + R_bt @ self.p

    def raw_from_contact(self, T_base_tip: np.ndarray, force: np.ndarray,
                         point: np.ndarray) -> np.ndarray:
        """Sensor-frame wrench (6,) of a force (N, base axes) applied at `point` (base)."""
        R_bs, p_bs = self.sensor_pose(T_base_tip)
        torque = cross3(point - p_bs, force)
        return np.concatenate([R_bs.T @ force, R_bs.T @ torque])


@dataclass
class ToolCalibration:
    """What a lab knows about its tool: the sensor mount and the sensor bias (6,).

    `bias` is estimated out of contact by `Adapter.bias_sensor()`.
    """

    mount: SensorMount = field(default_factory=SensorMount)
    bias: np.ndarray = field(default_factory=lambda: np.zeros(6))

    def tip_wrench(self, raw: np.ndarray, T_base_tip: np.ndarray) -> np.ndarray:
        """Calibrated wrench (6,): bias removed, base axes, torque about the tip centre."""
        w = np.asarray(raw, dtype=float) - self.bias
        R_bs, p_bs = self.mount.sensor_pose(T_base_tip)
        f = R_bs @ w[:3]
        tau_s = R_bs @ w[3:]
        tau_tip = tau_s - cross3(T_base_tip[:3, 3] - p_bs, f)
        return np.concatenate([f, tau_tip])
