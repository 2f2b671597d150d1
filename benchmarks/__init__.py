"""The benchmarks: ``python -m benchmarks`` lists and regenerates the committed results.

``manifest.yaml`` names every file under ``results/`` and the command that writes it
(:mod:`benchmarks.manifest`); ``python -m benchmarks page`` writes ``docs/results.md`` from
them (:mod:`benchmarks.results_page`). The scripts themselves run as files
(``python benchmarks/<area>/<script>.py``), not as modules of this package.
"""
