"""``gpsvwo config``: print the full configuration as commented YAML, or its reference.

The comments and the reference are generated from the config dataclasses themselves: each
key's text is its entry in the ``Attributes:`` section of its dataclass's docstring, so the
code stays the single source. ``docs/config_reference.md`` is the output of
``gpsvwo config --markdown`` (a test checks that it is up to date).
"""

from __future__ import annotations

import argparse
import dataclasses
import enum
import re
import textwrap
import types
import typing
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, get_args, get_origin, get_type_hints

from gpsvwo.errors import ConfigError

#: Allowed values of plain-string keys that are checked by hand (path -> values).
_STR_CHOICES: dict[str, tuple[str, ...]] = {"backend": ("msckf", "smoother")}

_HEADER = """\
gpsvwo configuration: every key, with its default value.
Use it with `gpsvwo run DATASET --config FILE` or `gpsvwo.load_config("FILE")`. Keys left
out keep their defaults; an unknown key is an error that lists the valid ones. This is
tuning only: the calibration (camera intrinsics, encoder parameters, camera extrinsics)
comes from the data set's own files."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``gpsvwo config``."""
    g = p.add_mutually_exclusive_group()
    g.add_argument("--dump", action="store_true",
                   help="print the full configuration as YAML with a comment per key "
                   "(the defaults, or FILE completed with the defaults)")
    g.add_argument("--markdown", action="store_true",
                   help="print the configuration reference (docs/config_reference.md)")
    p.add_argument("--config", metavar="FILE",
                   help="a YAML config to validate (and to dump with --dump)")


def run(args: argparse.Namespace) -> int:
    """Execute ``gpsvwo config``; returns the exit code."""
    from gpsvwo.run_config import Config, load_config

    cfg = load_config(args.config)
    if args.markdown:
        if args.config:
            raise ConfigError("--markdown documents the defaults; it takes no --config")
        print(markdown_reference(Config), end="")
    elif args.dump:
        print(dump_yaml(cfg), end="")
    elif args.config:
        print(f"{args.config}: valid (backend {cfg.backend}, variant {cfg.active_variant})")
    else:
        raise ConfigError("nothing to do: give --dump, --markdown or --config FILE")
    return 0


# --------------------------------------------------------------------------- docstrings
_ROLE = re.compile(r":\w+:`~?([^`]+)`")


def _clean(text: str) -> str:
    """Docstring markup to plain Markdown: ``x`` -> `x`, :class:`a.B` -> `a.B`."""
    return _ROLE.sub(r"`\1`", text).replace("``", "`")


def attribute_docs(cls: type) -> dict[str, str]:
    """The entries of the ``Attributes:`` section of ``cls``'s docstring, one line each."""
    doc = cls.__doc__ or ""
    lines = textwrap.dedent("\n".join(doc.splitlines()[1:])).splitlines()
    out: dict[str, str] = {}
    inside = False
    indent: int | None = None
    current: str | None = None
    for line in lines:
        if not inside:
            inside = line.strip() == "Attributes:"
            continue
        if not line.strip():
            current = None
            continue
        ind = len(line) - len(line.lstrip())
        if indent is None:
            indent = ind
        if ind < indent:
            break  # the next section
        m = re.match(r"(\w+)(?: \([^)]*\))?: ?(.*)", line.strip())
        if ind == indent and m:
            current = m.group(1)
            out[current] = m.group(2).strip()
        elif current is not None:
            out[current] = f"{out[current]} {line.strip()}".strip()
    return out


@dataclass(frozen=True)
class KeyInfo:
    """One key of the configuration tree.

    Attributes:
        path: dotted path (``msckf.variant``).
        name: the key itself (``variant``).
        depth: 0 for the root's keys.
        doc: its text from the ``Attributes:`` section ('' when undocumented).
        type_text: a short description of the accepted values.
        default: the default value (a dataclass instance for a section).
        section: the dataclass type when the key is a section, else None.
        owner: the dataclass that declares the key.
    """

    path: str
    name: str
    depth: int
    doc: str
    type_text: str
    default: Any
    section: type | None
    owner: type


def _is_section(tp: Any) -> bool:
    return dataclasses.is_dataclass(tp) and isinstance(tp, type)


def _type_text(tp: Any, path: str) -> str:
    if path in _STR_CHOICES:
        return "one of " + ", ".join(f"`{c}`" for c in _STR_CHOICES[path])
    from gpsvwo.config import constraints_text

    if get_origin(tp) is typing.Annotated:
        base = get_args(tp)[0]
        cons = constraints_text(tp)
        text = _type_text(base, "")
        return f"{text} {cons}" if cons else text
    origin = get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in get_args(tp) if a is not type(None)]
        inner = " or ".join(_type_text(a, "") for a in args)
        return f"{inner} or `null`" if type(None) in get_args(tp) else inner
    if origin is typing.Literal:
        return "one of " + ", ".join(f"`{v}`" for v in get_args(tp))
    if origin is tuple:
        targs = get_args(tp)
        if len(targs) == 2 and targs[1] is Ellipsis:
            return f"list of {_type_text(targs[0], '')}"
        if len(set(targs)) == 1:
            return f"list of {len(targs)} {_type_text(targs[0], '')}s"
        return "list [" + ", ".join(_type_text(a, "") for a in targs) + "]"
    if origin is list:
        return f"list of {_type_text(get_args(tp)[0], '')}"
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        return "one of " + ", ".join(f"`{m.value}`" for m in tp)
    if _is_section(tp):
        return "section"
    return {bool: "boolean", int: "integer", float: "number", str: "string"}.get(
        tp, getattr(tp, "__name__", str(tp)))


def iter_keys(cls: type, default: Any = None, prefix: str = "",
              depth: int = 0) -> Iterator[KeyInfo]:
    """Every key of the dataclass tree rooted at ``cls``, depth first, in field order.

    A nested section's composed fields (set at the root, :func:`gpsvwo.config.composed`) are
    not its keys and are left out."""
    from gpsvwo.config import composed_key

    inst = cls() if default is None else default
    hints = get_type_hints(cls, include_extras=True)
    docs = attribute_docs(cls)
    for f in dataclasses.fields(cls):
        if not f.init or (depth > 0 and composed_key(f)):
            continue
        path = f"{prefix}{f.name}"
        tp = hints[f.name]
        value = getattr(inst, f.name)
        section = tp if _is_section(tp) else None
        yield KeyInfo(path, f.name, depth, _clean(docs.get(f.name, "")), _type_text(tp, path),
                      value, section, cls)
        if section is not None:
            yield from iter_keys(section, value, f"{path}.", depth + 1)


def undocumented(cls: type) -> list[str]:
    """Paths of the keys whose dataclass docstring does not describe them."""
    return [k.path for k in iter_keys(cls) if not k.doc]


# --------------------------------------------------------------------------- YAML
def yaml_scalar(value: Any) -> str:
    """One value in YAML flow style, as :func:`yaml.safe_load` reads it back exactly."""
    import yaml

    from gpsvwo.config import to_dict

    text = str(yaml.safe_dump(to_dict(value), default_flow_style=True, width=10_000,
                              allow_unicode=True)).strip()
    if text.endswith("\n..."):
        text = text[: -len("\n...")]
    elif text.endswith("..."):
        text = text[:-3].rstrip()
    return text


def _comment(text: str, indent: str, width: int = 96) -> list[str]:
    return [f"{indent}# {line}" for line in
            textwrap.wrap(text, width=max(40, width - len(indent) - 2),
                          break_on_hyphens=False, break_long_words=False)]


def dump_yaml(cfg: Any) -> str:
    """The whole configuration ``cfg`` as YAML, each key preceded by its documentation.

    ``load_config`` reads the text back to an equal configuration.
    """
    lines = [f"# {line}".rstrip() for line in _HEADER.splitlines()]
    for k in iter_keys(type(cfg), cfg):
        indent = "  " * k.depth
        if k.depth == 0:
            lines.append("")
        text = k.doc
        choices = re.findall(r"`([^`]+)`", k.type_text) if k.type_text.startswith("one of") else []
        if choices and not all(f"`{c}`" in text for c in choices):
            text = f"{text} One of: {', '.join(choices)}.".strip()
        lines.extend(_comment(text, indent))
        if k.section is not None:
            lines.append(f"{indent}{k.name}:")
        else:
            lines.append(f"{indent}{k.name}: {yaml_scalar(k.default)}")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- Markdown
def _first_line(cls: type) -> str:
    return _clean((cls.__doc__ or "").strip().splitlines()[0]) if cls.__doc__ else ""


def markdown_reference(cls: type) -> str:
    """The configuration reference: one table per section, generated from ``cls``."""
    out = [
        "# Configuration reference",
        "",
        "<!-- Generated by `gpsvwo config --markdown` from the config dataclasses' docstrings."
        " Do not edit: change the docstrings and regenerate (tests/test_docs.py checks). -->",
        "",
        "Every key gpsvwo reads from a YAML config file (`--config FILE`) or a mapping "
        "(`gpsvwo.load_config`), with its default. `gpsvwo config --dump` prints the same as "
        "a commented YAML file to start from; docs/configuration.md explains how the "
        "sections fit together. Calibration is not configured here: it comes from the data "
        "set.",
        "",
    ]
    keys = list(iter_keys(cls))
    sections: list[tuple[str, type, str]] = [("", cls, _first_line(cls))]
    sections += [(k.path, k.section, k.doc) for k in keys if k.section is not None]
    for path, sec_cls, doc in sections:
        out.append(f"## `{path}`" if path else "## The root")
        out.append("")
        where = f"`{sec_cls.__module__}.{sec_cls.__qualname__}`"
        text = doc[:1].upper() + doc[1:].rstrip(".")
        out.append(f"{text}. Dataclass {where}." if doc else f"Dataclass {where}.")
        out.append("")
        out.append("| key | default | values | meaning |")
        out.append("|---|---|---|---|")
        depth = path.count(".") + 1 if path else 0
        for k in keys:
            if k.depth != depth or not k.path.startswith(f"{path}." if path else ""):
                continue
            default = "(section)" if k.section is not None else f"`{yaml_scalar(k.default)}`"
            name = f"[`{k.name}`](#{k.path.replace('.', '')})" if k.section else f"`{k.name}`"
            doc = k.doc.replace("|", "\\|")
            out.append(f"| {name} | {default} | {k.type_text} | {doc} |")
        out.append("")
    return "\n".join(out)
