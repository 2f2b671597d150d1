"""Lazy public names (PEP 562): the ``__getattr__`` and ``__dir__`` of a package's exports.

A package lists its public names with the module that defines each, and resolves a name on
its first access, so importing the package loads none of those modules (``gpsvwo``,
``gpsvwo.evaluation``). This module imports nothing but :mod:`importlib`.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping, MutableMapping
from typing import Any

__all__ = ["lazy_dir", "resolve_lazy"]


def resolve_lazy(
    package: str,
    exports: Mapping[str, str],
    name: str,
    namespace: MutableMapping[str, Any],
    prefix: str = "",
) -> Any:
    """The value of ``name`` from the module ``prefix + exports[name]``.

    The value is kept in ``namespace`` (the package's ``globals()``), so later accesses do
    not come back here.

    Args:
        package: the package's name, for the error message.
        exports: public name -> the module that defines it.
        name: the name asked for.
        namespace: the package's globals.
        prefix: prepended to the module names of ``exports``.

    Raises:
        AttributeError: ``name`` is not in ``exports`` (the message of a missing attribute).
    """
    module = exports.get(name)
    if module is None:
        raise AttributeError(f"module {package!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(prefix + module), name)
    namespace[name] = value
    return value


def lazy_dir(namespace: Mapping[str, Any], exports: Mapping[str, str]) -> list[str]:
    """The names a lazy package offers: what it holds and what it resolves on access."""
    return sorted(set(namespace) | set(exports))
