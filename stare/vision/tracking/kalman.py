"""A constant-velocity Kalman filter over one box, in numpy.

State ``s = (cx, cy, w, h, vcx, vcy, vw, vh)``: the box centre and size in full-resolution
pixels and their velocities in pixels per frame. Measurements are boxes ``(cx, cy, w, h)``.

Model, per frame step ``dt`` (frames since the last predict, so dropped frames widen the
uncertainty by the right amount)::

    s' = F s,   F = [[I, dt I], [0, I]]
    P' = F P F^T + Q
    Q  = per coordinate, the discrete white-noise-acceleration block
         sigma_a^2 [[dt^4 / 4, dt^3 / 2], [dt^3 / 2, dt^2]]

with ``sigma_a = accel_std_px`` for the centre and ``size_accel_std_px`` for the size
(px / frame^2: how much the velocity may change per frame). The update is the standard
one with ``H = [I, 0]`` and ``R = diag(meas_std_px^2, meas_std_px^2, size_meas_std_px^2,
size_meas_std_px^2)``, in Joseph form (keeps ``P`` symmetric positive definite).
A new filter starts at the first measurement with ``P`` = ``R`` for the box and
``init_velocity_std_px^2`` for the velocities (velocity unknown, assumed zero).

Because every coordinate evolves independently and ``H``, ``R`` and ``Q`` are
block-diagonal, each coordinate is a 2-state (position, velocity) filter; the matrices are
kept 8x8 anyway so the code reads like the textbook.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

_DIM = 4


@dataclass(frozen=True)
class KalmanNoise:
    """Noise parameters of `BoxKalman` (standard deviations, full-resolution px).

    ``accel_std_px``: centre acceleration (px/frame^2). ``size_accel_std_px``: box size
    change rate noise (px/frame^2). ``meas_std_px`` / ``size_meas_std_px``: measurement
    noise of the centre / size. ``init_velocity_std_px``: prior velocity spread (px/frame).
    """

    accel_std_px: float = 0.5
    size_accel_std_px: float = 1.0
    meas_std_px: float = 3.0
    size_meas_std_px: float = 3.0
    init_velocity_std_px: float = 4.0

    def __post_init__(self) -> None:
        for name in ("accel_std_px", "size_accel_std_px", "meas_std_px", "size_meas_std_px",
                     "init_velocity_std_px"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value) or value <= 0:
                raise ValueError(f"KalmanNoise.{name} must be a positive finite number, "
                                 f"got {value!r}")


def xywh_to_z(box) -> np.ndarray:
    """``(x, y, w, h)`` (top-left corner) -> measurement ``(cx, cy, w, h)``."""
    x, y, w, h = (float(v) for v in box)
    return np.array([x + w / 2.0, y + h / 2.0, w, h])


def z_to_xywh(z: np.ndarray) -> tuple[float, float, float, float]:
    """``(cx, cy, w, h)`` -> ``(x, y, w, h)``, sizes clamped to at least 1 px."""
    w, h = max(1.0, float(z[2])), max(1.0, float(z[3]))
    return (float(z[0]) - w / 2.0, float(z[1]) - h / 2.0, w, h)


class BoxKalman:
    """One box's constant-velocity Kalman filter (see the module docstring).

    ``BoxKalman(first_box_xywh, noise)``; then per frame `predict` (``dt`` frames ahead)
    and, when the box was detected, `update` with the measured box. ``x`` (8,) and ``P``
    (8, 8) are the state mean and covariance.
    """

    def __init__(self, box_xywh, noise: KalmanNoise | None = None) -> None:
        self.noise = noise or KalmanNoise()
        z = xywh_to_z(_check_box(box_xywh))
        self.x = np.concatenate([z, np.zeros(_DIM)])
        n = self.noise
        self.R = np.diag([n.meas_std_px ** 2, n.meas_std_px ** 2,
                          n.size_meas_std_px ** 2, n.size_meas_std_px ** 2])
        self.P = np.zeros((2 * _DIM, 2 * _DIM))
        self.P[:_DIM, :_DIM] = self.R
        self.P[_DIM:, _DIM:] = np.eye(_DIM) * n.init_velocity_std_px ** 2
        self.H = np.hstack([np.eye(_DIM), np.zeros((_DIM, _DIM))])
        self._accel_var = np.array([n.accel_std_px ** 2, n.accel_std_px ** 2,
                                    n.size_accel_std_px ** 2, n.size_accel_std_px ** 2])

    def transition(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """``(F, Q)`` for a step of ``dt`` frames."""
        F = np.eye(2 * _DIM)
        F[:_DIM, _DIM:] = np.eye(_DIM) * dt
        q = self._accel_var
        Q = np.zeros((2 * _DIM, 2 * _DIM))
        Q[:_DIM, :_DIM] = np.diag(q * dt ** 4 / 4.0)
        Q[:_DIM, _DIM:] = Q[_DIM:, :_DIM] = np.diag(q * dt ** 3 / 2.0)
        Q[_DIM:, _DIM:] = np.diag(q * dt ** 2)
        return F, Q

    def predict(self, dt: float = 1.0) -> None:
        """Advance the state ``dt`` frames (``dt`` > 0; need not be an integer)."""
        if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not dt > 0 \
                or not math.isfinite(dt):
            raise ValueError(f"dt must be a positive number of frames, got {dt!r}")
        F, Q = self.transition(float(dt))
        self.x = F @ self.x
        self.P = F @ self.P @ F.T + Q
        # A shrinking box must not turn inside out: stop the size where it is.
        for i in (2, 3):
            if self.x[i] < 1.0:
                self.x[i] = 1.0
                self.x[_DIM + i] = max(0.0, self.x[_DIM + i])

    def hold_size(self) -> None:
        """Stop the size's change (velocity 0): a box nobody measured keeps its size
        rather than shrinking or growing on its last trend while it coasts."""
        self.x[_DIM + 2:] = 0.0

    def update(self, box_xywh) -> None:
        """Correct the state with a measured box ``(x, y, w, h)``."""
        z = xywh_to_z(_check_box(box_xywh))
        H, P = self.H, self.P
        S = H @ P @ H.T + self.R
        K = np.linalg.solve(S, H @ P).T  # P H^T S^-1, S symmetric
        self.x = self.x + K @ (z - H @ self.x)
        A = np.eye(2 * _DIM) - K @ H
        self.P = A @ P @ A.T + K @ self.R @ K.T

    @property
    def box_xywh(self) -> tuple[float, float, float, float]:
        """The current box estimate (top-left x, y, width, height)."""
        return z_to_xywh(self.x[:_DIM])

    @property
    def velocity(self) -> tuple[float, float]:
        """Centre velocity (px/frame)."""
        return float(self.x[_DIM]), float(self.x[_DIM + 1])

    @property
    def position_std_px(self) -> float:
        """RMS standard deviation of the centre over both axes: sqrt((Pxx + Pyy) / 2)."""
        return math.sqrt(max(0.0, (self.P[0, 0] + self.P[1, 1]) / 2.0))


def _check_box(box) -> np.ndarray:
    a = np.asarray(box, dtype=float)
    if a.shape != (4,) or not np.all(np.isfinite(a)) or a[2] <= 0 or a[3] <= 0:
        raise ValueError(f"a box is (x, y, w, h) with finite values and w, h > 0, got {box!r}")
    return a
