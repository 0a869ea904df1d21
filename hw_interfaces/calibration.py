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

    def sensor_in_base(self, T_base_tip: np.ndarray) -> tuple[list[list[float]], list[float]]:
        """`sensor_pose` on Python floats, for the servo loop (3x3 products on floats cost
        a fraction of numpy's per-call overhead): (rows of R_base_sensor, the sensor
        origin relative to the tip centre, base axes, m)."""
        (a, b, c, _), (d, e, f, _), (g, h, i, _), _ = T_base_tip.tolist()
        (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = self.R.tolist()
        px, py, pz = self.p.tolist()
        R = [[a * m00 + b * m10 + c * m20, a * m01 + b * m11 + c * m21,
              a * m02 + b * m12 + c * m22],
             [d * m00 + e * m10 + f * m20, d * m01 + e * m11 + f * m21,
              d * m02 + e * m12 + f * m22],
             [g * m00 + h * m10 + i * m20, g * m01 + h * m11 + i * m21,
              g * m02 + h * m12 + i * m22]]
        return R, [a * px + b * py + c * pz, d * px + e * py + f * pz, g * px + h * py + i * pz]

    def raw_from_contact(self, T_base_tip: np.ndarray, force: np.ndarray,
                         point: np.ndarray) -> np.ndarray:
        """Sensor-frame wrench (6,) of a force (N, base axes) applied at `point` (base)."""
        ((r00, r01, r02), (r10, r11, r12), (r20, r21, r22)), (ox, oy, oz) = \
            self.sensor_in_base(T_base_tip)
        fx, fy, fz = np.asarray(force, dtype=float).tolist()
        # lever arm from the sensor origin (tip centre + offset) to the contact point
        lx, ly, lz = (np.asarray(point, dtype=float) - T_base_tip[:3, 3]).tolist()
        lx, ly, lz = lx - ox, ly - oy, lz - oz
        tx, ty, tz = ly * fz - lz * fy, lz * fx - lx * fz, lx * fy - ly * fx
        return np.array([r00 * fx + r10 * fy + r20 * fz, r01 * fx + r11 * fy + r21 * fz,
                         r02 * fx + r12 * fy + r22 * fz, r00 * tx + r10 * ty + r20 * tz,
                         r01 * tx + r11 * ty + r21 * tz, r02 * tx + r12 * ty + r22 * tz])


@dataclass
class ToolCalibration:
    """What a lab knows about its tool: the sensor mount and the sensor bias (6,).

    `bias` is estimated out of contact by `Adapter.bias_sensor()`.
    """

    mount: SensorMount = field(default_factory=SensorMount)
    bias: np.ndarray = field(default_factory=lambda: np.zeros(6))

    def tip_wrench(self, raw: np.ndarray, T_base_tip: np.ndarray) -> np.ndarray:
        """Calibrated wrench (6,): bias removed, base axes, torque about the tip centre."""
        wx, wy, wz, ux, uy, uz = (np.asarray(raw, dtype=float) - self.bias).tolist()
        ((r00, r01, r02), (r10, r11, r12), (r20, r21, r22)), (ox, oy, oz) = \
            self.mount.sensor_in_base(T_base_tip)
        fx, fy, fz = r00 * wx + r01 * wy + r02 * wz, r10 * wx + r11 * wy + r12 * wz, \
            r20 * wx + r21 * wy + r22 * wz
        tx, ty, tz = r00 * ux + r01 * uy + r02 * uz, r10 * ux + r11 * uy + r12 * uz, \
            r20 * ux + r21 * uy + r22 * uz
        # about the tip centre: tau_tip = tau_sensor + (p_sensor - p_tip) x f
        return np.array([fx, fy, fz, tx + oy * fz - oz * fy, ty + oz * fx - ox * fz,
                         tz + ox * fy - oy * fx])
