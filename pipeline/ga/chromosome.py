"""The chromosome: real 2-D Fourier coefficients of the heightfield's z grid.

`FourierChromosome(nx, ny, modes)` maps a ``(ny, nx)`` height grid to a gene
vector and back.  The transform is numpy's real FFT with ``norm="forward"``,
so a gene is an amplitude in mm (the DC gene is the mean height).

Only independent real numbers are genes: the real FFT of a real grid keeps
Hermitian redundancy in the columns ``kx = 0`` (and ``kx = nx/2`` for even
``nx``); there only ``ky >= 0`` is kept, and self-conjugate coefficients keep
just their real part.  With every mode kept the map is a bijection between
real grids and genes (``decode(encode(z)) == z`` to rounding).

With ``modes = K > 0`` only ``|ky| < K, kx < K`` are kept: ``(2K-1)^2`` genes,
a band-limited (smooth) surface.  Genes are ordered from low to high
frequency (by ``max(|ky|, kx)``), so the one-point crossover swaps the fine
detail of the parents and blends one mode.
"""

from __future__ import annotations

import numpy as np


class FourierChromosome:
    """Encode/decode heightfields on a fixed ``(ny, nx)`` grid.

    Parameters
    ----------
    nx, ny : int
        Grid nodes along x and y.
    modes : int
        Keep the lowest ``K x K`` modes (``|ky| < K``, ``kx < K``); 0 keeps all.
    """

    def __init__(self, nx: int, ny: int, modes: int = 0):
        self.nx, self.ny, self.modes = int(nx), int(ny), int(modes)
        self.ncol = self.nx // 2 + 1
        herm_cols = {0} | ({self.nx // 2} if self.nx % 2 == 0 else set())
        entries = []  # (order key, row, col, part)
        for c in range(self.ncol):
            for r in range(self.ny):
                ky = r if r <= self.ny // 2 else r - self.ny
                if self.modes and (abs(ky) >= self.modes or c >= self.modes):
                    continue
                self_conj = (2 * r) % self.ny == 0
                if c in herm_cols and ky < 0 and not self_conj:
                    continue  # the conjugate of (-ky, c): not independent
                key = (max(abs(ky), c), abs(ky) + c, c, ky)
                entries.append((key, r, c, 0))
                if not (c in herm_cols and self_conj):
                    entries.append((key, r, c, 1))
        entries.sort(key=lambda e: (e[0], e[3]))
        self.rows = np.array([e[1] for e in entries], dtype=np.intp)
        self.cols = np.array([e[2] for e in entries], dtype=np.intp)
        self.imag = np.array([e[3] == 1 for e in entries], dtype=bool)
        # Hermitian partners to fill on decode: (row, col) -> ((-row) % ny, col).
        herm = [(r, c) for _, r, c, p in entries
                if p == 0 and c in herm_cols and (2 * r) % self.ny != 0]
        self._herm_r = np.array([h[0] for h in herm], dtype=np.intp)
        self._herm_c = np.array([h[1] for h in herm], dtype=np.intp)
        # Each gene's float64 slot in the flattened complex spectrum (real part, then imaginary).
        self._slot = (self.rows * self.ncol + self.cols) * 2 + self.imag

    @property
    def levels(self) -> np.ndarray:
        """Each gene's frequency level ``max(|ky|, kx)``, ``(G,)`` int (non-decreasing)."""
        ky = np.where(self.rows <= self.ny // 2, self.rows, self.rows - self.ny)
        return np.maximum(np.abs(ky), self.cols)

    @property
    def size(self) -> int:
        """Number of genes."""
        return int(self.rows.size)

    def encode(self, z: np.ndarray) -> np.ndarray:
        """Genes of one grid ``(ny, nx)`` or a batch ``(P, ny, nx)`` -> ``(G,)`` / ``(P, G)``."""
        z = np.asarray(z, dtype=np.float64)
        if z.shape[-2:] != (self.ny, self.nx):
            raise ValueError(f"expected z of shape (..., {self.ny}, {self.nx}), got {z.shape}")
        spec = np.fft.rfft2(z, norm="forward")
        sel = spec[..., self.rows, self.cols]
        return np.where(self.imag, sel.imag, sel.real)

    def decode(self, genes: np.ndarray) -> np.ndarray:
        """Grid ``(ny, nx)`` of genes ``(G,)``, or ``(P, ny, nx)`` of ``(P, G)``."""
        genes = np.asarray(genes, dtype=np.float64)
        if genes.shape[-1] != self.size:
            raise ValueError(f"expected genes of shape (..., {self.size}), got {genes.shape}")
        lead = genes.shape[:-1]
        spec = np.zeros(lead + (self.ny, self.ncol), dtype=np.complex128)
        # One scatter into the spectrum's float64 view: a paper population in 14-18 ms
        # against 25-32 as fancy-indexed complex `+=` (benchmarks/ga_step_overhead.py).
        # Adding 0.0 turns -0.0 into 0.0 as that `+=` on zeros did, so the spectrum
        # and the heights are the same to the bit.
        spec.reshape(lead + (self.ny * self.ncol,)).view(np.float64)[..., self._slot] = genes + 0.0
        if self._herm_r.size:
            spec[..., (-self._herm_r) % self.ny, self._herm_c] = np.conj(
                spec[..., self._herm_r, self._herm_c])
        return np.fft.irfft2(spec, s=(self.ny, self.nx), norm="forward")


class LegendreChromosome:
    """Encode/decode heightfields as tensor-product Legendre polynomials (an option).

    ``z(x, y) = sum_{i, j < K} g_ij P_i(u) P_j(v)`` with ``u, v`` the grid
    mapped onto [-1, 1] (the walls at -1 and 1).  Each basis function is 1 at
    the corner ``u = v = 1``, so a gene is an amplitude in mm, like the FFT's.
    Unlike the periodic FFT, a quadratic surface -- the paraboloid that
    focuses a parallel beam -- is represented exactly from ``K = 3``, with no
    kink at the walls.  ``decode`` is a matrix product; ``encode`` is the
    least-squares projection onto the basis (exact for surfaces in its span).
    Genes are ordered by level ``max(i, j)`` (then ``i + j``), low first, so
    the one-point crossover swaps the higher-order detail.

    Parameters
    ----------
    nx, ny : int
        Grid nodes along x and y.
    modes : int
        K >= 1: polynomial degrees ``0 .. K-1`` along each axis, ``K^2`` genes.
    """

    def __init__(self, nx: int, ny: int, modes: int, total: bool = False):
        from numpy.polynomial import legendre

        self.nx, self.ny, self.modes = int(nx), int(ny), int(modes)
        if self.modes < 1:
            raise ValueError(f"expected modes >= 1 for the Legendre basis, got {modes}")
        K = self.modes
        # total: degrees i + j < K only (a quadratic has 6 terms, not the tensor's 9)
        idx = sorted(((i, j) for i in range(K) for j in range(K) if not total or i + j < K),
                     key=lambda ij: (max(ij), sum(ij), ij[1], ij[0]))
        self.degrees = np.array(idx, dtype=np.intp)          # (G, 2): (degree in x, degree in y)
        px = legendre.legvander(np.linspace(-1.0, 1.0, self.nx), K - 1)   # (nx, K)
        py = legendre.legvander(np.linspace(-1.0, 1.0, self.ny), K - 1)   # (ny, K)
        # basis[g] = P_j(v) P_i(u) on the (ny, nx) grid
        self.basis = np.einsum("yg,xg->gyx", py[:, self.degrees[:, 1]], px[:, self.degrees[:, 0]])
        self._pinv = np.linalg.pinv(self.basis.reshape(self.size, -1).T)   # (G, ny*nx)

    @property
    def levels(self) -> np.ndarray:
        """Each gene's level ``max(i, j)``, ``(G,)`` int (non-decreasing)."""
        return self.degrees.max(axis=1)

    @property
    def size(self) -> int:
        return int(self.degrees.shape[0])

    def encode(self, z: np.ndarray) -> np.ndarray:
        """Least-squares genes of ``(ny, nx)`` or ``(P, ny, nx)`` -> ``(G,)`` / ``(P, G)``."""
        z = np.asarray(z, dtype=np.float64)
        if z.shape[-2:] != (self.ny, self.nx):
            raise ValueError(f"expected z of shape (..., {self.ny}, {self.nx}), got {z.shape}")
        flat = z.reshape(z.shape[:-2] + (-1,))
        return flat @ self._pinv.T

    def decode(self, genes: np.ndarray) -> np.ndarray:
        """Grid ``(ny, nx)`` of genes ``(G,)``, or ``(P, ny, nx)`` of ``(P, G)``."""
        genes = np.asarray(genes, dtype=np.float64)
        if genes.shape[-1] != self.size:
            raise ValueError(f"expected genes of shape (..., {self.size}), got {genes.shape}")
        return np.tensordot(genes, self.basis, axes=([-1], [0]))

    def _map(self, other: "LegendreChromosome") -> tuple[np.ndarray, np.ndarray]:
        """Indices (here, in other) of the (degree x, degree y) terms both chromosomes hold."""
        if (other.nx, other.ny) != (self.nx, self.ny):
            raise ValueError(f"expected a chromosome on the same {self.nx} x {self.ny} grid, "
                             f"got {other.nx} x {other.ny}")
        where = {tuple(d): k for k, d in enumerate(other.degrees)}
        mine = [k for k, d in enumerate(self.degrees) if tuple(d) in where]
        return np.array(mine, dtype=np.intp), np.array([where[tuple(self.degrees[k])] for k in mine],
                                                       dtype=np.intp)

    def embed(self, genes: np.ndarray, coarse: "LegendreChromosome") -> np.ndarray:
        """Genes ``(..., G_coarse)`` of a chromosome with fewer terms as genes of this one.

        The same surface exactly: the terms this chromosome adds get 0
        (coarse-to-fine refinement starts where the coarse search ended).
        """
        genes = np.asarray(genes, dtype=np.float64)
        mine, theirs = self._map(coarse)
        if mine.size != coarse.size:
            raise ValueError(f"expected a coarser chromosome (modes <= {self.modes}), got modes = {coarse.modes}")
        out = np.zeros(genes.shape[:-1] + (self.size,))
        out[..., mine] = genes[..., theirs]
        return out

    def project_to(self, genes: np.ndarray, coarse: "LegendreChromosome") -> np.ndarray:
        """Genes of this chromosome truncated to `coarse`'s terms (exact when the rest are 0)."""
        genes = np.asarray(genes, dtype=np.float64)
        mine, theirs = self._map(coarse)
        out = np.zeros(genes.shape[:-1] + (coarse.size,))
        out[..., theirs] = genes[..., mine]
        return out


BASES = ("fft", "legendre")


def make_chromosome(basis: str, nx: int, ny: int, modes: int):
    """The chromosome `basis` ("fft" or "legendre") on an ``nx x ny`` grid with `modes`."""
    if basis == "legendre":
        return LegendreChromosome(nx, ny, modes)
    return FourierChromosome(nx, ny, modes)
