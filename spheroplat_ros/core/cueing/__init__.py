"""Motion cueing: vehicle motion in, yaw and crank setpoints out.

* :mod:`.washout`: the classical washout with tilt coordination
* :mod:`.parameters`: the ``cueing.*`` parameters, one spec each
* :mod:`.filters`: the washout filters (discretised, checked against scipy.signal)
* :mod:`.input_conventions`: simulator frames, gravity and sign conventions -> ROS FLU
* :mod:`.perception`: vestibular models that score a cueing
"""
