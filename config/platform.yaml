# spheroplat_ros: everything about this platform, one ROS 2 parameters file.
# Every node loads it with --ros-args --params-file config/platform.yaml; the core and
# the CLI read it through spheroplat_ros.core.config.load_parameters().
# Units: metres, radians, seconds unless a name says otherwise.
/**:
  ros__parameters:
    # --- four-bar geometry (issue 2; `spheroplat synth` writes this block) ---------
    # From `spheroplat synth` (defaults: r = 10 mm, α = 20°, h = 1.22 m, links >= 0.10 m,
    # lengths rounded to 1 mm): head deviation 9.996 mm over ±20°, envelope
    # 1.697 m x 1.167 m, holding torque 320 N·m for 120 kg at 0.5 m above the rod centre.
    geometry:
      ground_link: 0.1        # l0, m: ground pivots A-D
      input_crank: 1.167      # l1, m: input crank A-B (crank motor)
      coupler: 0.922          # l2, m: connecting rod B-C, carries the chair
      output_crank: 1.167     # l3, m: output crank D-C (= l1, equal cranks)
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
    # --- CAN bus and the two CiA 402 drives (issue 4) ---------------------------------
    can:
      interface: socketcan          # python-can interface: socketcan, or virtual (one process)
      channel: vcan0                # vcan0 so that nothing reaches a real platform; real: can0
      cycle_period: 0.004           # s, SYNC/RPDO cycle (4 ms = 250 Hz; 0.001 must work)
      master_node_id: 127           # the driver's node id (its heartbeat is 0x700 + 127)
      master_heartbeat_period: 0.1  # s, the driver's heartbeat; drives consume it (0x1016)
      drive_heartbeat_period: 0.1   # s, each drive's 0x1017; the driver times out at 3x
      tpdo_missing_cycles: 3        # cycles without a TPDO1 before the driver quick-stops
    drives:
      # counts: the motor encoder's, as in 0x607A/0x6064; rad, rad/s at the joint.
      # max_velocity / max_acceleration: what the drive itself can do (motor speed and
      # torque limit, seen at the joint); the limits: block above must stay below them.
      yaw:
        node_id: 1
        counts_per_rev: 131072      # counts per motor revolution (17-bit encoder)
        gear_ratio: 50.0            # motor revolutions per joint revolution
        direction: 1                # +1/-1: sign of the motor count for a positive angle
        zero_offset: 0              # counts at joint angle 0
        following_error_window: 20000  # counts (0x6065), ~0.019 rad at the joint
        max_velocity: 2.0           # rad/s
        max_acceleration: 6.0       # rad/s²
        # The device (docs/driver.md, "A new drive from its EDS"): the driver checks,
        # maps and configures it from these; sim_drive boots a simulated one from them.
        eds: ''                     # EDS/DCF path (relative: to this directory); '': built-in
        identity:                   # 0x1018 the drive must report; 0: not checked
          vendor_id: 0
          product_code: 1397769265  # 0x53504431 'SPD1', the built-in dictionary's
        sdo: ''                     # extra SDO writes: '0x6085:0=2000000; ...' ('': none)
      crank:
        node_id: 2
        counts_per_rev: 131072
        gear_ratio: 100.0
        direction: -1
        zero_offset: 0
        following_error_window: 40000  # counts, ~0.019 rad at the joint
        max_velocity: 1.5           # rad/s
        max_acceleration: 8.0       # rad/s²
        eds: ''
        identity:
          vendor_id: 0
          product_code: 1397769265
        sdo: ''
    # --- real-time scheduling (docs/realtime.md) ---------------------------------------
    rt:
      # SCHED_FIFO priority of the threads on the cycle path: the driver's cycle and
      # receive threads, the simulated drives' loop; one level below it, the state
      # node's receive thread and the cueing's setpoint output.
      # 0: normal scheduling. Refused by the OS (no rtprio), they run normally with a
      # warning. With it granted, the process's memory is locked too (mlockall).
      priority: 50
      # CPU the driver and the simulated drives share once real-time: a CPU number (one
      # you isolated, docs/realtime.md), -1 the highest-numbered one, -2 none.
      cpu: -1
    # --- CAN driver (issue 4): the CANopen master's own parameters -----------------------
    driver:
      setpoint_timeout: 0.1     # s without a platform/setpoint -> ramp to neutral, then hold
      use_bcm_sync: true        # SYNC from the kernel's broadcast manager (socketcan only)
      startup_timeout: 5.0      # s for boot-up, SDO configuration and enabling, each
      sdo_timeout: 0.3          # s per SDO response (start-up only; SDO never in the cycle)
      quick_stop_option: 6      # 0x605A: 6 = quick-stop ramp, then stay in quick stop active
      autostart: false          # true: configure + activate at start (no lifecycle manager)
      diagnostics_period: 0.5   # s between /diagnostics messages
    # --- state node (issue 5): what the platform really does, from the CAN bus ----------
    state:
      marker_rate: 30.0         # Hz: platform/markers (joint_states, head pose: every cycle)
      cycle_backlog: 1000       # drive cycles queued for publishing at most (4 s at 4 ms)
      cycles_per_publish: 1     # publish every Nth drive cycle (1: every cycle)
      diagnostic_period: 1.0    # s: /diagnostics (drive states, refused frames, head sphere)
      trail_length: 200         # points of the head trail marker (6.7 s at 30 Hz; 0: none)
      velocity_samples: 4       # TPDO1 samples in the least-squares velocity (2: difference)
      max_sample_gap: 0.5       # s: a longer gap between TPDO1s restarts the velocity window
      frame_id: base_link       # frame of platform/head_pose and platform/markers
    # --- simulated drives (issue 4; read by the sim_drive node only) ------------------
    sim:
      joints: [yaw, crank]          # one simulated drive per joint (node ids: drives.*)
      boot_delay: 0.05              # s, power-on / NMT reset to the boot-up message
      position_gain: 100.0          # 1/s, the drive's position loop
      velocity_time_constant: 0.005 # s, lag of the velocity loop
      velocity_feedforward: 0.9     # 0..1; steady following error (1 - ff)·v / position_gain
      integration_step: 0.0005      # s, motor model time step
      diagnostic_period: 1.0        # s, the sim_drive node's /diagnostics
      yaw:
        initial_position: 0.0       # rad at the joint: where the simulated encoder starts
        inject_fault: ''            # set at run time to inject a fault (see sim_drive_node)
      crank:
        initial_position: 0.0       # rad
        inject_fault: ''
    # --- motion cueing (issue 3): vehicle motion -> yaw and crank setpoints --------------
    # Classical washout (Reid & Nahon); docs/cueing.md has the diagram and the scores.
    cueing:
      mode: heading                 # heading | spherical (telexistence, HMD compensates yaw)
      input_convention: rep103      # rep103 gazebo carla airsim telexistence comma2k19 balzer82
      accel_includes_gravity: false # vehicle/accel: kinematic acceleration (false) or with g
      output_rate: 250.0            # Hz, platform/setpoint (1000 works)
      interpolation: linear         # hold | linear (ramp to each sample over one interval)
      discretisation: zoh           # zoh | tustin (prewarped)
      stale_timeout: 0.2            # s without input -> return to neutral
      stale_return_time: 2.0        # s, shortest fade of the rotational channels
      stale_yaw_rate: 0.1           # rad/s, turntable speed of the return to neutral
      max_specific_force: 50.0      # m/s², larger is refused as absurd
      max_angular_velocity: 20.0    # rad/s, larger is refused as absurd
      tilt_rate_limit: 0.05235987755982989      # rad/s (3°/s), tilt coordination
      tilt_acceleration_limit: 0.3490658503988659   # rad/s² (20°/s²)
      saturation_knee: 0.8          # soft saturation from 80 % of a limit
      tilt:                         # tilt coordination: low-pass of f_x
        order: 2
        frequency: 2.0              # rad/s
        damping: 1.0
        gain: 0.6
      onset:                        # onset: high-pass of f_x, rendered through the tilt
        order: 1                    # first order at the low-pass's ω: never above the
        frequency: 2.0              # rad/s   sustained tilt (LP + HP = 1 - 2ωt·e^-ωt)
        damping: 1.0
        gain: 0.6
      pitch:                        # rotational channel: high-pass of ω_y -> tilt angle
        order: 2
        frequency: 1.0              # rad/s
        damping: 1.0
        gain: 0.6
      pitch_input:                  # low-pass of ω_y before the pitch channel: a 2nd-order
        order: 2                    # Butterworth that keeps road pitch (> 1 Hz) out of the
        frequency: 2.0              # rad/s   tilt (docs/cueing.md, "Road vibration")
        damping: 0.7071067811865476
        gain: 1.0
      vibration:                    # the band above pitch_input as its own, bounded tilt
        enabled: false
        gain: 0.6                   # rad of tilt per rad of vehicle pitch
        amplitude: 0.0087           # rad (0.5°)
      yaw:                          # yaw washout: high-pass of ω_z -> turntable angle
        order: 2
        frequency: 0.05             # rad/s (a 20 s washout: the turntable has ±π)
        damping: 0.7
        gain: 0.8
      spherical:
        yaw_rate_limit: 0.020943951023931952      # rad/s (1.2°/s), below the yaw threshold
        yaw_acceleration_limit: 0.03490658503988659  # rad/s² (2°/s²)
        deadband: 0.1               # m/s², below it the linkage plane holds its heading
      # --- model-predictive cueing (issue 12; docs/cueing.md, "Model-predictive cueing") ---
      algorithm: washout            # washout | mpc (OSQP; falls back to the washout per step)
      preview: false                # mpc: the known future input enters the horizon (replays)
      mpc:
        horizon: 3.0                # s
        prediction_step: 0.1        # s, input held over each step (30 steps)
        solve_period: 0.008         # s, 125 Hz; the plan is interpolated to the output rate
        force_gain: 0.6             # tracked f_x / vehicle f_x (the washout's tilt gain)
        weight_specific_force: 1.0  # perceived f_x error (otoliths), 1/(m/s²)²
        weight_pitch_rate: 1.0      # perceived pitch-rate error (canals), 1/(rad/s)²
        weight_yaw_rate: 100.0      # perceived yaw-rate error (canals), 1/(rad/s)²
        weight_tilt: 0.001          # tilt toward neutral, 1/(m/s²)²
        weight_yaw: 0.05            # turntable toward neutral (washout), 1/rad²
        weight_effort: 0.001        # accelerations, 1/(rad/s²)²
        time_limit: 0.005           # s, a slower solve falls back to the washout
        max_iterations: 400         # OSQP iterations, then the washout for that step
    # --- telemetry_bridge (issue 11): a game's UDP telemetry -> vehicle/imu ---------
    telemetry:
      format: f1_22                 # f1_22 (F1 22 motion packets) | forza_sled (Data Out, Sled)
      address: 127.0.0.1            # bind address; 0.0.0.0 for a game on another machine
      port: 20777                   # F1 22's default; Forza: the Data Out IP Port you set
      frame_id: vehicle             # header.frame_id of vehicle/imu
    # --- spheroplat demo (issue 5): the whole chain, its nodes as processes -------------
    # The chain runs with the platform's own cycle and supervision above (docs/realtime.md).
    demo:
      max_recoveries: 3             # driver/recover calls after a fault, then it stays stopped
      startup_limit: 20.0           # s for the platform to come up before the drive starts
      tail: 1.0                     # s recorded after the drive's last sample
