"""Tyre-drum friction: mu as a function of the slip magnitude s in [0, 1].

Two models, both with their analytic derivative (the integrator treats the
tyre force implicitly):

- Burckhardt: mu(s) = c1 (1 - exp(-c2 s)) - c3 s
- Pacejka's magic formula: mu(s) = D sin(C atan(B s - E (B s - atan(B s))))

Presets: the paper's drums (dry: peak about 0.6 at slip 0.1; wet: peak about
0.1, nearly flat), the published Burckhardt road set (Burckhardt 1993, as
tabulated by Kiencke and Nielsen, "Automotive Control Systems") and the
common magic-formula road set.

The evaluation functions are plain float code so that ``plant_node.core``
can JIT-compile them with numba.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

BURCKHARDT = 0
MAGIC_FORMULA = 1
MODEL_IDS = {"burckhardt": BURCKHARDT, "magic_formula": MAGIC_FORMULA}


@dataclass(frozen=True)
class Surface:
    """A mu-slip curve: ``model`` and its four parameters (c1, c2, c3, unused) or (B, C, D, E)."""

    name: str
    model: str
    p: tuple[float, float, float, float]

    @property
    def model_id(self) -> int:
        return MODEL_IDS[self.model]

    def mu(self, s: float) -> float:
        return mu_of(self.model_id, self.p[0], self.p[1], self.p[2], self.p[3], s)

    def dmu(self, s: float) -> float:
        return dmu_of(self.model_id, self.p[0], self.p[1], self.p[2], self.p[3], s)

    @property
    def peak(self) -> tuple[float, float]:
        """(slip, mu) at the curve's maximum over [0, 1]."""
        return _peak(self.model_id, self.p)


def mu_of(model: int, a: float, b: float, c: float, d: float, s: float) -> float:
    if model == BURCKHARDT:
        return a * (1.0 - math.exp(-b * s)) - c * s
    bs = a * s
    return c * math.sin(b * math.atan(bs - d * (bs - math.atan(bs))))


def dmu_of(model: int, a: float, b: float, c: float, d: float, s: float) -> float:
    if model == BURCKHARDT:
        return a * b * math.exp(-b * s) - c
    bs = a * s
    inner = bs - d * (bs - math.atan(bs))
    dinner = a - d * (a - a / (1.0 + bs * bs))
    return c * math.cos(b * math.atan(inner)) * b * dinner / (1.0 + inner * inner)


@lru_cache(maxsize=256)
def _peak(model: int, p: tuple[float, float, float, float]) -> tuple[float, float]:
    best_s, best_mu = 0.0, -math.inf
    n = 20000
    for i in range(n + 1):
        s = i / n
        m = mu_of(model, p[0], p[1], p[2], p[3], s)
        if m > best_mu + 1e-12:
            best_s, best_mu = s, m
    # refine by golden-section search around the grid maximum
    lo, hi = max(0.0, best_s - 1.0 / n), min(1.0, best_s + 1.0 / n)
    g = (math.sqrt(5.0) - 1.0) / 2.0
    for _ in range(60):
        a = hi - g * (hi - lo)
        b = lo + g * (hi - lo)
        if mu_of(model, p[0], p[1], p[2], p[3], a) > mu_of(model, p[0], p[1], p[2], p[3], b):
            hi = b
        else:
            lo = a
    s = 0.5 * (lo + hi)
    return s, mu_of(model, p[0], p[1], p[2], p[3], s)


PEAK_C = 1.6  # shape factor of the curves made from a peak: locked mu about 0.7 of the peak


def peak_surface(slip: float, mu: float, name: str = "custom") -> Surface:
    """A magic-formula curve (E = 0) with its maximum ``mu`` at slip ``slip``:
    D sin(C atan(B s)) peaks where C atan(B s) = pi/2."""
    b = math.tan(math.pi / (2.0 * PEAK_C)) / slip
    return Surface(name, "magic_formula", (b, PEAK_C, mu, 0.0))


PRESETS: dict[str, Surface] = {
    s.name: s
    for s in (
        # The paper's test cell (Tan & Tomizuka 1990). Dry drum: peak mu 0.60 at slip 0.10,
        # 0.48 at slip 0.3, 0.41 locked (magic formula; the Burckhardt fit has the same peak and
        # lock but a straight, shallower decline). Wet (water-sprayed) drum: peak mu 0.104 at
        # slip 0.11, nearly flat, like ice.
        Surface("dry_drum", "magic_formula", (11.5, 1.55, 0.6, -1.62)),
        Surface("dry_drum_burckhardt", "burckhardt", (0.625, 50.0, 0.211, 0.0)),
        Surface("wet_drum", "burckhardt", (0.105, 60.0, 0.010, 0.0)),
        # Burckhardt's published road set
        Surface("dry_asphalt", "burckhardt", (1.2801, 23.99, 0.52, 0.0)),
        Surface("wet_asphalt", "burckhardt", (0.857, 33.822, 0.347, 0.0)),
        Surface("dry_concrete", "burckhardt", (1.1973, 25.168, 0.5373, 0.0)),
        Surface("cobblestones", "burckhardt", (1.3713, 6.4565, 0.6691, 0.0)),
        Surface("wet_cobblestones", "burckhardt", (0.4004, 33.708, 0.1204, 0.0)),
        Surface("snow", "burckhardt", (0.1946, 94.129, 0.0646, 0.0)),
        Surface("ice", "burckhardt", (0.05, 306.39, 0.0, 0.0)),
        # The paper's Fig. 8 road (the car's stop from 35 mph): wet concrete, peak mu 0.50 at
        # slip 0.10, 0.34 locked (a peak curve: D sin(C atan(B s)), C = PEAK_C, B = tan(pi/(2C))/0.1)
        Surface("wet_concrete", "magic_formula", (14.966, 1.6, 0.5, 0.0)),
        # Magic-formula road set (B, C, D, E) in common use
        Surface("mf_dry_tarmac", "magic_formula", (10.0, 1.9, 1.0, 0.97)),
        Surface("mf_wet_tarmac", "magic_formula", (12.0, 2.3, 0.82, 1.0)),
        Surface("mf_snow", "magic_formula", (5.0, 2.0, 0.3, 1.0)),
        Surface("mf_ice", "magic_formula", (4.0, 2.0, 0.1, 1.0)),
    )
}
