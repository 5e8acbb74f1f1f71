"""The camera's measurement noise, per spot coordinate."""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

KINDS = ("none", "uniform", "gauss")


@dataclass(frozen=True)
class NoiseModel:
    """Independent noise on each spot coordinate.

    Attributes:
        kind: ``"none"``, ``"uniform"`` (on ``[-scale, scale]``, the paper's
            model with scale = 2 mm) or ``"gauss"`` (standard deviation ``scale``).
        scale: Half-width or standard deviation [m].
    """

    kind: str
    scale: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"noise kind must be one of {KINDS}, not {self.kind!r}")
        if self.kind != "none" and not self.scale > 0:
            raise ValueError("noise scale must be positive")

    @property
    def sigma(self) -> float:
        """Standard deviation per coordinate [m]: ``scale / sqrt(3)`` for uniform noise."""
        if self.kind == "uniform":
            return self.scale / np.sqrt(3.0)
        return self.scale if self.kind == "gauss" else 0.0

    def sample(self, rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
        """Noise of the given shape [m], drawn from ``rng``."""
        if self.kind == "uniform":
            return rng.uniform(-self.scale, self.scale, size=shape)
        if self.kind == "gauss":
            return rng.normal(0.0, self.scale, size=shape)
        return np.zeros(shape)

    def describe(self) -> str:
        """``none``, ``uniform:0.002`` or ``gauss:0.001``: the CLI spelling."""
        return "none" if self.kind == "none" else f"{self.kind}:{self.scale:g}"

    def label(self) -> str:
        """For people, with the unit: ``none``, ``uniform ±2 mm`` or ``Gaussian σ = 1 mm``."""
        mm = f"{self.scale * 1e3:.6g} mm"
        return {"none": "none", "uniform": f"uniform ±{mm}", "gauss": f"Gaussian σ = {mm}"}[self.kind]


def parse_noise(text: str) -> NoiseModel:
    """Parse the CLI spelling: ``0``, ``none``, ``uniform:HALF_WIDTH_M`` or ``gauss:SIGMA_M``.

    Raises:
        ValueError: with a message saying what is accepted.
    """
    text = text.strip()
    if text in ("0", "none", "0.0"):
        return NoiseModel("none")
    m = re.fullmatch(r"(uniform|gauss):([0-9.eE+-]+)", text)
    if not m:
        raise ValueError(f"noise must be 0, uniform:HALF_WIDTH_M or gauss:SIGMA_M, not {text!r}")
    try:
        scale = float(m.group(2))
    except ValueError as e:
        raise ValueError(f"noise scale {m.group(2)!r} is not a number") from e
    if not np.isfinite(scale) or scale <= 0:
        raise ValueError(f"noise scale must be a positive number of metres, not {m.group(2)}")
    if scale > 0.1:
        raise ValueError(f"noise scale {scale} m is more than 10 cm: the unit is metres, not millimetres")
    return NoiseModel(m.group(1), scale)
