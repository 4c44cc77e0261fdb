"""Input checks shared by the model, the controllers and the application.

Each check turns a user's value into a float64 array (or a float) or raises a
``ValueError`` that names the parameter, its unit and what was wrong, so that
a typo in a script or a scenario file is reported where it was made.  They
live in the model layer so that every layer above can use them; this module
imports only numpy.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "finite",
    "nonneg",
    "positive",
    "matrix",
    "require_symmetric",
    "require_positive_definite",
]

#: Largest asymmetry max |A − Aᵀ| accepted as rounding, relative to max(1, max |A|).
SYMMETRY_TOL = 1e-12


def finite(name: str, value) -> np.ndarray:
    """``value`` as a float64 array, refused if it is not numeric or holds NaN or Inf."""
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a real number or array; got {value!r}") from exc
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains NaN or Inf: {value!r}")
    return a


def nonneg(name: str, value, unit: str) -> float:
    """A finite number >= 0, or a ValueError naming the parameter and its unit."""
    v = float(value)
    if not np.isfinite(v) or v < 0:
        raise ValueError(f"{name} must be a finite number >= 0 ({unit}); got {v}")
    return v


def positive(name: str, value, unit: str) -> float:
    """A finite number > 0, or a ValueError naming the parameter and its unit."""
    v = float(finite(name, value))
    if not v > 0.0:
        raise ValueError(f"{name} must be > 0 {unit}; got {v}")
    return v


def require_symmetric(name: str, a: np.ndarray, tol: float = SYMMETRY_TOL) -> None:
    """Refuse a square matrix whose asymmetry exceeds ``tol`` relative to its size."""
    asym = float(np.max(np.abs(a - a.T)))
    if asym > tol * max(1.0, float(np.max(np.abs(a)))):
        raise ValueError(f"{name} must be symmetric; max |{name} − {name}ᵀ| = {asym:.3g}")


def require_positive_definite(name: str, a: np.ndarray) -> None:
    """Refuse a symmetric matrix with an eigenvalue <= 0, naming that eigenvalue's axis."""
    ev, evec = np.linalg.eigh(a)
    if ev[0] <= 0.0:
        raise ValueError(
            f"{name} must be positive definite; its eigenvalue {ev[0]:.4g} along axis "
            f"{np.round(evec[:, 0], 3).tolist()} is not"
        )


def matrix(
    name: str,
    value,
    n: int,
    unit: str,
    *,
    diagonal: bool = True,
    row_major: bool = False,
    symmetric: bool = True,
) -> np.ndarray:
    """An (n, n) float64 matrix from a user's value, or a ValueError naming it.

    Accepted forms: an (n, n) array; with ``diagonal``, n numbers (the
    diagonal); with ``row_major``, n² numbers (row after row, as a TOML list
    holds a matrix).  The entries must be finite.  With ``symmetric`` the
    matrix must be symmetric up to rounding (:data:`SYMMETRY_TOL`) and its
    exactly symmetric part ½ (A + Aᵀ) is returned.
    """
    a = finite(name, value)
    if diagonal and a.shape == (n,):
        a = np.diag(a)
    elif row_major and a.shape == (n * n,):
        a = a.reshape(n, n)
    if a.shape != (n, n):
        forms = ([f"{n} entries (the diagonal)"] if diagonal else []) + (
            [f"{n * n} entries (row-major)"] if row_major else []
        )
        want = f"have {' or '.join(forms)}, or be" if forms else "be"
        raise ValueError(f"{name} must {want} a {n}x{n} matrix ({unit}); got shape {a.shape}")
    if symmetric:
        require_symmetric(name, a)
        a = 0.5 * (a + a.T)
    return a
