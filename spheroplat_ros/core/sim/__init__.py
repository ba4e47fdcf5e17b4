"""Simulated CiA 402 drives on a CAN bus, for tests, benchmarks and the demo.

* :mod:`.sim_drive`: the drives: CANopen protocol and motor model
"""
