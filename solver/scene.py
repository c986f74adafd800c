"""Scene: one physical setup of a freely cooling granular gas of hard disks (2D) or spheres (3D).

Physics and reduced units follow S. Luding, C. R. Physique 3 (2002) 153-161, Section 3.1, in 2D:

* box side ``L = sqrt(N pi d^2 / (4 nu))`` (periodic square box);
* Enskog collision rate ``t_E^-1 = 8 nu g(nu) vbar / (sqrt(pi) d)`` (Sec. 3.1, below Eq. (3)),
  with the contact value ``g(nu) = (1 - 7 nu / 16) / (1 - nu)^2``;
* reduced time ``tau = (1 - r^2) t / (4 t_E(0))`` and Haff's law ``E(tau) = (1 + tau)^-2`` (Eq. (3)).

In 3D (``dimension = 3``, hard spheres in a periodic cubic box):

* box side ``L = (N pi d^3 / (6 nu))^(1/3)``;
* Enskog collision rate ``t_E^-1 = 24 nu g(nu) vbar / (sqrt(pi) d)`` with the Carnahan-Starling
  contact value ``g(nu) = (1 - nu/2) / (1 - nu)^3`` (Carnahan & Starling, J. Chem. Phys. 51 (1969)
  635; the Enskog frequency ``omega = 4 n d^2 g(nu) sqrt(pi T / m)``, Chapman & Cowling, *The
  Mathematical Theory of Non-Uniform Gases*, 3rd ed. (1970), Sec. 16.3, with ``n = 6 nu / (pi d^3)``);
* reduced time ``tau = (1 - r^2) t / (6 t_E(0))``, Haff's law the same ``E(tau) = (1 + tau)^-2``
  (derivation: :meth:`Scene.tau_of`).

In both, ``vbar = sqrt(T / m)`` is the thermal speed per degree of freedom, ``T = 2 K / (D N)``:
``vbar = sqrt(K / (N m))`` in 2D (Luding's definition), ``sqrt(2 K / (3 N m))`` in 3D.

For polydisperse scenes the packing fraction is ``sum(pi d_i^2 / 4) / L^2`` (3D:
``sum(pi d_i^3 / 6) / L^3``) and the Enskog quantities use the mean diameter and mean mass (they
are then only a reference scale).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

#: Highest packing fraction the initialiser reaches (triangular lattice melted by elastic collisions).
MAX_PACKING_FRACTION = 0.85
#: ... in 3D (an fcc lattice with vacancies melted by elastic collisions, :mod:`solver.simulation`).
#: The hard-sphere fluid freezes at nu = 0.494 (Hoover & Ree, J. Chem. Phys. 49 (1968) 3609): above
#: it the melted state is metastable, so the limit is just above the freezing point (the dense end
#: of equation-of-state checks, nu = 0.5).
MAX_PACKING_FRACTION_3D = 0.50
#: Dimensions a Scene may have: disks (2) or spheres (3).
DIMENSIONS = (2, 3)
#: Largest N accepted (the engine needs about 150 bytes per particle: 1e9 disks are 150 GB; its
#: int32 indices allow at most 2^31 - 1).
MAX_PARTICLES = 10**9
#: Scene fields that identify a run physically (used for run identity and file attributes).
PHYSICAL_FIELDS = (
    "n_particles",
    "packing_fraction",
    "restitution",
    "tc",
    "diameter",
    "mass",
    "vbar0",
    "seed",
    "diameters",
    "masses",
    "dimension",
)


def contact_value(nu: float, dimension: int = 2) -> float:
    """Pair correlation at contact g(nu).

    2D: ``g(nu) = (1 - 7 nu/16) / (1 - nu)^2`` (Luding 2002, Sec. 3.1, Henderson's disk value).
    3D: ``g(nu) = (1 - nu/2) / (1 - nu)^3``, the Carnahan-Starling contact value (N. F. Carnahan and
    K. E. Starling, J. Chem. Phys. 51 (1969) 635: ``Z = 1 + 4 nu g(nu)`` is their equation of state).
    """
    _check_dimension(dimension)
    if dimension == 3:
        return (1.0 - 0.5 * nu) / (1.0 - nu) ** 3
    return (1.0 - 7.0 * nu / 16.0) / (1.0 - nu) ** 2


def enskog_rate(nu: float, vbar: float, d: float, dimension: int = 2) -> float:
    """Enskog per-particle collision rate t_E^-1 in s^-1; ``vbar = sqrt(T / m)``.

    2D: ``t_E^-1 = 8 nu g(nu) vbar / (sqrt(pi) d)`` (Luding 2002, Sec. 3.1, text below Eq. (3)),
    ``vbar = sqrt(K / (N m))``.
    3D: ``t_E^-1 = 24 nu g(nu) vbar / (sqrt(pi) d)``, ``vbar = sqrt(2 K / (3 N m))``. It is the
    Enskog frequency ``omega = 4 n d^2 g sqrt(pi T / m)`` (Chapman & Cowling 1970, Sec. 16.3: the
    Boltzmann rate ``n pi d^2 <|g|>`` with the mean relative speed ``<|g|> = 4 sqrt(T / (pi m))``,
    times g) with the number density ``n = 6 nu / (pi d^3)``. (2D the same way: ``omega = 2 n d g
    sqrt(pi T / m)``, ``n = 4 nu / (pi d^2)``.)
    """
    _check_dimension(dimension)
    if dimension == 3:
        return 24.0 * nu * contact_value(nu, 3) * vbar / (math.sqrt(math.pi) * d)
    return 8.0 * nu * contact_value(nu) * vbar / (math.sqrt(math.pi) * d)


def haff_energy(tau):
    """Haff's law ``E(tau) = 1 / (1 + tau)^2`` (Luding 2002, Eq. (3)); the same in 2D and 3D with
    the tau of :meth:`Scene.tau_of`."""
    return 1.0 / (1.0 + np.asarray(tau, dtype=float)) ** 2


def _check_dimension(dimension) -> None:
    if (
        isinstance(dimension, bool)
        or not isinstance(dimension, (int, np.integer))
        or dimension not in DIMENSIONS
    ):
        raise ValueError(
            f"dimension = {dimension!r} is invalid: allowed the integer 2 (disks) or 3 (spheres)"
        )


def _bad(name: str, value: Any, allowed: str) -> ValueError:
    return ValueError(f"Scene.{name} = {value!r} is invalid: allowed {allowed}")


@dataclass(frozen=True)
class Scene:
    """One physical setup (SI units).

    Parameters
    ----------
    n_particles : int
        Number of disks (spheres in 3D) N (>= 2).
    packing_fraction : float
        Area fraction nu = sum(pi d_i^2/4) / L^2, 0 < nu <= 0.85; in 3D the volume fraction
        nu = sum(pi d_i^3/6) / L^3, 0 < nu <= 0.5.
    restitution : float
        Normal coefficient of restitution r, 0 <= r <= 1 (Eq. (2)).
    tc : float
        TC-model contact duration in s (0 switches the TC model off). A collision is elastic when
        either partner's time since its own last collision is <= tc.
    diameter : float
        Disk diameter d in m (ignored when ``diameters`` is given, except as the length unit).
    mass : float
        Disk mass in kg (ignored when ``masses`` is given).
    vbar0 : float
        Initial vbar = sqrt(T / m) in m/s (sqrt(K / (N m)) in 2D, sqrt(2 K / (3 N m)) in 3D);
        velocities are rescaled to it exactly.
    seed : int
        Seed of the random initial state (non-negative).
    diameters, masses : tuple of float, optional
        Per-particle diameters (m) and masses (kg), length N, for polydisperse / mixed-mass scenes.
    dimension : int
        2 (hard disks in a square box, the default) or 3 (hard spheres in a cubic box). Every other
        field keeps its meaning in 3D.
    """

    n_particles: int
    packing_fraction: float = 0.25
    restitution: float = 0.9
    tc: float = 1e-5
    diameter: float = 1e-3
    mass: float = 1.0
    vbar0: float = 0.1444
    seed: int = 0
    diameters: tuple | None = field(default=None)
    masses: tuple | None = field(default=None)
    dimension: int = 2

    def __post_init__(self):
        dim = self.dimension
        if isinstance(dim, bool) or not isinstance(dim, (int, np.integer)) or dim not in DIMENSIONS:
            raise _bad("dimension", dim, "the integer 2 (disks) or 3 (spheres)")
        object.__setattr__(self, "dimension", int(dim))
        max_nu = MAX_PACKING_FRACTION_3D if dim == 3 else MAX_PACKING_FRACTION
        n = self.n_particles
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not (2 <= n <= MAX_PARTICLES):
            raise _bad("n_particles", n, f"an integer with 2 <= n_particles <= {MAX_PARTICLES:.0e}")
        object.__setattr__(self, "n_particles", int(n))
        for name, lo, hi, lo_open, allowed in (
            (
                "packing_fraction",
                0.0,
                max_nu,
                True,
                f"0 < packing_fraction <= {max_nu} (the initialiser's limit in {dim}D)",
            ),
            ("restitution", 0.0, 1.0, False, "0 <= restitution <= 1"),
        ):
            v = self._number(name)
            if not (math.isfinite(v) and (v > lo if lo_open else v >= lo) and v <= hi):
                raise _bad(name, v, allowed)
        tc = self._number("tc")
        if not (math.isfinite(tc) and tc >= 0.0):
            raise _bad("tc", tc, "a finite tc >= 0 s (0 switches the TC model off)")
        for name in ("diameter", "mass", "vbar0"):
            v = self._number(name)
            if not (math.isfinite(v) and v > 0.0):
                raise _bad(name, v, f"a finite {name} > 0")
        s = self.seed
        if isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 0:
            raise _bad("seed", s, "an integer >= 0")
        object.__setattr__(self, "seed", int(s))
        for name in ("diameters", "masses"):
            arr = getattr(self, name)
            if arr is None:
                continue
            try:
                a = np.asarray(arr, dtype=float).ravel()
            except (TypeError, ValueError):
                raise _bad(name, arr, f"a sequence of {n} positive numbers") from None
            if a.size != n or not np.all(np.isfinite(a)) or np.any(a <= 0):
                shown = arr if a.size <= 6 else f"<{a.size} values>"
                raise _bad(name, shown, f"{n} finite positive numbers (one per particle)")
            object.__setattr__(self, name, tuple(float(x) for x in a))

    def _number(self, name: str) -> float:
        v = getattr(self, name)
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
            raise _bad(name, v, "a number")
        object.__setattr__(self, name, float(v))
        return float(v)

    # ---- derived quantities -------------------------------------------------------------
    def diameter_array(self) -> np.ndarray:
        """Per-particle diameters ((N,) float64, m)."""
        if self.diameters is not None:
            return np.asarray(self.diameters, dtype=np.float64)
        return np.full(self.n_particles, self.diameter, dtype=np.float64)

    def mass_array(self) -> np.ndarray:
        """Per-particle masses ((N,) float64, kg)."""
        if self.masses is not None:
            return np.asarray(self.masses, dtype=np.float64)
        return np.full(self.n_particles, self.mass, dtype=np.float64)

    @property
    def mean_diameter(self) -> float:
        return float(self.diameter_array().mean()) if self.diameters is not None else self.diameter

    @property
    def mean_mass(self) -> float:
        return float(self.mass_array().mean()) if self.masses is not None else self.mass

    @property
    def box_length(self) -> float:
        """Box side in m: 2D ``L = sqrt(sum(pi d_i^2 / 4) / nu)`` (Luding 2002: L = 560 d for the
        paper); 3D ``L = (sum(pi d_i^3 / 6) / nu)^(1/3)`` (the volume fraction's definition solved for
        the cube's side)."""
        d = self.diameter_array()
        if self.dimension == 3:
            return (float(np.sum(math.pi * d * d * d / 6.0)) / self.packing_fraction) ** (1.0 / 3.0)
        return math.sqrt(float(np.sum(math.pi * d * d / 4.0)) / self.packing_fraction)

    @property
    def t_E0(self) -> float:
        """Initial Enskog time t_E(0) in s (inverse of :func:`enskog_rate` at vbar0)."""
        if self.dimension == 3:
            return 1.0 / enskog_rate(self.packing_fraction, self.vbar0, self.mean_diameter, 3)
        return 1.0 / enskog_rate(self.packing_fraction, self.vbar0, self.mean_diameter)

    @property
    def _tau_scale(self) -> float:
        """``2 D t_E(0)``: 4 t_E(0) in 2D (Luding 2002, Sec. 3.1), 6 t_E(0) in 3D (:meth:`tau_of`)."""
        return (6.0 if self.dimension == 3 else 4.0) * self.t_E0

    def tau_of(self, t):
        """Reduced time ``tau = (1 - r^2) t / (2 D t_E(0))``: Luding's (1 - r^2) t / (4 t_E(0)) in 2D
        (Sec. 3.1), (1 - r^2) t / (6 t_E(0)) in 3D.

        Derivation (Haff's homogeneous cooling, equal masses m, dimension D): a collision with normal
        relative velocity v_n loses ``dK = m12 (1 - r^2) v_n^2 / 2``, m12 = m / 2 (Eq. (1)-(2)).
        Collisions sample v_n with the flux weight |v_n| exp(-m v_n^2 / (4 T)), so <v_n^2> = 4 T / m
        and the mean loss is ``(1 - r^2) T``, in any D. There are ``N omega / 2`` pair collisions per
        unit time (omega = 1 / t_E the per-particle rate, :func:`enskog_rate`), and the kinetic
        energy is ``K = D N T / 2``, so ``dT/dt = -(1 - r^2) omega T / D``. With omega proportional
        to sqrt(T), ``omega = omega_0 sqrt(T / T_0)``, this integrates to ``T / T_0 = (1 + tau)^-2``
        with ``tau = (1 - r^2) omega_0 t / (2 D)`` (:func:`haff_energy`).
        """
        return (1.0 - self.restitution**2) * np.asarray(t, dtype=float) / self._tau_scale

    def t_of(self, tau):
        """Inverse of :meth:`tau_of`; raises for r = 1 where tau is identically 0."""
        if self.restitution == 1.0:
            raise ValueError("Scene.restitution = 1.0: the reduced time tau is undefined for elastic scenes")
        return self._tau_scale * np.asarray(tau, dtype=float) / (1.0 - self.restitution**2)

    def to_dict(self) -> dict:
        """Physical parameters as a JSON-able dict (field name -> value), lists for arrays."""
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, d: dict) -> Scene:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(
                f"unknown Scene field(s): {', '.join(unknown)}; known: {', '.join(sorted(known))}"
            )
        return cls(**d)
