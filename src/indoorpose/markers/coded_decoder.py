"""Bounded-distance decoding of the coded targets' 24-sector rings against a dictionary of valid codes.

A ring read with some sectors *erased* (not readable) is matched against every code at turns of -1, 0, +1
sector; it is accepted only with a safety margin, ``2 errors + erasures <= d - 1 - safety`` for the
dictionary's minimum distance d (or, with no error, up to ``d - 2`` erasures), so that a partly hidden or misread ring
yields a wrong id only when several
sectors are misread confidently. Written here because no library decodes this code family.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

from indoorpose.markers.coded_codes import N_SECTORS, codebook, min_distance, popcount, rotate

__all__ = ["DecodeResult", "CodeDictionary", "codebook_distance_cached"]


@dataclass(frozen=True)
class DecodeResult:
    """Outcome of decoding one ring.

    Attributes
    ----------
    code_id : int or None
        Decoded id, None when rejected.
    errors : int
        Sectors corrected.
    erasures : int
        Sectors that could not be read.
    shift : int
        Sectors by which the baseline estimate was off (-1, 0, +1).
    reason : str
    """

    code_id: int | None
    errors: int
    erasures: int
    shift: int = 0
    reason: str = ""


class CodeDictionary:
    """The set of valid codes and its bounded-distance decoder.

    Parameters
    ----------
    codes : array_like of int, optional
        Default: the recommended code book. A site map's codes may be given instead; its own
        minimum distance (over -1, 0, +1 turns) then sets how much can be corrected.
    safety : int
        Reading errors that must remain detectable after a correction: a read is accepted
        only if ``2 errors + erasures <= d - 1 - safety``. With the code book (d = 5) and the
        default 2, one misread sector (or two erased) is corrected, and a wrong id needs at
        least four sectors misread confidently.
    """

    SHIFTS = (-1, 0, 1)

    def __init__(self, codes: ArrayLike | None = None, safety: int = 2) -> None:
        self.safety = int(safety)
        c = codebook() if codes is None else np.unique(np.asarray(codes, dtype=np.uint32))
        if c.size == 0:
            raise ValueError("CodeDictionary: no codes")
        self.codes = c
        self.distance = codebook_distance_cached(c) if codes is not None else 5
        self._rotated = np.stack([rotate(c, s) for s in self.SHIFTS])  # (3, n)
        self._place = np.array([1 << (N_SECTORS - 1 - k) for k in range(N_SECTORS)], np.int64)

    def decode(self, bits: NDArray[np.uint8], known: NDArray[np.bool_]) -> DecodeResult:
        """Decode read sector values.

        Parameters
        ----------
        bits : ndarray, shape (24,)
            Sector values in reading order (0/1); ignored where ``known`` is False.
        known : ndarray of bool, shape (24,)
            False for erased sectors.

        Returns
        -------
        DecodeResult
        """
        n_er = int(np.count_nonzero(~known))
        budget = self.distance - 1 - self.safety
        if n_er > max(budget, self.distance - 2, 0):
            return DecodeResult(None, 0, n_er, 0, f"{n_er} sectors unreadable")
        weights = self._place
        word = np.uint32(int(weights[(bits.astype(bool)) & known].sum()))
        mask = np.uint32(int(weights[known].sum()))
        dist = popcount((self._rotated ^ word) & mask)  # (3, n)
        best_per_code = dist.min(axis=0)
        i = int(np.argmin(best_per_code))
        e = int(best_per_code[i])
        if len(best_per_code) > 1:
            best_per_code[i] = N_SECTORS + 1
            second = int(best_per_code.min())
        else:
            second = N_SECTORS + 1
        shift = self.SHIFTS[int(np.argmin(dist[:, i]))]
        # erasures alone may use one more of the distance than a correction: with no sector in
        # disagreement, a wrong id would need two confident misreads among the known sectors
        pure_erasures = e == 0 and n_er <= self.distance - 2
        if 2 * e + n_er > max(budget, 0) and not pure_erasures:
            return DecodeResult(None, e, n_er, shift, f"no code within reach ({e} errors, {n_er} erasures)")
        if second <= e:
            return DecodeResult(None, e, n_er, shift, "ambiguous between two codes")
        return DecodeResult(int(self.codes[i]), e, n_er, shift)


def codebook_distance_cached(codes: NDArray[np.uint32]) -> int:
    """Minimum distance of a code set over turns of up to two sectors (memoized per set)."""
    return _distance_of(np.sort(np.asarray(codes, dtype=np.uint32)).tobytes())


@lru_cache(maxsize=32)
def _distance_of(key: bytes) -> int:
    return min(min_distance(np.frombuffer(key, dtype=np.uint32)), N_SECTORS)


# ----------------------------------------------------------------------------- geometry helpers
