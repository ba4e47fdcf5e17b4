"""The platform as a mechanism.

* :mod:`.kinematics`: the four-bar linkage and the head centre: forward and inverse
* :mod:`.synthesis`: choosing link lengths that keep the head inside its sphere
* :mod:`.limits`: joint limits and the motion limiter
* :mod:`.joint_scaling`: joint angle (rad) <-> drive position (counts)
* :mod:`.urdf_model`: the URDF, generated from the parameters
* :mod:`.platform_markers`: the bodies in 3D, for RViz markers and the URDF visuals
"""
