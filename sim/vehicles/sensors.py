"""Plant-side sensors: what the plant measures, with optional seeded noise.

Heading noise (rad), yaw-rate noise (rad/s) and position noise (m) are white Gaussian,
drawn from one seeded generator in a fixed order, so a run is reproducible. Only the
fields of the controller's sensor set are filled; the rest stay NaN and are not sent.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import numpy as np

from auvlog.sim.angles import wrap_angle
from auvlog.sim.vehicles.model import PlantState
from auvlog.sim.wire import NAN, SENSOR_SETS, SensorPacket, f32

#: The packet's six values (yaw, yawspeed, x, y, vx, vy) as float32, little-endian.
_F6 = struct.Struct("<6f")


@dataclass(frozen=True)
class SensorNoise:
    """Standard deviations of the measurement noise; zero switches a channel off."""

    heading_rad: float = 0.0
    yaw_rate_radps: float = 0.0
    position_m: float = 0.0
    seed: int = 0


class Sensors:
    """Turns the true state into the ``SensorPacket`` of one step."""

    def __init__(self, sensor_set: str, noise: SensorNoise, u0_mps: float,
                 current_ne_mps: tuple[float, float] = (0.0, 0.0)) -> None:
        self.fields = SENSOR_SETS[sensor_set]
        self.noise = noise
        self.u0 = u0_mps
        self.current = current_ne_mps
        self._rng = np.random.default_rng(noise.seed)
        f = self.fields
        # which values a step fills, looked up once (a packet per step)
        self._heading, self._rate = "heading" in f, "yaw_rate" in f
        self._position, self._velocity = "position" in f, "velocity" in f
        self._all = all((self._heading, self._rate, self._position, self._velocity))
        self._noisy = noise.heading_rad > 0 or noise.yaw_rate_radps > 0 or noise.position_m > 0

    def _n(self, std: float) -> float:
        return float(self._rng.normal(0.0, std)) if std > 0 else 0.0

    def measure(self, s: PlantState, step: int, t_ms: int,
                u_mps: float | None = None) -> SensorPacket:
        """The packet of step ``step`` from state ``s`` (any vehicle's: v, r, psi, x, y);
        ``u_mps`` its surge speed (None: the constant given at construction). Each value
        rounded to float32 as the wire's field; the noise drawn in the order heading,
        yaw rate, x, y on every step, whichever of them are sent."""
        if self._noisy:
            nz = self.noise
            e_psi, e_r = self._n(nz.heading_rad), self._n(nz.yaw_rate_radps)
            e_x, e_y = self._n(nz.position_m), self._n(nz.position_m)
        else:
            e_psi = e_r = e_x = e_y = 0.0
        yaw = wrap_angle(s.psi + e_psi) if self._heading else NAN
        rate = s.r + e_r if self._rate else NAN
        if self._position:
            x, y = s.x + e_x, s.y + e_y
        else:
            x = y = NAN
        if self._velocity:
            c, sn = math.cos(s.psi), math.sin(s.psi)
            u = self.u0 if u_mps is None else u_mps
            vx = u * c - s.v * sn + self.current[0]
            vy = u * sn + s.v * c + self.current[1]
        else:
            vx = vy = NAN
        if self._all:  # the six float32 roundings in one pack
            try:
                return SensorPacket(step, t_ms, *_F6.unpack(_F6.pack(yaw, rate, x, y, vx, vy)))
            except OverflowError:  # beyond float32: f32's +/-inf, value by value
                pass
        # a subset: NaN (the one NAN object, as the defaults) where not sent
        yaw = f32(yaw) if self._heading else NAN
        rate = f32(rate) if self._rate else NAN
        if self._position:
            x, y = f32(x), f32(y)
        if self._velocity:
            vx, vy = f32(vx), f32(vy)
        return SensorPacket(step, t_ms, yaw, rate, x, y, vx, vy)
