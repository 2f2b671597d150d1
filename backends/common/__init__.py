"""Pieces shared by the back-ends (the MSCKF and the smoother): the GPS-to-VWO initializer."""
