"""The CANopen master that drives the two motor controllers.

* :mod:`.drive_master`: configuration, start-up, the cycle, the setpoint watchdog and phases
* :mod:`.supervision`: each cause of a quick stop as one named rule
"""
