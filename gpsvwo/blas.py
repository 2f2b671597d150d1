"""Limit OpenBLAS to one thread around the estimators' small-matrix work."""

from __future__ import annotations

_BLAS_SETTERS = ("scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads",
                 "openblas_set_num_threads")
_BLAS_GETTERS = ("scipy_openblas_get_num_threads64_", "scipy_openblas_get_num_threads",
                 "openblas_get_num_threads")


class single_threaded_blas:  # noqa: N801 - used as a context manager, like threadpoolctl's
    """Limit every loaded OpenBLAS to one thread inside a ``with`` block (restored after).

    The filter multiplies matrices of ~70×70; on a 2-core machine shared with other jobs,
    OpenBLAS's spinning worker threads make such calls 30-150× slower. threadpoolctl does
    the same; this avoids a dependency. Libraries are found in /proc/self/maps (Linux);
    elsewhere it does nothing.
    """

    def __init__(self) -> None:
        self._saved: list[tuple[object, int]] = []

    def __enter__(self) -> single_threaded_blas:
        import ctypes

        try:
            with open("/proc/self/maps", encoding="utf-8") as f:
                paths = sorted({ln.split()[-1] for ln in f if "openblas" in ln.lower()
                                and ln.split()[-1].startswith("/")})
        except OSError:
            return self
        for path in paths:
            try:
                lib = ctypes.CDLL(path)
            except OSError:
                continue
            setter = next((getattr(lib, s) for s in _BLAS_SETTERS if hasattr(lib, s)), None)
            getter = next((getattr(lib, s) for s in _BLAS_GETTERS if hasattr(lib, s)), None)
            if setter is None or getter is None:
                continue
            getter.restype = ctypes.c_int
            self._saved.append((setter, int(getter())))
            setter(ctypes.c_int(1))
        return self

    def __exit__(self, *exc: object) -> None:
        import ctypes

        for setter, n in self._saved:
            setter(ctypes.c_int(n))  # type: ignore[operator]
        self._saved.clear()
