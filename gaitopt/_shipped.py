"""The names and default subjects of the shipped models, standard library only.

Kept out of :mod:`gaitopt.model.humanoid` (whose package import loads numpy, Drake and scipy: about a
second) so that ``gaitopt batch``'s parent process can tell a shipped model name from a model file
without loading them; :mod:`gaitopt.model.humanoid` re-exports both.
"""

from __future__ import annotations

__all__ = ["VARIANTS", "SHIPPED_NAMES", "HEIGHT_RANGE_M", "MASS_RANGE_KG"]

VARIANTS = {
    "humanoid": {"sex": "male", "height_m": 1.75, "mass_kg": 75.0},
    "humanoid_female": {"sex": "female", "height_m": 1.65, "mass_kg": 60.0},
}
"""Shipped variants and their default subject (height m, mass kg, de Leva table)."""

SHIPPED_NAMES = tuple(VARIANTS)
"""Names :func:`gaitopt.model.humanoid.load_shipped` accepts."""

#: Plausible human stature, m, and mass, kg (the mass's low end excluded): they catch a height in cm or mm and a mass in
#: g, not unusual subjects. ``gaitopt run --height/--mass`` and ``gaitopt.batch.RunOptions`` check against them.
HEIGHT_RANGE_M = (0.3, 3.0)
MASS_RANGE_KG = (0.0, 1000.0)
