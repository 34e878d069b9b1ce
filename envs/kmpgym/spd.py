"""Geometry of SPD matrices (paper, section 4), implemented in the Rust core.

Every function takes one matrix ``(m, m)`` or a batch ``(N, m, m)`` (any float dtype, C or
Fortran order) and returns the same batching: vectors come back ``(n,)`` or ``(N, n)`` with
``n = m(m+1)/2``.

* :func:`chol_vec` / :func:`chol_unvec` — eq. 1, ``X = AᵀA`` with ``A`` upper-triangular, the
  upper triangle row by row: 2×2 → ``[a11, a12, a22]``.
* :func:`mandel` / :func:`unmandel` — eq. 5, diagonal first, then √2 × off-diagonals by offset:
  3×3 → ``[m11, m22, m33, √2 m12, √2 m23, √2 m13]``; ``‖vec(S)‖ = ‖S‖_F``.
* :func:`log_map` ``(P, Q)`` / :func:`exp_map` ``(P, H)`` — eqs. 2–3, base point first.
* :func:`karcher_mean` — affine-invariant mean, iterated to a tolerance.
* :func:`distance` — ``"log_euclidean"``, ``"affine_invariant"``, ``"jbld"``, ``"jbld_squared"``.
* :func:`check_spd`, :func:`is_spd`, and the explicit projection :func:`nearest_spd`.
* :func:`bounded_exp_map` — ``P^½ expm(clip(S)) P^½`` from bounded tangent coordinates (the
  via-SPD action decode); :func:`saturate_eigenvalues` — eigenvalues clipped to a range.
"""

from kmpgym._spdkmp import (
    bounded_exp_map,
    check_spd,
    chol_unvec,
    chol_vec,
    distance,
    exp_map,
    expm,
    is_spd,
    karcher_mean,
    log_map,
    logm,
    mandel,
    nearest_spd,
    saturate_eigenvalues,
    sqrtm,
    unmandel,
)

METRICS = ("log_euclidean", "affine_invariant", "jbld", "jbld_squared")

__all__ = [
    "METRICS",
    "bounded_exp_map",
    "check_spd",
    "chol_unvec",
    "chol_vec",
    "distance",
    "exp_map",
    "expm",
    "is_spd",
    "karcher_mean",
    "log_map",
    "logm",
    "mandel",
    "nearest_spd",
    "saturate_eigenvalues",
    "sqrtm",
    "unmandel",
]
