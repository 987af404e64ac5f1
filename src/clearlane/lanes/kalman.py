"""Kalman filtering of lane-line coefficients across frames (chapter Sect. 3.2.6)."""

from __future__ import annotations

import numpy as np

from ..types import LaneFit


class LineKalman:
    """A Kalman filter over one line's quadratic ``x = a y^2 + b y + c``.

    The state is the coefficient vector expressed as the line's x at three rows
    (far, middle, near): ``s = V @ [a, b, c]`` with V the Vandermonde matrix of those rows.
    That is a fixed linear change of variables, so this *is* a filter on the coefficients,
    but its state, noise and covariance are all in pixels and well conditioned (raw
    coefficients span eight orders of magnitude). Motion model: a random walk (F = I),
    process noise ``q_px`` per frame, measurement noise from the fit's residual.

    Args:
        rows_px: the three rows, e.g. (0, H/2, H - 1) of the bird's-eye image.
        q_px: lateral drift per frame a line is allowed, 1 sigma; larger follows lane
            changes faster but passes more jitter through.
        r_min_px: floor of a measurement's sigma.
    """

    def __init__(
        self, rows_px: tuple[float, float, float], *, q_px: float = 3.0, r_min_px: float = 2.0
    ) -> None:
        y = np.asarray(rows_px, float)
        self._v = np.vander(y, 3)
        self._v_inv = np.linalg.inv(self._v)
        # Far points move more between frames than near ones (the car's heading acts there).
        self._q = np.diag((q_px * np.array([2.0, 1.4, 1.0])) ** 2)
        self._r_min = r_min_px
        self.reset()

    def reset(self) -> None:
        self.state: np.ndarray | None = None
        self.cov: np.ndarray | None = None

    @property
    def initialised(self) -> bool:
        return self.state is not None

    def coeffs(self) -> np.ndarray:
        assert self.state is not None
        return self._v_inv @ self.state

    def predict(self, steps: float = 1.0) -> None:
        """Time update over ``steps`` frame intervals (2 after a dropped frame): the
        covariance of the random walk grows by ``steps`` Q; coasting is repeated predicts."""
        if self.cov is not None:
            self.cov = self.cov + self._q * max(float(steps), 0.0)

    def update(self, fit: LaneFit) -> None:
        """Measurement update with a fitted line (z = V coeffs, H = I in this state)."""
        z = self._v @ fit.coeffs
        sigma = max(self._r_min, fit.rmse_px * 3.0 / np.sqrt(max(fit.support, 1) / 50.0))
        r = np.diag([4.0 * sigma**2, 2.0 * sigma**2, sigma**2])  # far rows are noisier
        if self.state is None:
            self.state, self.cov = z.astype(float), r
            return
        s = self.cov + r
        gain = self.cov @ np.linalg.inv(s)
        self.state = self.state + gain @ (z - self.state)
        i_k = np.eye(3) - gain
        # Joseph form keeps the covariance symmetric positive definite under rounding.
        self.cov = i_k @ self.cov @ i_k.T + gain @ r @ gain.T

    def innovation_px(self, fit: LaneFit) -> float:
        """Largest |measured - predicted| x over the three rows; inf when uninitialised."""
        if self.state is None:
            return float("inf")
        return float(np.max(np.abs(self._v @ fit.coeffs - self.state)))
