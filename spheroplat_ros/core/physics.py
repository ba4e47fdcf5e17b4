"""Physical constants that more than one part of the core uses (SI units).

>>> STANDARD_GRAVITY
9.80665
"""

#: Standard gravity g_n (m/s²), ISO 80000-3 / CGPM 1901: the specific force an IMU at
#: rest reads on its up axis (REP 145), and the weight per kg of the chair's payload.
STANDARD_GRAVITY = 9.80665
