"""The paper's back-end: the MSCKF GPS-VWO filter with the online V→E extrinsic (issue 5).

Importing this package registers :class:`MsckfBackend` as ``"msckf"`` in
:mod:`gpsvwo.backends.base`.
"""

from gpsvwo.backends.msckf.config import MsckfConfig
from gpsvwo.backends.msckf.filter import ExtrinsicSample, MsckfBackend, NeesInputs

__all__ = ["ExtrinsicSample", "MsckfBackend", "MsckfConfig", "NeesInputs"]
