"""Materials and pair interactions (the paper's Table 3) and the quantities derived from them.

The paper gives shear moduli, so Young's modulus is derived: E = 2G(1+ν). Equivalent moduli follow
docs/physics.md §2: 1/E* = Σ(1−ν²)/E, 1/G* = Σ(2−ν)/G. The damping coefficient β = ln e / √(ln²e + π²) is the one
the EDEM Hertz–Mindlin damping uses (negative for e < 1, zero for e = 1).

The Rayleigh step is EDEM's: T_R = πR√(ρ/G)/(0.1631ν + 0.8766), evaluated for the smallest component-sphere
radius (EDEM uses component radii for multi-sphere particles) and the softest material that has particles.

Coarse-graining (docs/physics.md §2): particles scaled by s keep ρ and E; the surface energy is
scaled γ·s so that the cohesive strength (∝ F_c/R² with F_c ∝ γR) stays the same. :func:`coarse_grain`
returns the interactions with that scaling applied.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from beakplanter.errors import InputError


@dataclass(frozen=True)
class Material:
    """An elastic solid: density [kg/m³], shear modulus G [Pa], Poisson's ratio ν."""

    name: str
    density: float
    shear_modulus: float
    poisson: float

    def __post_init__(self):
        where = f"materials.{self.name}"
        _check_positive(self.density, f"{where}.density")
        _check_positive(self.shear_modulus, f"{where}.shear_modulus")
        if not (-1.0 < self.poisson < 0.5):
            raise InputError(f"{where}.poisson = {self.poisson}: Poisson's ratio must lie in (-1, 0.5)")

    @property
    def youngs_modulus(self) -> float:
        return youngs_modulus(self.shear_modulus, self.poisson)


@dataclass(frozen=True)
class Interaction:
    """Contact parameters of one material pair (symmetric).

    ``surface_energy`` is EDEM's JKR γ [J/m²] (per surface: the work of adhesion is 2γ); ``restitution`` e in
    (0, 1]; ``friction`` μ (static/sliding); ``rolling_friction`` μ_r (EDEM standard model, dimensionless).
    """

    a: str
    b: str
    surface_energy: float
    restitution: float
    friction: float
    rolling_friction: float

    def __post_init__(self):
        where = f"interactions[{self.a},{self.b}]"
        if not (math.isfinite(self.surface_energy) and self.surface_energy >= 0):
            raise InputError(f"{where}.surface_energy = {self.surface_energy}: must be >= 0 [J/m^2]")
        if not (0.0 < self.restitution <= 1.0):
            raise InputError(f"{where}.restitution = {self.restitution}: coefficient of restitution must lie in "
                             f"(0, 1]")
        for key in ("friction", "rolling_friction"):
            v = getattr(self, key)
            if not (math.isfinite(v) and v >= 0):
                raise InputError(f"{where}.{key} = {v}: must be >= 0")

    @property
    def key(self) -> tuple[str, str]:
        return tuple(sorted((self.a, self.b)))

    @property
    def beta(self) -> float:
        return damping_beta(self.restitution)


def _check_positive(value: float, key: str) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise InputError(f"{key} = {value}: must be a positive number")


def youngs_modulus(shear_modulus: float, poisson: float) -> float:
    """E = 2G(1 + ν)."""
    return 2.0 * shear_modulus * (1.0 + poisson)


def effective_youngs(m1: Material, m2: Material) -> float:
    """E* with 1/E* = (1−ν₁²)/E₁ + (1−ν₂²)/E₂."""
    return 1.0 / ((1 - m1.poisson ** 2) / m1.youngs_modulus + (1 - m2.poisson ** 2) / m2.youngs_modulus)


def effective_shear(m1: Material, m2: Material) -> float:
    """G* with 1/G* = (2−ν₁)/G₁ + (2−ν₂)/G₂."""
    return 1.0 / ((2 - m1.poisson) / m1.shear_modulus + (2 - m2.poisson) / m2.shear_modulus)


def restitution_beta(e):
    """β = ln e / √(ln²e + π²) (EDEM Hertz–Mindlin damping; docs/physics.md §3); 0 for e = 1. Scalars or arrays,
    unchecked: the engine's pair table takes its β from here."""
    e = np.asarray(e, dtype=float)
    le = np.log(e)
    return le / np.sqrt(le * le + np.pi**2)


def damping_beta(restitution: float) -> float:
    """:func:`restitution_beta` of one coefficient of restitution, which must lie in (0, 1]."""
    if not (0.0 < restitution <= 1.0):
        raise InputError(f"restitution = {restitution}: must lie in (0, 1]")
    return float(restitution_beta(restitution))


def rayleigh_step(radius: float, density: float, shear_modulus: float, poisson: float) -> float:
    """EDEM's Rayleigh time step T_R = πR√(ρ/G)/(0.1631ν + 0.8766) [s] (docs/physics.md §10)."""
    _check_positive(radius, "radius")
    return math.pi * radius * math.sqrt(density / shear_modulus) / (0.1631 * poisson + 0.8766)


@dataclass(frozen=True)
class RayleighReport:
    """How the time step was chosen: T_R, the radius and material it came from, the fraction and dt."""

    rayleigh_s: float
    radius_m: float
    material: str
    dt_fraction: float
    dt_s: float


def time_step(radius: float, material: Material, dt_fraction: float, max_fraction: float = 1.0) -> RayleighReport:
    """dt = ``dt_fraction`` × T_R for the smallest component radius; refuses fractions above ``max_fraction``.

    A fraction above 1 T_R is past the single-contact stability bound of semi-implicit Euler for the
    overlaps a bed sees (docs/physics.md §10: 1.04 T_R at δ/r = 0.1), so it is refused unless a
    caller (the stability study) raises ``max_fraction``.
    """
    if not (math.isfinite(dt_fraction) and dt_fraction > 0):
        raise InputError(f"solver.dt_fraction = {dt_fraction}: must be a positive fraction of the Rayleigh step")
    if dt_fraction > max_fraction:
        raise InputError(f"solver.dt_fraction = {dt_fraction}: above the stability limit ({max_fraction:g} T_R); "
                         f"use 0.2 (EDEM's default) or at most {max_fraction:g}")
    tr = rayleigh_step(radius, material.density, material.shear_modulus, material.poisson)
    return RayleighReport(tr, radius, material.name, dt_fraction, dt_fraction * tr)


def coarse_grain(interactions: list[Interaction], scale: float) -> list[Interaction]:
    """Interactions for particles scaled by ``scale`` (γ·s, docs/physics.md §2; e, μ, μ_r unchanged)."""
    _check_positive(scale, "particles.coarse_grain")
    return [replace(it, surface_energy=it.surface_energy * scale) for it in interactions]


# The paper's Table 3 ("Intrinsic and contact parameters of the discrete element simulation model").
TABLE3_MATERIALS = (
    Material("soil", density=2760.0, shear_modulus=1.5e6, poisson=0.35),
    Material("steel", density=7850.0, shear_modulus=7.0e10, poisson=0.3),
)
TABLE3_INTERACTIONS = (
    Interaction("soil", "soil", surface_energy=4.982, restitution=0.411, friction=0.78, rolling_friction=0.148),
    Interaction("soil", "steel", surface_energy=2.027, restitution=0.599, friction=0.711, rolling_friction=0.015),
)


@dataclass
class PairArrays:
    """Per-material and per-pair arrays in material-index order (what ``engine.PairTable.from_materials`` takes).

    Pairs that no interaction names (e.g. steel–steel: two kinematic bodies never touch) get e = 1 and zero
    adhesion, friction and rolling friction.
    """

    names: list[str]
    E: np.ndarray
    nu: np.ndarray
    G: np.ndarray
    density: np.ndarray
    pair_gamma: np.ndarray
    pair_e: np.ndarray
    pair_mu: np.ndarray
    pair_mu_r: np.ndarray

    def index(self, name: str) -> int:
        return self.names.index(name)

    def as_kwargs(self) -> dict:
        return dict(E=self.E, nu=self.nu, G=self.G, pair_gamma=self.pair_gamma, pair_e=self.pair_e,
                    pair_mu=self.pair_mu, pair_mu_r=self.pair_mu_r)


def pair_arrays(materials: list[Material], interactions: list[Interaction]) -> PairArrays:
    names = [m.name for m in materials]
    n = len(names)
    arr = {k: np.zeros((n, n)) for k in ("gamma", "e", "mu", "mu_r")}
    arr["e"][:] = 1.0
    for it in interactions:
        for nm in (it.a, it.b):
            if nm not in names:
                raise InputError(f"interactions[{it.a},{it.b}]: unknown material {nm!r}; define [materials.{nm}]")
        i, j = names.index(it.a), names.index(it.b)
        for (k, v) in (("gamma", it.surface_energy), ("e", it.restitution), ("mu", it.friction),
                       ("mu_r", it.rolling_friction)):
            arr[k][i, j] = arr[k][j, i] = v
    return PairArrays(
        names=names,
        E=np.array([m.youngs_modulus for m in materials]),
        nu=np.array([m.poisson for m in materials]),
        G=np.array([m.shear_modulus for m in materials]),
        density=np.array([m.density for m in materials]),
        pair_gamma=arr["gamma"], pair_e=arr["e"], pair_mu=arr["mu"], pair_mu_r=arr["mu_r"],
    )
