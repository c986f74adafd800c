"""The sample probes of a three-dimensional scene (hard spheres), chosen by :func:`solver.probes.make_probes`.

Each 3D probe is the 2D probe of the same name (:mod:`solver.probes`, :mod:`solver.probes_structure`)
with the geometry that depends on the dimension replaced; options, validation, state and the layout of
the variables are the 2D ones unless stated here. :func:`forms_3d` maps every probe name that has a 3D
form to its class; a probe missing from it refuses a 3D scene (:func:`check_dimension`).

* ``energy``, ``collision_counts``: the 2D classes (nothing in them depends on the dimension; the P(C)
  fits of Luding 2002, Eqs. (4)-(5), are dimension-free).
* ``clusters``: spheres bonded when closer than ``(1 + S) (d_i + d_j)/2`` (3D cell-list kernel).
* ``rdf``: ``g(r)`` normalised by the ideal-gas count of a spherical shell,
  ``N (N - 1)/2 * 4 pi (r_hi^3 - r_lo^3) / (3 L^3)`` (``4 pi r^2 dr n`` per particle).
* ``snapshot``: x, y and z positions (the figures show a slab and a projection).
* ``velocity``: ``c = w / v_T`` with ``v_T^2 = 2 T / m``, ``(3/2) N T = K_th``, so ``<c^2> = 3/2``; Sonine
  coefficients of the 3D polynomials, P(c) of the speed (Maxwellian ``4 c^2 exp(-c^2) / sqrt(pi)``).
* ``flow``: the coarse-grained fields on an ``nb^3`` grid; 3D shear/sound spectra and S(k).
* ``order``: Steinhardt's q6 and the crystalline fraction by the q6.q6 bond criterion, in place of psi6.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping

import numpy as np

from solver.neighbours import wrapped as _wrapped_positions  # positions folded into [0, L)
from solver.probes_structure import ClusterProbe, FlowProbe, OrderProbe


def dimension_of(scene) -> int:
    """The scene's dimension (2 for a scene without the field)."""
    return int(getattr(scene, "dimension", 2))


# ---- clusters -----------------------------------------------------------------------------------------
class ClusterProbe3(ClusterProbe):
    """Clusters of touching spheres (Luding 2002, Sec. 3.3, in 3D): spheres i, j are bonded when their
    minimum-image distance is strictly smaller than ``(1 + S) (d_i + d_j) / 2``; clusters are the
    connected components (kernel :func:`solver.neighbours3d.cluster_sizes3`). Variables and options as
    :class:`solver.probes_structure.ClusterProbe`."""

    def cluster_sizes_all(self, positions):
        from solver import neighbours3d

        x = _wrapped_positions(positions, self._L)
        return neighbours3d.cluster_sizes3(x, self._L, self._d, self._S)


# ---- velocity ------------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=1)
def _velocity_kernel3():
    """numba kernel: (v (N, 3), m (N,), 1/dc, hist) -> (<c^4>, <c^6>, count with c >= c_max), hist filled.

    As the 2D kernel of :mod:`solver.probes`, with ``c^2 = (3/2) N m |v - u|^2 / sum_i m_i |v_i - u|^2``
    (mean 3/2). Returns (nan, nan, -1) when the thermal energy is not positive."""
    from numba import njit

    from solver.jitconf import JIT

    @njit(**JIT)
    def kernel(v, m, inv_dc, hist):
        n = v.shape[0]
        if n == 0:
            return math.nan, math.nan, -1
        sx = 0.0
        sy = 0.0
        sz = 0.0
        sm = 0.0
        for i in range(n):
            sx += m[i] * v[i, 0]
            sy += m[i] * v[i, 1]
            sz += m[i] * v[i, 2]
            sm += m[i]
        ux = sx / sm
        uy = sy / sm
        uz = sz / sm
        total = 0.0
        for i in range(n):
            wx = v[i, 0] - ux
            wy = v[i, 1] - uy
            wz = v[i, 2] - uz
            total += m[i] * (wx * wx + wy * wy + wz * wz)
        if not total > 0.0:
            return math.nan, math.nan, -1
        scale = 1.5 * n / total
        s2 = 0.0
        s3 = 0.0
        over = 0
        nb = hist.size
        for i in range(n):
            wx = v[i, 0] - ux
            wy = v[i, 1] - uy
            wz = v[i, 2] - uz
            x = m[i] * (wx * wx + wy * wy + wz * wz) * scale
            s2 += x * x
            s3 += x * x * x
            b = int(math.sqrt(x) * inv_dc)
            if b < nb:
                hist[b] += 1
            else:
                over += 1
        return s2 / n, s3 / n, over

    return kernel


def sonine_moments(d: int) -> tuple[float, float]:
    """Maxwellian moments ``<c^4> = d (d + 2)/4`` and ``<c^6> = d (d + 2)(d + 4)/8`` of the reduced
    velocity c = w / v_T in d dimensions (``<c^2> = d/2``)."""
    return d * (d + 2) / 4.0, d * (d + 2) * (d + 4) / 8.0


# ---- rdf, snapshot, velocity: built on the 2D classes of solver.probes -----------------------------------
def _on_2d_classes(base: Mapping[str, type]) -> dict[str, type]:
    """The 3D forms of ``rdf``, ``snapshot`` and ``velocity`` as subclasses of the 2D classes ``base``
    (name -> class, :data:`solver.probes._PROBE_CLASSES`). They are built here, on the classes passed
    in, because :mod:`solver.probes` imports this module (its ``make_probes`` dispatches on the
    dimension) and must not be imported by it."""
    PairCorrelationProbe, SnapshotProbe, VelocityProbe = (base[n] for n in ("rdf", "snapshot", "velocity"))

    class PairCorrelationProbe3(PairCorrelationProbe):
        """Pair correlation ``g(r/d)`` of spheres (Luding 2002, Sec. 3.2, in 3D).

        Pair counts per bin of the minimum-image distance (kernel :func:`solver.neighbours3d.pair_counts3`)
        over the ideal-gas count of the spherical shell, ``N (N - 1)/2 * (4 pi / 3) (r_hi^3 - r_lo^3) / L^3``
        (the shell volume ``4 pi r^2 dr`` times the number density, per particle). Requires
        ``r_max d < L / 2``."""

        def __init__(self, scene, options):
            super().__init__(scene, options)
            from solver import neighbours3d  # noqa: F401

            n = scene.n_particles
            shell = (4.0 * math.pi / 3.0) * np.diff(self._edges**3) * self._d**3
            self._ideal = 0.5 * n * (n - 1) * shell / self._L**3

        def pair_correlation(self, positions):
            """g in each bin ((n_bins,) float64) for positions (N, 3) in m."""
            from solver.neighbours3d import pair_counts3

            x = _wrapped_positions(positions, self._L)
            counts = pair_counts3(x, self._L, self._edges * self._d)
            return counts.astype(np.float64) / self._ideal

    class SnapshotProbe3(SnapshotProbe):
        """Positions (x, y, z) and per-particle collision rates at chosen tau (Luding 2002, Fig. 1, in 3D):
        :class:`solver.probes.SnapshotProbe` plus ``snapshot_z``. The figures of a 3D run show a slab
        ``|z - L/2| < w/2`` seen along z and the projection of all spheres onto the x-y plane."""

        _STATE = (*SnapshotProbe._STATE, "z")

        def __init__(self, scene, options):
            super().__init__(scene, options)
            self._z = np.full_like(self._x, np.nan)

        def _sample(self, sim, data, tau):
            due = np.isnan(self._tau) & (self._requested <= tau * (1.0 + 1e-9))
            out = super()._sample(sim, data, tau)
            if np.any(due):
                z = data.wrapped_positions(self.scene.box_length)[:, 2]
                for i in np.flatnonzero(due):
                    self._z[i] = z
            return out

        def extra(self):
            out = super().extra()
            out["snapshot_z"] = (
                ("snapshot", "particle"),
                self._z.copy(),
                {"units": "m", "long_name": "z position"},
            )
            return out

    class VelocityProbe3(VelocityProbe):
        """Velocity distribution of spheres: Sonine coefficients a2, a3 and P(c) in 3D.

        As :class:`solver.probes.VelocityProbe` with d = 3: the granular temperature from
        ``(3/2) N T = sum_i m_i |w_i|^2 / 2``, ``c_i = w_i / v_T,i`` with ``v_T,i^2 = 2 T / m_i``, so
        ``<c^2> = 3/2``. The Sonine polynomials are ``L_p^(1/2)`` (van Noije & Ernst, Granular Matter 1 (1998)
        57; Brilliantov & Poeschel, Kinetic Theory of Granular Gases (2004)):

            S2(x) = x^2/2 - 5 x/2 + 15/8,
            S3(x) = -x^3/6 + 7 x^2/4 - 35 x/8 + 35/16,

        and the coefficients follow from the moments (:func:`sonine_moments`; ``<c^4>_M = 15/4``,
        ``<c^6>_M = 105/8``):

            a2 = <c^4> / (15/4) - 1,      a3 = 1 + 3 a2 - <c^6> / (105/8),

        i.e. ``<c^4> = 15/4 (1 + a2)``, ``<c^6> = 105/8 (1 + 3 a2 - a3)``. P(c) is the density of |c|; the
        Maxwellian is ``4 c^2 exp(-c^2) / sqrt(pi)``, the Sonine form multiplies it by
        ``1 + a2 S2(c^2) + a3 S3(c^2)``."""

        def __init__(self, scene, options):
            super().__init__(scene, options)
            self._kernel = _velocity_kernel3()

        def variables(self):
            out = super().variables()
            out["sonine_a2"][2]["long_name"] = "second Sonine coefficient a2 = <c^4>/(15/4) - 1 (3D)"
            out["sonine_a3"][2]["long_name"] = "third Sonine coefficient a3 = 1 + 3 a2 - <c^6>/(105/8) (3D)"
            return out

        def reduced_speed_squared(self, velocities):
            """c^2 of every particle ((N,) float64) for velocities (N, 3) in m/s; mean exactly 3/2."""
            return 1.5 * super().reduced_speed_squared(velocities)

        def sample(self, sim, k, tau):
            v = self.sample_data(sim).velocities()
            hist = np.zeros(self._nbin, dtype=np.int64)
            m2, m3, over = self._kernel(v, self._m, 1.0 / self.options["dc"], hist)
            n = v.shape[0]
            if over < 0:
                return {
                    "sonine_a2": np.float64(np.nan),
                    "sonine_a3": np.float64(np.nan),
                    "velocity_distribution": np.full(self._nbin, np.nan),
                    "velocity_distribution_overflow": np.float64(np.nan),
                }
            c4, c6 = sonine_moments(3)
            a2 = m2 / c4 - 1.0
            return {
                "sonine_a2": np.float64(a2),
                "sonine_a3": np.float64(1.0 + 3.0 * a2 - m3 / c6),
                "velocity_distribution": hist / (n * self.options["dc"]),
                "velocity_distribution_overflow": np.float64(over / n),
            }

    return {"rdf": PairCorrelationProbe3, "snapshot": SnapshotProbe3, "velocity": VelocityProbe3}


# ---- flow ----------------------------------------------------------------------------------------------
class FlowProbe3(FlowProbe):
    """Flow against thermal energy and the Fourier modes of the density and momentum fields, in 3D.

    As :class:`solver.probes_structure.FlowProbe` on ``nb^3`` cubic boxes of side ``b = L / nb``
    (``nb = round(L / (box d))``). The noise correction of ``flow_energy`` is dimension-free (for
    independent velocities ``|J_c|^2 / (2 M_c)`` has the mean ``(3/2) T`` and ``K_in,c`` the mean
    ``(n_c - 1)(3/2) T``). Modes ``j(k) = sum_c J_c exp(-i k.r_c)`` split into the longitudinal
    (sound) part ``j_L = (k.j)/|k|`` and the two transverse (shear) components ``j_T = j - k (k.j)/k^2``,
    ``|j_T|^2 = |j|^2 - |j_L|^2``. The spectra are, as in 2D, ``N <|j_T|^2> / (2 M K(0))`` and
    ``N <|j_L|^2> / (2 M K(0))`` per mode (shell mean): the energy of the mode in units of K(0)/N, so
    equipartition gives ``2 E / 3`` (two shear components) and ``E / 3`` (in 2D ``E/2`` each).
    ``vortex_length``: the first zero of the transverse velocity correlation, the mean of the six
    ``<u_a(r) u_a(r + s e_b)>``, a != b. Shells ``|k| in [(s - 1/2), (s + 1/2)) 2 pi / L`` up to the
    Nyquist wavenumber ``pi / b``. Per-box fields at the taus of option ``taus``: ``flow_snapshot_count``,
    ``flow_snapshot_ux``, ``_uy``, ``_uz`` on dims ``(flow_snapshot, box_z, box_y, box_x)``."""

    def __init__(self, scene, options):
        super().__init__(scene, options)
        nb, L = self._nb, self._L
        dk = 2.0 * math.pi / L
        kz = dk * np.fft.fftfreq(nb, 1.0 / nb)
        ky = dk * np.fft.fftfreq(nb, 1.0 / nb)
        kx = dk * np.arange(nb // 2 + 1)
        KZ, KY, KX = np.meshgrid(kz, ky, kx, indexing="ij")  # rfftn on (box_z, box_y, box_x)
        kk = np.sqrt(KX * KX + KY * KY + KZ * KZ)
        with np.errstate(invalid="ignore", divide="ignore"):
            self._cx = np.where(kk > 0, KX / kk, 0.0)
            self._cy = np.where(kk > 0, KY / kk, 0.0)
            self._cz = np.where(kk > 0, KZ / kk, 0.0)
        wgt = np.full(kk.shape, 2.0)  # columns 0 < kx < Nyquist stand for themselves and -k
        wgt[:, :, 0] = 1.0
        if nb % 2 == 0:
            wgt[:, :, -1] = 1.0
        shell = np.rint(kk / dk).astype(np.int64)
        smax = self._smax
        use = (kk > 0) & (kk < (smax + 0.5) * dk) & (shell >= 1)
        self._shell = np.where(use, shell - 1, smax).ravel()
        self._wgt = np.where(use, wgt, 0.0).ravel()
        self._modes = np.bincount(self._shell, weights=self._wgt, minlength=smax + 1)[:smax]
        if np.any(self._modes == 0):
            raise RuntimeError("flow probe: an empty wavenumber shell")
        g = (nb, nb, nb)
        self._snap = type(self._snap)(  # the 2D probe's snapshot store, 3D fields
            self._snap.requested,
            {
                "count": (g, np.dtype("int32"), -1),
                "ux": (g, np.dtype("float32"), np.nan),
                "uy": (g, np.dtype("float32"), np.nan),
                "uz": (g, np.dtype("float32"), np.nan),
            },
        )

    def variables(self):
        out = super().variables()
        for key in ("transverse_spectrum", "longitudinal_spectrum"):
            out[key][2]["normalisation"] = (
                "N <|j(k)|^2> / (2 M K(0)) per mode (shell mean); equipartition gives 2E/3 (transverse, "
                "two components) and E/3 (longitudinal)"
            )
        return out

    def fields(self, sim, data=None):
        """Per-box count, mass, momentum (3) and kinetic energy, (nb, nb, nb) each, indexed [z, y, x]."""
        from solver.neighbours3d import box_sums3

        data = self.sample_data(sim) if data is None else data
        x = data.wrapped_positions(self._L)
        v = data.velocities()
        # one pass over the particles (the bits of six numpy.bincount calls; |v|^2 from numpy's einsum)
        v2 = np.einsum("ij,ij->i", v, v)
        return box_sums3(x, v, v2, self._m, float(self._b), int(self._nb))

    def sample(self, sim, k, tau):
        data = self.sample_data(sim)
        cnt, mass, jx, jy, jz, ke = self.fields(sim, data)
        K = float(ke.sum())
        E = float(data.energy())
        K0 = float(getattr(sim, "K0", 0.0)) or (K / E if E > 0 else math.nan)
        occ = cnt > 0
        with np.errstate(invalid="ignore", divide="ignore"):
            kcg = np.where(occ, 0.5 * (jx * jx + jy * jy + jz * jz) / mass, 0.0)
            noise = np.where(cnt >= 2, (ke - kcg) / (cnt - 1), 0.0)
        flow = float(np.sum(np.where(cnt >= 2, kcg - noise, 0.0))) / K0
        fx, fy, fz = np.fft.rfftn(jx), np.fft.rfftn(jy), np.fft.rfftn(jz)
        fr = np.fft.rfftn(cnt.astype(np.float64))
        jl = self._cx * fx + self._cy * fy + self._cz * fz
        pl = jl.real**2 + jl.imag**2
        pall = sum(f.real**2 + f.imag**2 for f in (fx, fy, fz))
        pt = np.maximum(pall - pl, 0.0)
        norm = self._n / (2.0 * self._M * K0)
        out = {
            "flow_energy": np.float64(flow),
            "thermal_energy": np.float64(E - flow),
            "flow_energy_uncorrected": np.float64(float(kcg.sum()) / K0),
            "transverse_spectrum": norm * self._shell_mean(pt),
            "longitudinal_spectrum": norm * self._shell_mean(pl),
            "structure_factor": self._shell_mean(fr.real**2 + fr.imag**2) / self._n,
            "vortex_length": np.float64(self._vortex_length3(occ, mass, (jx, jy, jz))),
        }
        due = self._snap.due(tau)
        if due.size:
            with np.errstate(invalid="ignore", divide="ignore"):
                u = [np.where(occ, j / mass, np.nan) for j in (jx, jy, jz)]
            for i in due:
                self._snap.tau[i] = tau
                self._snap.fields["count"][i] = cnt
                for name, ui in zip(("ux", "uy", "uz"), u, strict=True):
                    self._snap.fields[name][i] = ui
        return out

    def _vortex_length3(self, occ, mass, j):
        """First zero of the transverse velocity correlation (in d): the six components u_a along
        axis b != a (array axis of x is 2, of y 1, of z 0), over the occupied boxes."""
        nb = self._nb
        w = occ.astype(np.float64)
        with np.errstate(invalid="ignore", divide="ignore"):
            u = [np.where(occ, ja / mass, 0.0) for ja in j]

        def corr(a, axis):  # circular autocorrelation along `axis`, summed over the other axes
            f = np.fft.rfft(a, axis=axis)
            p = f.real**2 + f.imag**2
            other = tuple(ax for ax in range(3) if ax != axis)
            return np.fft.irfft(np.sum(p, axis=other), n=nb)

        array_axis = (2, 1, 0)  # component x varies along array axis 2, y along 1, z along 0
        num = np.zeros(nb)
        den = np.zeros(nb)
        for comp in range(3):
            for along in range(3):
                if along != comp:
                    num += corr(u[comp], array_axis[along])
                    den += corr(w, array_axis[along])
        half = nb // 2 + 1
        with np.errstate(invalid="ignore", divide="ignore"):
            c = num[:half] / den[:half]
        for r in range(1, half):
            if c[r] <= 0.0:
                r0 = r - 1 + c[r - 1] / (c[r - 1] - c[r])
                return r0 * self._b / self._d
        return math.nan

    def extra(self):
        out = super().extra()
        grid = ("flow_snapshot", "box_z", "box_y", "box_x")
        for name, axis in (("ux", "x"), ("uy", "y"), ("uz", "z")):
            out[f"flow_snapshot_{name}"] = (
                grid,
                self._snap.fields[name].copy(),
                {"units": "m s-1", "long_name": f"coarse-grained velocity {axis} (NaN: empty box)"},
            )
        out["flow_snapshot_count"] = (
            grid,
            self._snap.fields["count"].copy(),
            {"units": "1", "long_name": "spheres per box (-1: snapshot not reached)"},
        )
        return out


# ---- order ---------------------------------------------------------------------------------------------
class OrderProbe3(OrderProbe):
    """Bond-orientational order of spheres: Steinhardt's q6 and the crystalline fraction (in place of psi6).

    For sphere i with the n_i neighbours j within ``cutoff`` (option, in d; distance <= cutoff):
    ``q_6m(i) = (1/n_i) sum_j Y_6^m(r_ij)`` and ``q6_i = sqrt(4 pi/13 sum_m |q_6m(i)|^2)`` (Steinhardt,
    Nelson & Ronchetti, Phys. Rev. B 28 (1983) 784; kernels :func:`solver.neighbours3d.q6_vectors`,
    :func:`~solver.neighbours3d.q6_local`). A perfect fcc crystal with its 12 nearest neighbours has
    q6 = 0.575, hcp 0.485, an ideal gas about ``1/sqrt(n_i)``.

    * ``q6_mean(tau)``: ``(1/N) sum_i q6_i`` (0 for a sphere without neighbours);
    * ``q6_global(tau)``: Steinhardt's global ``Q6 = sqrt(4 pi/13 sum_m |Q_6m|^2)`` with ``Q_6m`` the mean
      of ``Y_6^m`` over all bonds (small for crystallites of random orientation);
    * ``crystalline_fraction(tau)``: the fraction of all N spheres with at least ``min_neighbours``
      solid-like bonds, a bond (i, j) being solid-like when
      ``d6(i, j) = sum_m q_6m(i) q_6m(j)* / (|q_6(i)| |q_6(j)|) > threshold`` (the q6.q6 criterion of
      ten Wolde, Ruiz-Montero & Frenkel, Faraday Discuss. 104 (1996) 93; kernel
      :func:`~solver.neighbours3d.q6_bonds`).

    In 3D the options ``threshold`` and ``min_neighbours`` are therefore the bond threshold of d6 and the
    number of solid-like bonds; their defaults are the 2D ones (0.7 and 5) so that options do not depend
    on the dimension. Common hard-sphere values are cutoff 1.4 d (between the fcc shells at d and
    sqrt(2) d), threshold 0.7 and 7 bonds (Filion et al., J. Chem. Phys. 133 (2010) 244115), as
    ``jobs/spheres3d.toml`` sets them.

    Per-particle values at the taus of option ``taus``: ``q6_snapshot`` (float32), ``q6_snapshot_neighbours``
    and ``q6_snapshot_bonds`` (solid-like bonds) on dims ``(order_snapshot, particle)``, and
    ``order_snapshot_tau``.
    """

    def __init__(self, scene, options):
        super().__init__(scene, options)
        from solver import neighbours3d  # noqa: F401

        n = scene.n_particles
        self._snap = type(self._snap)(  # the 2D probe's snapshot store, 3D fields
            self._snap.requested,
            {
                "q6": ((n,), np.dtype("float32"), np.nan),
                "neighbours": ((n,), np.dtype("int16"), -1),
                "bonds": ((n,), np.dtype("int16"), -1),
            },
        )

    def variables(self):
        f8 = np.dtype("float64")
        a = {"units": "1", "cutoff": self.options["cutoff"]}
        return {
            "q6_mean": (("tau",), f8, {**a, "long_name": "mean local Steinhardt order (1/N) sum q6_i"}),
            "q6_global": (
                ("tau",),
                f8,
                {**a, "long_name": "global Steinhardt order Q6 over all bonds"},
            ),
            "crystalline_fraction": (
                ("tau",),
                f8,
                {
                    **a,
                    "long_name": "fraction of spheres with >= min_neighbours solid-like bonds "
                    "(q6.q6 > threshold)",
                    "threshold": self.options["threshold"],
                    "min_neighbours": self.options["min_neighbours"],
                },
            ),
        }

    def q6(self, positions):
        """(q6 (N,), Q6 global, neighbour counts (N,) int64, solid-like bonds (N,) int64) for (N, 3) in m."""
        from solver import neighbours3d as nb3

        x = np.ascontiguousarray(_wrapped_positions(positions, self._L))
        threshold = float(self.options["threshold"])
        # the sums of q6_vectors in their order and the bonds of q6_bonds in one sweep (the same bits)
        re, im, nnb, bonds = nb3.q6_sweep(x, self._L, self._rc, threshold)
        if nnb.size != x.shape[0]:  # fewer than 3 cells a side: the pair list
            pairs = nb3.sorted_pairs3(x, self._L, self._rc)
            re, im, nnb = nb3.q6_vectors(*pairs, self._rc)
            bonds = nb3.q6_bonds(*pairs, self._rc, re, im, threshold)
        q = nb3.q6_local(re, im)
        total = float(nnb.sum())
        if total > 0:
            gre = (nnb[:, None] * re).sum(axis=0) / total
            gim = (nnb[:, None] * im).sum(axis=0) / total
            s = gre[0] ** 2 + gim[0] ** 2 + 2.0 * float(np.sum(gre[1:] ** 2 + gim[1:] ** 2))
            Q = math.sqrt(4.0 * math.pi / 13.0 * s)
        else:
            Q = 0.0
        return q, Q, nnb, bonds

    def psi6(self, positions):
        raise ValueError("probe 'order': psi6 has no form in dimension 3 (use q6)")

    def sample(self, sim, k, tau):
        q, Q, nnb, bonds = self.q6(self.sample_data(sim).positions())
        n = q.size
        crystal = bonds >= self.options["min_neighbours"]
        big = np.iinfo(np.int16).max
        for i in self._snap.due(tau):
            self._snap.tau[i] = tau
            self._snap.fields["q6"][i] = q
            self._snap.fields["neighbours"][i] = np.minimum(nnb, big)
            self._snap.fields["bonds"][i] = np.minimum(bonds, big)
        return {
            "q6_mean": np.float64(q.sum() / n),
            "q6_global": np.float64(Q),
            "crystalline_fraction": np.float64(np.count_nonzero(crystal) / n),
        }

    def extra(self):
        sp = ("order_snapshot", "particle")
        return {
            "order_snapshot_tau": (
                ("order_snapshot",),
                self._snap.tau.copy(),
                {"units": "1", "long_name": "reduced time tau of the q6 snapshot (NaN: not reached)"},
            ),
            "order_snapshot_requested_tau": (
                ("order_snapshot",),
                self._snap.requested.copy(),
                {"units": "1", "long_name": "requested reduced time of the q6 snapshot"},
            ),
            "q6_snapshot": (
                sp,
                self._snap.fields["q6"].copy(),
                {"units": "1", "long_name": "q6 of each particle (particle order of the snapshot probe)"},
            ),
            "q6_snapshot_neighbours": (
                sp,
                self._snap.fields["neighbours"].copy(),
                {
                    "units": "1",
                    "long_name": "neighbours within the cutoff of each particle (-1: not reached)",
                },
            ),
            "q6_snapshot_bonds": (
                sp,
                self._snap.fields["bonds"].copy(),
                {
                    "units": "1",
                    "long_name": "solid-like bonds (q6.q6 > threshold) of each particle (-1: not reached)",
                },
            ),
        }


#: The probes with a 3D form (name -> class), built once by :func:`forms_3d`.
_FORMS_3D: dict[str, type] | None = None


def forms_3d(base: Mapping[str, type]) -> dict[str, type]:
    """The probe classes of a 3D scene (name -> class), given the 2D classes ``base`` (name -> class):
    ``energy`` and ``collision_counts`` are the 2D classes, the others their 3D forms. A name missing
    here refuses a 3D scene (:func:`check_dimension`). Built once; the dict returned is the registry."""
    global _FORMS_3D
    if _FORMS_3D is None:
        built = _on_2d_classes(base)
        _FORMS_3D = {
            "energy": base["energy"],
            "clusters": ClusterProbe3,
            "rdf": built["rdf"],
            "collision_counts": base["collision_counts"],
            "snapshot": built["snapshot"],
            "velocity": built["velocity"],
            "flow": FlowProbe3,
            "order": OrderProbe3,
        }
    return _FORMS_3D


def check_dimension(names, scene, available: Mapping[str, type]) -> int:
    """The scene's dimension, after checking that every probe in ``names`` has a form in it
    (``available``: the probe classes of that dimension); a ValueError names the probe otherwise."""
    d = dimension_of(scene)
    if d == 2:
        return d
    if d != 3:
        raise ValueError(f"Scene.dimension = {d!r}: the probes exist in dimension 2 and 3 only")
    missing = [n for n in names if n not in available]
    if missing:
        raise ValueError(
            f"probe {missing[0]!r} has no form in dimension 3 (3D probes: {', '.join(available)}); "
            "leave it out of probes.names for a 3D scene"
        )
    return d
