"""KAIST-format simulator: a car in a city, its sensors, and the folder it writes.

Import the submodules you need (:mod:`~gpsvwo.simulation.simulate`,
:mod:`~gpsvwo.simulation.config`, :mod:`~gpsvwo.simulation.scenarios` ...); this package
imports nothing heavy by itself.
"""
