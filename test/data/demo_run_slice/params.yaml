# The parameters this run used (written by spheroplat_ros.core.runs.run_folder).
/**:
  ros__parameters:
    geometry:
      ground_link: 0.1
      input_crank: 1.167
      coupler: 0.922
      output_crank: 1.167
      head_height: 1.22
      assembly: below
      rod_centre_height: 0.6
    limits:
      tilt: 0.3490658503988659
      head_radius: 0.01
      yaw_continuous: false
      yaw_min: -3.14159
      yaw_max: 3.14159
      yaw_velocity: 1.5
      yaw_acceleration: 3.0
      crank_velocity: 1.0
      crank_acceleration: 4.0
    can:
      interface: virtual
      channel: can0
      cycle_period: 0.004
      master_node_id: 127
      master_heartbeat_period: 0.5
      drive_heartbeat_period: 0.5
      tpdo_missing_cycles: 250
    drives:
      yaw:
        node_id: 1
        counts_per_rev: 131072
        gear_ratio: 50.0
        direction: 1
        zero_offset: 0
        following_error_window: 20000
        max_velocity: 2.0
        max_acceleration: 6.0
      crank:
        node_id: 2
        counts_per_rev: 131072
        gear_ratio: 100.0
        direction: -1
        zero_offset: 0
        following_error_window: 40000
        max_velocity: 1.5
        max_acceleration: 8.0
    driver:
      setpoint_timeout: 0.5
      use_bcm_sync: true
      startup_timeout: 5.0
      sdo_timeout: 0.3
      quick_stop_option: 6
      autostart: true
      diagnostics_period: 0.5
    state:
      marker_rate: 30.0
      cycle_backlog: 1000
      cycles_per_publish: 1
      diagnostic_period: 1.0
      trail_length: 200
      velocity_samples: 4
      max_sample_gap: 0.5
      frame_id: base_link
    sim:
      joints:
      - yaw
      - crank
      boot_delay: 0.05
      position_gain: 100.0
      velocity_time_constant: 0.005
      velocity_feedforward: 0.9
      integration_step: 0.0005
      diagnostic_period: 1.0
      yaw:
        initial_position: 0.0
        inject_fault: ''
      crank:
        initial_position: 0.0
        inject_fault: ''
    cueing:
      mode: heading
      input_convention: rep103
      accel_includes_gravity: false
      output_rate: 250.0
      interpolation: linear
      discretisation: zoh
      stale_timeout: 0.2
      stale_return_time: 2.0
      stale_yaw_rate: 0.1
      max_specific_force: 50.0
      max_angular_velocity: 20.0
      tilt_rate_limit: 0.05235987755982989
      tilt_acceleration_limit: 0.3490658503988659
      saturation_knee: 0.8
      tilt:
        order: 2
        frequency: 2.0
        damping: 1.0
        gain: 0.6
      onset:
        order: 1
        frequency: 2.0
        damping: 1.0
        gain: 0.6
      pitch:
        order: 2
        frequency: 1.0
        damping: 1.0
        gain: 0.6
      yaw:
        order: 2
        frequency: 0.05
        damping: 0.7
        gain: 0.8
      spherical:
        yaw_rate_limit: 0.020943951023931952
        yaw_acceleration_limit: 0.03490658503988659
        deadband: 0.1
    demo:
      tpdo_missing_cycles: 250
      heartbeat_period: 0.5
      setpoint_timeout: 0.5
      following_error_scale: 1
      cycles_per_publish: 1
      max_recoveries: 3
      switch_interval: 0.001
      startup_limit: 20.0
      tail: 1.0
