"""Generate docs/api.md and docs/config_reference.md from the code's docstrings.

    python docs/gen_docs.py            # rewrite both files
    python docs/gen_docs.py --check    # exit 1 if either is out of date (tests/test_docs.py)

The API reference covers every name ``gpsvwo`` exports (``gpsvwo.__all__``); the
configuration reference is ``gpsvwo config --markdown``.
"""

from __future__ import annotations

import argparse
import dataclasses
import enum
import inspect
import re
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

DOCS = Path(__file__).resolve().parent

#: Sections of the API reference and the names in each, in reading order.
GROUPS: list[tuple[str, str, list[str]]] = [
    ("Configuration", "Tuning comes from a YAML file or a mapping; every key is validated "
     "(docs/config_reference.md lists them).",
     ["load_config", "Config", "RunConfig", "TrackerKind", "to_dict"]),
    ("Estimation", "One `Estimator` runs the configured back-end, in batch or streaming.",
     ["Estimator", "Estimate", "EstimateStatus", "Result", "ExtrinsicHistory", "read_result",
      "ReorderBuffer"]),
    ("Data", "Readers, measurements and calibration (docs/data_formats.md has the files).",
     ["open_dataset", "Dataset", "sample_dataset_path", "Measurement", "WheelTicks",
      "WheelTwist", "WheelAngles", "Image", "ImageEncoding", "GpsFix", "GpsSource",
      "Calibration", "EncoderCalibration", "CameraCalibration", "Trajectory"]),
    ("Errors", "Everything gpsvwo raises on purpose derives from `GpsvwoError`.",
     ["GpsvwoError", "ConfigError", "DatasetError", "DataFormatError", "NumericalError"]),
]

_ROLE = re.compile(r":\w+:`~?([^`]+)`")
_SECTION = re.compile(r"^(Args|Arguments|Returns|Raises|Attributes|Yields|Example|Examples"
                      r"|Note|Notes):\s*$")


def _inline(text: str) -> str:
    return _ROLE.sub(r"`\1`", text).replace("``", "`")


def doc_to_markdown(doc: str | None) -> str:
    """A Google-style docstring as Markdown: sections bold, their entries as a list."""
    if not doc:
        return ""
    lines = inspect.cleandoc(doc).splitlines()
    out: list[str] = []
    section: str | None = None
    entry_indent: int | None = None
    in_code = False
    for raw in lines:
        line = raw.rstrip()
        m = _SECTION.match(line)
        if m and not raw.startswith(" "):
            section, entry_indent = m.group(1), None
            out += ["", f"**{section}:**", ""]
            continue
        if section is None or not line.strip():
            if section is not None and not line.strip():
                section = None
            if line.endswith("::") and not in_code:
                out.append(_inline(line[:-1]))
                out += ["", "```python"]
                in_code = True
                continue
            if in_code and line.strip() and not raw.startswith(" "):
                out += ["```", ""]
                in_code = False
            out.append(raw if in_code else _inline(line.strip()))
            continue
        indent = len(raw) - len(raw.lstrip())
        if entry_indent is None:
            entry_indent = indent
        text = _inline(line.strip())
        em = re.match(r"([\w*]+)(?: \(([^)]*)\))?: ?(.*)", text)
        if indent == entry_indent and em and section not in ("Returns", "Yields"):
            out.append(f"- `{em.group(1)}`: {em.group(3)}")
        elif indent == entry_indent and section in ("Returns", "Yields", "Note", "Notes",
                                                    "Example", "Examples"):
            out.append(text)
        elif out:
            out[-1] = f"{out[-1]} {text}"
    if in_code:
        out.append("```")
    text = "\n".join(out)
    return re.sub(r"\n{3,}", "\n\n", text).strip()


def _annotation(a: Any) -> str:
    if a is inspect.Parameter.empty:
        return ""
    return a if isinstance(a, str) else inspect.formatannotation(a)


def signature(obj: Callable[..., Any], name: str, *, skip_self: bool = False) -> str:
    """``name(arg: type = default, ...) -> ret`` with the annotations as written."""
    try:
        sig = inspect.signature(obj)
    except (TypeError, ValueError):
        return f"{name}(...)"
    parts: list[str] = []
    star_done = False
    params = list(sig.parameters.values())
    if skip_self and params and params[0].name in ("self", "cls"):
        params = params[1:]
    for p in params:
        if p.name.startswith("_"):
            continue
        if p.kind is p.KEYWORD_ONLY and not star_done:
            parts.append("*")
            star_done = True
        if p.kind is p.VAR_POSITIONAL:
            star_done = True
            parts.append(f"*{p.name}")
            continue
        if p.kind is p.VAR_KEYWORD:
            parts.append(f"**{p.name}")
            continue
        s = p.name
        ann = _annotation(p.annotation)
        if ann:
            s += f": {ann}"
        if p.default is not inspect.Parameter.empty:
            d = p.default
            rep = "<factory>" if d is dataclasses.MISSING else repr(d)
            if isinstance(d, enum.Enum):
                rep = f"{type(d).__name__}.{d.name}"
            s += f" = {rep}" if ann else f"={rep}"
        parts.append(s)
    ret = _annotation(sig.return_annotation)
    text = f"{name}({', '.join(parts)})"
    return f"{text} -> {ret}" if ret and ret != "None" else text


def _members(cls: type) -> list[tuple[str, Any]]:
    out = []
    for k, v in vars(cls).items():
        if k.startswith("_"):
            continue
        if isinstance(v, property) or inspect.isfunction(v) or isinstance(v, classmethod
                                                                           | staticmethod):
            out.append((k, v))
    return out


def document(name: str, obj: Any) -> list[str]:
    """The Markdown section of one public name."""
    out = [f"### `{name}`", ""]
    module = getattr(obj, "__module__", None)
    if isinstance(obj, type) and issubclass(obj, enum.Enum):
        out += [f"Enum `{module}.{obj.__qualname__}`: "
                + ", ".join(f"`{m.name}` = `{m.value!r}`" for m in obj), ""]
        out += [doc_to_markdown(obj.__doc__), ""]
        return out
    if isinstance(obj, type):
        kind = "dataclass" if dataclasses.is_dataclass(obj) else "class"
        if issubclass(obj, Exception):
            bases = ", ".join(b.__name__ for b in obj.__bases__)
            out += [f"Exception `{module}.{obj.__qualname__}` ({bases})", ""]
            out += [doc_to_markdown(obj.__doc__), ""]
            return out
        if name == "Config":
            out += [f"{kind.capitalize()} `{module}.{obj.__qualname__}`: the root "
                    "configuration; its keys are in docs/config_reference.md.", ""]
        else:
            out += [f"{kind.capitalize()} `{module}.{obj.__qualname__}`", "",
                    "```python", signature(obj, name, skip_self=True), "```", ""]
        out += [doc_to_markdown(obj.__doc__), ""]
        for mname, member in _members(obj):
            if isinstance(member, property):
                out += [f"- **`{mname}`** (property): "
                        + doc_to_markdown(member.fget.__doc__ if member.fget else "")
                        .replace("\n\n", " ").replace("\n", " ")]
                continue
            fn = member.__func__ if isinstance(member, classmethod | staticmethod) else member
            out += ["", f"#### `{name}.{mname}`", "", "```python",
                    signature(fn, mname, skip_self=True), "```", "",
                    doc_to_markdown(fn.__doc__)]
        out.append("")
        return out
    if callable(obj) and hasattr(obj, "__code__"):
        out += [f"Function `{module}.{obj.__qualname__}`", "", "```python",
                signature(obj, name), "```", "", doc_to_markdown(obj.__doc__), ""]
        return out
    out += [f"Type alias: `{_inline(str(obj)).replace('gpsvwo.types.', '')}`", ""]
    return out


def api_markdown() -> str:
    """The text of docs/api.md."""
    import gpsvwo

    names = [n for n in gpsvwo.__all__ if n != "__version__"]
    listed = [n for _, _, ns in GROUPS for n in ns]
    missing = sorted(set(names) - set(listed))
    if missing:
        raise SystemExit(f"gen_docs: add {missing} to GROUPS in docs/gen_docs.py")
    out = [
        "# API reference",
        "",
        "<!-- Generated by `python docs/gen_docs.py` from the docstrings. Do not edit: change "
        "the docstrings and regenerate (tests/test_docs.py checks). -->",
        "",
        "Everything below is importable from the top-level package (`import gpsvwo`; "
        "`gpsvwo.Estimator`, ...). The names are resolved on first use, so `import gpsvwo` "
        "stays cheap. The API is typed: `mypy --strict` passes on a client that uses it "
        "(tests/typing_client.py). Frames and names follow docs/conventions.md: `T_E_O` is "
        "the pose of the vehicle frame O in the East-North-Up frame E.",
        "",
    ]
    for title, _, ns in GROUPS:
        out += [f"- [{title}](#{title.lower()}): " + ", ".join(f"`{n}`" for n in ns)]
    out.append("")
    for title, intro, ns in GROUPS:
        out += [f"## {title}", "", intro, ""]
        for n in ns:
            out += document(n, getattr(gpsvwo, n))
    text = "\n".join(out)
    text = re.sub(r"[ \t]+\n", "\n", text)
    return re.sub(r"\n{3,}", "\n\n", text).rstrip() + "\n"


def config_markdown() -> str:
    """The text of docs/config_reference.md."""
    from gpsvwo.commands.config import markdown_reference
    from gpsvwo.run_config import Config

    return markdown_reference(Config)


OUTPUTS: dict[str, Callable[[], str]] = {"api.md": api_markdown,
                                         "config_reference.md": config_markdown}


def main(argv: list[str] | None = None) -> int:
    """Write (or with ``--check`` compare) the generated documents."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="only compare; exit 1 if stale")
    args = ap.parse_args(argv)
    stale = []
    for name, make in OUTPUTS.items():
        text = make()
        path = DOCS / name
        if args.check:
            if not path.exists() or path.read_text(encoding="utf-8") != text:
                stale.append(name)
        else:
            path.write_text(text, encoding="utf-8")
            print(f"wrote {path}")
    if stale:
        print(f"out of date: {', '.join(stale)}; run python docs/gen_docs.py", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

