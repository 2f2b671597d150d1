"""Swappable estimators behind one protocol: the MSCKF and the fixed-lag smoother
(docs/msckf.md, docs/smoother.md).

The folder is the design card's top-level ``backends/``; it installs, and is imported, as
``gpsvwo.backends`` only, so that a module never exists twice under two names.
"""

if __name__ != "gpsvwo.backends":
    raise ImportError(f"import gpsvwo.backends, not {__name__}: the back-ends are part of the "
                      "gpsvwo package (docs/architecture.md, 'One namespace')")
