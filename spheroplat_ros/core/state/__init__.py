"""What the platform really does, from the drives' CAN traffic alone.

* :mod:`.platform_state`: TPDO1s -> joint states and the head pose, per drive cycle
"""
