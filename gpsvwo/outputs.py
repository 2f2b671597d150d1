"""The files ``gpsvwo run`` (:meth:`gpsvwo.Estimator.run` with ``out_dir``) writes: one list,
used by the writer, :func:`gpsvwo.read_result`, ``run --help``, the run summary and ``--force``.
"""

from __future__ import annotations

#: Every file a run writes in its output folder, in the order the summary lists them.
RUN_OUTPUTS: tuple[str, ...] = ("trajectory.tum", "extrinsic.csv", "metrics.json",
                                "diagnostics.json")
#: The outputs :func:`gpsvwo.read_result` needs (``diagnostics.json`` is optional there:
#: folders written before it existed lack it).
RUN_OUTPUTS_REQUIRED: tuple[str, ...] = ("trajectory.tum", "extrinsic.csv", "metrics.json")
