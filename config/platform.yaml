# spheroplat_ros: everything about this platform, one ROS 2 parameters file.
# Every node loads it with --ros-args --params-file config/platform.yaml; the core and
# the CLI read it through spheroplat_ros.core.config.load_parameters().
# Units: metres, radians, seconds unless a name says otherwise.
/**:
  ros__parameters:
    # --- four-bar geometry (issue 2; `spheroplat synth` writes this block) ---------
    geometry:
      ground_link: 0.5        # l0, m: ground pivots A-D
      input_crank: 0.5        # l1, m: input crank A-B (crank motor)
      coupler: 0.9            # l2, m: connecting rod B-C, carries the chair
      output_crank: 0.5       # l3, m: output crank D-C (= l1, equal cranks)
      head_height: 1.22       # h, m: rod centre S to the operator's head centre H
      assembly: below         # 'above' or 'below': coupler above / hanging below A-D
      rod_centre_height: 0.6  # m: neutral rod centre above base_link (turntable top)
    limits:
      tilt: 0.3490658503988659   # α, rad (20°): chair tilt limit
      head_radius: 0.010         # r, m: the head centre must stay inside this sphere
      # joint limits shared by the cueing node (shaping) and the driver (enforcing)
      yaw_continuous: false      # true: turntable without end stops (slip ring)
      yaw_min: -3.14159          # rad, turntable end stop (when not continuous)
      yaw_max: 3.14159           # rad
      yaw_velocity: 1.5          # rad/s
      yaw_acceleration: 3.0      # rad/s²
      crank_velocity: 1.0        # rad/s, input crank
      crank_acceleration: 4.0    # rad/s²
