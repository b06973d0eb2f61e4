"""Which implementation of the per-frame numerical kernels a process runs: compiled by Numba, or NumPy array code.

The kernels (image statistics, edge-fitted corners, the resection's IRLS loop) exist twice: scalar loops compiled by
Numba, and NumPy array code that gives the same numbers (to rounding; the tests hold the two together). Numba costs a
process about 0.3 s to import and 0.4 s more at its first call (LLVM's set-up), with its cache on disk or not: more
than the whole of a one-photo ``locate``, where each kernel runs once and NumPy's call overhead is a millisecond. A
stream of frames (``track``, a folder, an experiment) repays that start within a few frames.

So a process runs the NumPy code until it asks for the compiled one (:func:`use_compiled_kernels`), or its
environment says which (:data:`KERNELS_ENV`), or until Numba is loaded anyway (another part of it uses Numba: then
the compiled kernels cost nothing more to start). A task on a Dask worker runs the kernels of the process that
submitted it (:mod:`indoorpose.execution`).

A kernel that Numba's cache on disk does not hold yet (after an install, an upgrade of Numba, an edit of its module)
is compiled at its first call, which takes seconds; :func:`on_first_compile` lets a command say so when it happens,
and :mod:`indoorpose.precompile` (``indoorpose kernels``) compiles them all ahead of time.
"""

from __future__ import annotations

import os
import sys
from typing import Callable

__all__ = ["KERNELS_ENV", "compiled_kernels", "on_first_compile", "use_compiled_kernels"]

#: the environment variable that chooses for a process that has not chosen itself: ``compiled`` or ``numpy``
KERNELS_ENV = "INDOORPOSE_KERNELS"

_CHOICE: dict[str, bool] = {}


def use_compiled_kernels(compiled: bool = True) -> None:
    """Run the Numba-compiled kernels from now on in this process (``False``: the NumPy ones, even with Numba
    loaded). Pipelines over many frames call it at their start."""
    _CHOICE["compiled"] = bool(compiled)


def compiled_kernels() -> bool:
    """Whether the kernels run compiled: as :func:`use_compiled_kernels` said, else as :data:`KERNELS_ENV` says,
    else whether Numba is loaded."""
    if "compiled" in _CHOICE:
        return _CHOICE["compiled"]
    said = os.environ.get(KERNELS_ENV, "").strip().lower()
    if said in ("compiled", "numpy"):
        return said == "compiled"
    if said:
        raise ValueError(f"{KERNELS_ENV}={said!r}: say 'compiled' or 'numpy' (or leave it unset)")
    return "numba" in sys.modules


def on_first_compile(callback: Callable[[str], None]) -> None:
    """Call ``callback(name)`` once, when this process first compiles a kernel rather than loading it from Numba's
    cache on disk; ``name`` is the kernel's ``module.function``. Imports Numba.

    Parameters
    ----------
    callback : callable
        Called on the thread that compiles, before the compilation starts.
    """
    from numba.core import event

    class _First(event.Listener):
        told = False

        def on_start(self, ev) -> None:
            if not self.told:  # (not unregistered here: Numba is iterating over its listeners)
                self.told = True
                fn = ev.data["dispatcher"].py_func
                callback(f"{fn.__module__}.{fn.__qualname__}")

        def on_end(self, ev) -> None:
            pass

    event.register("numba:compile", _First())
