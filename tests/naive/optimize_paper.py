"""The paper's response equations 3 and 4 (real units) and Table 7's responses, as plain functions.

These are the oracle the optimize tests search: they are printed in the paper, and the Table 7 responses
give Design-Expert's default desirability limits (observed min and max).
"""

from __future__ import annotations

import numpy as np

FACTORS = {"a2": (0.3048, 0.4918), "b2": (0.2378, 0.3532), "c2": (0.1322, 0.1861)}
FIXED = {"a1": 0.969, "b1": 0.9378, "c1": 0.3883}
LOWER = np.array([lo for lo, _ in FACTORS.values()])
UPPER = np.array([hi for _, hi in FACTORS.values()])

Y1_OBS = np.array([21.9, 35.11, 18.8, 32.46, 20.54, 33.85, 18.6, 28.34, 22.59, 19.46, 20.85, 17.65,
                   24.15, 23.98, 24.32, 24.05, 24.21])
Y2_OBS = np.array([14.21, 21.24, 12.56, 20.54, 15.56, 20.35, 12.48, 18.43, 17.36, 18.96, 15.12, 15.86,
                   16.52, 16.41, 16.65, 16.38, 16.55])


def y1(x: np.ndarray) -> np.ndarray:
    """Eq. 3: peak penetration resistance [N]."""
    a, b, c = x[..., 0], x[..., 1], x[..., 2]
    return (-63.274 - 253.027 * a + 168.751 * b + 1351.039 * c + 20.853 * a * b - 354.191 * a * c
            - 11.254 * b * c + 464.440 * a * a - 340.838 * b * b - 3951.177 * c * c)


def y2(x: np.ndarray) -> np.ndarray:
    """Eq. 4: adhered soil mass [g]."""
    a, b, c = x[..., 0], x[..., 1], x[..., 2]
    return 10.703 + 34.425 * a - 0.022 * b - 47.959 * c


def both(x: np.ndarray) -> np.ndarray:
    return np.stack([y1(x), y2(x)], axis=-1)


class EquationModel:
    """A stand-in with the ResponseModel interface that ``optimize.solve`` uses, backed by eq. 3 or 4.

    The prediction interval is a fixed ±``half`` band: these tests check the plumbing, not the band
    (the band of a real ``doe.model/1`` model is checked in test_optimize_cli.py).
    """

    def __init__(self, response: str, fun, observed, half: float = 1.0):
        self.response, self.fun, self.observed, self.half = response, fun, np.asarray(observed), half
        self.factors = dict(FACTORS)
        self.fixed = dict(FIXED)
        self.model = "equation"

    def predict(self, x_real):
        return self.fun(np.asarray(x_real, dtype=float))

    def prediction_interval(self, x_real, alpha: float = 0.05):
        y = self.predict(x_real)
        return y - self.half, y + self.half
