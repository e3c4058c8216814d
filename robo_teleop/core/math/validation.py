"""Input checks shared by the core: finite numbers, shapes, SO(3).

Every public core function validates what it is given and raises
``ValueError`` naming the argument and the problem (docs/design.md, "Bad input and faults":
bad input gets a clear error and changes nothing). Hot-path functions may
skip these checks when they document that they do.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = [
    'as_non_negative_scalar',
    'as_positive_array',
    'as_positive_scalar',
    'all_finite',
    'as_count',
    'as_finite_array',
    'as_finite_scalar',
    'as_finite_vector',
    'check_rotation',
]

#: Up to this many elements, a sum of Python floats is the cheapest finiteness test.
_SMALL = 64


def all_finite(a: np.ndarray) -> bool:
    """True when the float array ``a`` holds no NaN or Inf. Up to 64 elements (a 1 kHz
    message's) by one sum of Python floats, which NaN or Inf anywhere makes non-finite
    (values so large that their sum overflows, over 1e308, count as not finite): a
    quarter of the cost of a numpy reduction.

    >>> all_finite(np.array([1.0, 2.0])), all_finite(np.array([[0.0], [np.nan]]))
    (True, False)
    """
    if a.size <= _SMALL:
        return math.isfinite(sum(a.ravel().tolist()))
    return bool(np.isfinite(a).all())


def as_finite_vector(value, name: str, n: int) -> np.ndarray:
    """``as_finite_array(value, name, (n,))`` with a fast path for the 1 kHz loop: a
    float64 array of shape (n,) is returned as it is (not copied) once found finite.

    >>> as_finite_vector(np.zeros(3), 'f', 3)
    array([0., 0., 0.])
    >>> as_finite_vector([0.0, float('inf')], 'f', 2)
    Traceback (most recent call last):
    ...
    ValueError: f contains NaN or Inf: [ 0. inf]
    """
    if (isinstance(value, np.ndarray) and value.shape == (n,) and value.dtype == np.float64
            and all_finite(value)):
        return value
    return as_finite_array(value, name, (n,))


def as_finite_array(value, name: str, shape: Sequence[int | None] | None = None,
                    *, dtype=float) -> np.ndarray:
    """Return ``value`` as a float array, checking it is finite and of ``shape``.

    ``shape`` entries of ``None`` match any length on that axis.

    >>> as_finite_array([1, 2, 3], 'p', (3,))
    array([1., 2., 3.])
    >>> as_finite_array([1, float('nan')], 'p')
    Traceback (most recent call last):
    ...
    ValueError: p contains NaN or Inf: [ 1. nan]
    """
    try:
        arr = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise ValueError(f'{name} is not numeric: {value!r}') from exc
    if shape is not None:
        if arr.ndim != len(shape) or any(
                want is not None and got != want for got, want in zip(arr.shape, shape)):
            want_s = '(' + ', '.join('N' if s is None else str(s) for s in shape) + ')'
            raise ValueError(f'{name} must have shape {want_s}, got {arr.shape}')
    if not np.all(np.isfinite(arr)):
        raise ValueError(f'{name} contains NaN or Inf: {arr}')
    return arr


def as_finite_scalar(value, name: str) -> float:
    """Return ``value`` as a finite float.

    >>> as_finite_scalar(2, 't')
    2.0
    """
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f'{name} is not a number: {value!r}') from exc
    if not math.isfinite(x):
        raise ValueError(f'{name} must be finite, got {x}')
    return x


def as_positive_scalar(value, name: str) -> float:
    """Return ``value`` as a finite float > 0.

    >>> as_positive_scalar(0.5, 'dt')
    0.5
    >>> as_positive_scalar(0, 'dt')
    Traceback (most recent call last):
    ...
    ValueError: dt must be > 0, got 0
    """
    x = as_finite_scalar(value, name)
    if x <= 0.0:
        raise ValueError(f'{name} must be > 0, got {x:g}')
    return x


def as_non_negative_scalar(value, name: str) -> float:
    """Return ``value`` as a finite float >= 0.

    >>> as_non_negative_scalar(0, 'friction')
    0.0
    """
    x = as_finite_scalar(value, name)
    if x < 0.0:
        raise ValueError(f'{name} must be >= 0, got {x:g}')
    return x


def as_positive_array(value, name: str, shape: Sequence[int | None] | None = None
                      ) -> np.ndarray:
    """Return ``value`` as a finite float array whose every element is > 0.

    >>> as_positive_array([1, 2], 'ratio')
    array([1., 2.])
    """
    x = as_finite_array(value, name, shape)
    if np.any(x <= 0.0):
        raise ValueError(f'{name} must be > 0, got {value}')
    return x


def as_count(value, name: str, minimum: int = 0) -> int:
    """Return ``value`` as an int, checking it is a whole number >= ``minimum``.

    >>> as_count(3.0, 'samples', 1)
    3
    >>> as_count(0, 'samples', 1)
    Traceback (most recent call last):
    ...
    ValueError: samples must be an integer >= 1, got 0
    """
    if isinstance(value, bool) or int(value) != value or value < minimum:
        raise ValueError(f'{name} must be an integer >= {minimum}, got {value!r}')
    return int(value)


def check_rotation(value, name: str = 'R', *, tol: float = 1e-6) -> np.ndarray:
    """Return ``value`` as a 3x3 array, checking it is in SO(3) within ``tol``.

    >>> check_rotation(np.eye(3)).shape
    (3, 3)
    >>> check_rotation(2 * np.eye(3))
    Traceback (most recent call last):
    ...
    ValueError: R is not a rotation: |R^T R - I| = 3 (tol 1e-06)
    """
    R = as_finite_array(value, name, (3, 3))
    err = float(np.max(np.abs(R.T @ R - np.eye(3))))
    if err > tol:
        raise ValueError(f'{name} is not a rotation: |R^T R - I| = {err:.3g} (tol {tol:g})')
    det = float(np.linalg.det(R))
    if det < 0:
        raise ValueError(f'{name} is a reflection, not a rotation: det = {det:.3g}')
    return R
