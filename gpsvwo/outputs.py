"""What gpsvwo writes: the files of ``gpsvwo run`` (:meth:`gpsvwo.Estimator.run` with
``out_dir``) in one list, used by the writer, :func:`gpsvwo.read_result`, ``run --help``, the
run summary and ``--force``; and :func:`plain`, the one conversion of results, reports and
configurations to JSON/YAML data.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

#: Every file a run writes in its output folder, in the order the summary lists them.
RUN_OUTPUTS: tuple[str, ...] = ("trajectory.tum", "extrinsic.csv", "metrics.json",
                                "diagnostics.json")
#: The outputs :func:`gpsvwo.read_result` needs (``diagnostics.json`` is optional there:
#: folders written before it existed lack it).
RUN_OUTPUTS_REQUIRED: tuple[str, ...] = ("trajectory.tum", "extrinsic.csv", "metrics.json")


def plain(x: Any, *, nonfinite: Literal["null", "text", "keep"] = "null") -> Any:
    """``x`` as plain JSON/YAML data.

    Dataclasses become mappings field by field, mappings get string keys, tuples and lists
    become lists (a set a sorted list), enums their value, paths strings, numpy arrays and
    scalars Python numbers and lists; anything else becomes its ``repr``. A non-finite float
    becomes None (``"null"``: JSON has no NaN), its text ``"nan"`` / ``"inf"`` (``"text"``)
    or stays as it is (``"keep"``).
    """
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return {f.name: plain(getattr(x, f.name), nonfinite=nonfinite)
                for f in dataclasses.fields(x)}
    if isinstance(x, Mapping):
        return {str(k): plain(v, nonfinite=nonfinite) for k, v in x.items()}
    if isinstance(x, enum.Enum):
        return plain(x.value, nonfinite=nonfinite)
    if isinstance(x, list | tuple | set | frozenset):
        items = [plain(v, nonfinite=nonfinite) for v in x]
        return sorted(items, key=repr) if isinstance(x, set | frozenset) else items
    if isinstance(x, Path):
        return str(x)
    if hasattr(x, "tolist") and callable(x.tolist) and not isinstance(x, str | bytes):
        return plain(x.tolist(), nonfinite=nonfinite)   # a numpy array or scalar
    if hasattr(x, "__dict__") and type(x).__name__ == "Namespace":
        return plain(vars(x), nonfinite=nonfinite)      # argparse.Namespace
    if isinstance(x, float) and not math.isfinite(x):
        return None if nonfinite == "null" else str(x) if nonfinite == "text" else x
    if x is None or isinstance(x, bool | int | float | str):
        return x
    return repr(x)
