"""Test support that users of gpsvwo can use too: numerical Jacobians and tolerances in
units of rounding (:mod:`gpsvwo.testing.numeric`), fault injection into KAIST-format
folders (:mod:`gpsvwo.testing.faults`), and the synthetic drive, a back-end's input events
with exact truth (:mod:`gpsvwo.testing.drive`)::

    from gpsvwo.testing import assert_close_ulps, numerical_jacobian
    from gpsvwo.testing import faults
    faults.gps_jump(faults.copy_sequence(drive, tmp / "jump"), 40.0, 5.0, 200.0)
    from gpsvwo.testing.drive import SynthConfig, make_drive
    events = make_drive(SynthConfig(duration_s=30.0, camera=False)).events
"""

from gpsvwo.testing.numeric import (
    ULPS,
    LazyMap,
    assert_close_ulps,
    numerical_jacobian,
    ulp_tolerance,
)

__all__ = ["ULPS", "LazyMap", "assert_close_ulps", "numerical_jacobian", "ulp_tolerance"]
