"""The shared front-end: wheel preintegration, visual tracking, and the keyframe events both
back-ends consume (docs/frontend.md).

The folder is the design card's top-level ``frontend/``; it installs, and is imported, as
``gpsvwo.frontend`` only, so that a module never exists twice under two names.
"""

if __name__ != "gpsvwo.frontend":
    raise ImportError(f"import gpsvwo.frontend, not {__name__}: the front-end is part of the "
                      "gpsvwo package (docs/architecture.md, 'One namespace')")
