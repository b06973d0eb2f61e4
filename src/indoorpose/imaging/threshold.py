"""Grey-image pre-processing of seed 004 [Yan2024]: smoothing and global thresholds.

- :func:`gaussian_smooth` (eqs. 26-29: the discrete kernel ``W(i, j) ~ exp(-(i^2 + j^2) / (2 sigma^2))``,
  normalized, convolved with the image; OpenCV's separable ``GaussianBlur``) - the seed's choice,
  since it keeps marker edges; :func:`median_filter` (eqs. 23-24, ``cv2.medianBlur``).
- :func:`minimum_error_threshold` (section 4, eqs. 30-36): the grey histogram as two Gaussian
  classes, object (``<= t``, prior P, mean mu1, sd sigma1) and background; the threshold where the
  total mis-segmentation probability ``E(t) = P E2(t) + Q E1(t)`` is least. For each candidate t the
  classes' parameters are estimated from the histogram split at t and the Kittler-Illingworth
  criterion ``J(t) = 1 + 2 [P ln s1 + Q ln s2] - 2 [P ln P + Q ln Q]`` (the classification error's
  log-likelihood) is minimized; :func:`gaussian_boundary` is eq. 36 itself, the grey level where
  the two weighted Gaussians are equal, which the minimizer satisfies.
- :func:`otsu_threshold` (OpenCV), the usual baseline.

Every threshold returns the last grey level of the *object* (dark) class: object = pixels <= t.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = ["to_grey", "gaussian_smooth", "median_filter", "minimum_error_threshold", "gaussian_boundary",
           "otsu_threshold"]


def to_grey(image: NDArray) -> NDArray[np.uint8]:
    """A uint8 grey image from grey (H, W), BGR (H, W, 3) or BGRA (H, W, 4) uint8 or float [0, 1]."""
    img = np.asarray(image)
    if img.dtype != np.uint8:
        if not np.issubdtype(img.dtype, np.floating):
            raise ValueError(f"images must be uint8 or float in [0, 1], got dtype {img.dtype}")
        img = np.clip(np.rint(img * 255.0), 0, 255).astype(np.uint8)
    if img.ndim == 2:
        return img
    if img.ndim == 3 and img.shape[2] == 3:
        return np.asarray(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), dtype=np.uint8)
    if img.ndim == 3 and img.shape[2] == 4:
        return np.asarray(cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY), dtype=np.uint8)
    raise ValueError(f"expected a grey or BGR image, got shape {img.shape}")


def gaussian_smooth(image: NDArray, sigma: float = 1.0) -> NDArray:
    """Gaussian smoothing ``I' = I * W`` (seed 004 eqs. 28-29), kernel 2 ceil(3 sigma) + 1 wide.

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, C)
    sigma : float
        Pixels; 0 returns the image unchanged.
    """
    if sigma < 0 or not math.isfinite(sigma):
        raise ValueError(f"sigma must be finite and >= 0, got {sigma}")
    if sigma == 0:
        return np.asarray(image)
    k = 2 * int(math.ceil(3.0 * sigma)) + 1
    return cv2.GaussianBlur(np.asarray(image), (k, k), sigmaX=sigma, sigmaY=sigma, borderType=cv2.BORDER_REFLECT)


def median_filter(image: NDArray, size: int = 3) -> NDArray:
    """Median filtering over a ``size`` x ``size`` window (seed 004 eq. 24); ``size`` odd >= 1."""
    if size < 1 or size % 2 == 0:
        raise ValueError(f"median window must be an odd size >= 1, got {size}")
    if size == 1:
        return np.asarray(image)
    return cv2.medianBlur(np.ascontiguousarray(image), size)


def _histogram(image: NDArray) -> NDArray[np.float64]:
    img = to_grey(image)
    return np.bincount(img.ravel(), minlength=256).astype(np.float64)


def minimum_error_threshold(image: NDArray, min_class_fraction: float = 1e-3) -> int | None:
    """Minimum-error threshold (seed 004 section 4; Kittler and Illingworth 1986).

    Parameters
    ----------
    image : ndarray
        Grey or BGR, uint8 (or float in [0, 1]).
    min_class_fraction : float
        Splits leaving a class with fewer pixels than this fraction, or with zero variance, are
        not considered (their Gaussian is degenerate).

    Returns
    -------
    int or None
        t: object = pixels <= t. None if no split gives two non-degenerate classes (e.g. a
        constant or two-level image).
    """
    h = _histogram(image)
    n = h.sum()
    g = np.arange(256, dtype=np.float64)
    c0, c1, c2 = np.cumsum(h), np.cumsum(h * g), np.cumsum(h * g * g)
    P = c0 / n
    Q = 1.0 - P
    with np.errstate(divide="ignore", invalid="ignore"):
        mu1 = c1 / c0
        mu2 = (c1[-1] - c1) / (n - c0)
        v1 = c2 / c0 - mu1 ** 2
        v2 = (c2[-1] - c2) / (n - c0) - mu2 ** 2
        ok = (P >= min_class_fraction) & (Q >= min_class_fraction) & (v1 > 1e-6) & (v2 > 1e-6)
        # J(t) = 1 + 2 [P ln s1 + Q ln s2] - 2 [P ln P + Q ln Q]   (s = standard deviation)
        J = 1.0 + P * np.log(v1) + Q * np.log(v2) - 2.0 * (P * np.log(P) + Q * np.log(Q))
    J = np.where(ok, J, np.inf)
    if not np.any(np.isfinite(J)):
        return None
    return int(np.argmin(J))


def gaussian_boundary(mu1: float, s1: float, mu2: float, s2: float, P: float) -> float:
    """Grey level between mu1 and mu2 where the weighted class densities are equal (seed 004 eq. 36).

    Solves ``s2^2 (t - mu1)^2 - s1^2 (t - mu2)^2 = 2 s1^2 s2^2 ln(s2 P / (s1 (1 - P)))`` for t.

    Parameters
    ----------
    mu1, s1 : float
        Object class mean and standard deviation (the darker class, mu1 < mu2).
    mu2, s2 : float
        Background class.
    P : float
        Object prior, in (0, 1).

    Returns
    -------
    float
        The root in [mu1, mu2] (the midpoint-nearest root when both or neither lie there).
    """
    if not (0 < P < 1) or s1 <= 0 or s2 <= 0:
        raise ValueError(f"need 0 < P < 1 and positive deviations, got P={P}, s1={s1}, s2={s2}")
    rhs = 2.0 * s1 * s1 * s2 * s2 * math.log(s2 * P / (s1 * (1.0 - P)))
    a = s2 * s2 - s1 * s1
    b = -2.0 * (s2 * s2 * mu1 - s1 * s1 * mu2)
    c = s2 * s2 * mu1 * mu1 - s1 * s1 * mu2 * mu2 - rhs
    if abs(a) < 1e-12 * max(s1, s2) ** 2:  # equal variances: linear
        return -c / b
    disc = b * b - 4 * a * c
    if disc < 0:
        return 0.5 * (mu1 + mu2)
    roots = [(-b - math.sqrt(disc)) / (2 * a), (-b + math.sqrt(disc)) / (2 * a)]
    inside = [r for r in roots if min(mu1, mu2) <= r <= max(mu1, mu2)]
    mid = 0.5 * (mu1 + mu2)
    return min(inside or roots, key=lambda r: abs(r - mid))


def otsu_threshold(image: NDArray) -> int | None:
    """Otsu's threshold (``cv2.threshold`` with ``THRESH_OTSU``): object = pixels <= t; None if constant."""
    img = to_grey(image)
    if int(img.min()) == int(img.max()):
        return None
    t, _ = cv2.threshold(img, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    return int(t)
