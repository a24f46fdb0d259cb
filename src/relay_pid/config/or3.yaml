# relay_pid on OR3, the Ogunnaike-Ray column (trms_sim plant 'or3', 3 x 3, sample time 0.25).
#
# From relay_pid.presets.PRESETS['OR3']: three P-only loops at about the BLT gains (Luyben 1986:
# 1.51, -0.295, 2.63), common setpoint steps at 5 (to 1, 0.5, 1), relays of distinct heights
# (0.3, 0.15, 0.2) so that the three loops oscillate at their own periods; the loops settle by
# 150 (every output within 1e-4 over 150-200), the relays go in at t0 = 200.  loops: 3 sets the
# number of loops (read-only; 2 when absent).  y3 passes -14 after the steps and swings by about
# 4.4 under the relays, u3 reaches 39 (g31 and g32 are large, and loop 3's P gain leaves y3 far
# below its setpoint): hence loop 3's wide safe band.
/**/relay_pid:
  ros__parameters:
    loops: 3
    sample_time: 0.25
    pairing: [0, 0, 1, 1, 2, 2]
    anti_windup: back_calculation
    setpoint:
      kind: step
      step_time: 5.0
    loop1:
      kp: 1.5
      ki: 0.0
      kd: 0.0
      b: 1.0
      c: 0.0
      n: 10.0
      u_min: -.inf
      u_max: .inf
      u_bias: 0.0
      setpoint: 1.0
      setpoint_before_step: 0.0
      step_delay: 0.0
      probe_step:
        time: 0.0
        size: 0.0
      experiment_step:
        time: 0.0
        size: 0.0
      relay:
        height: 0.3
        hysteresis: 0.0
        bias: 0.0
        sign: 1
        delay: 0.0
        dead_time: 0.0
      settle_band: 0.005
      safe_min: -2.0
      safe_max: 3.0
      max_abs_output: 0.0
    loop2:
      kp: -0.3
      ki: 0.0
      kd: 0.0
      b: 1.0
      c: 0.0
      n: 10.0
      u_min: -.inf
      u_max: .inf
      u_bias: 0.0
      setpoint: 0.5
      setpoint_before_step: 0.0
      step_delay: 0.0
      probe_step:
        time: 0.0
        size: 0.0
      experiment_step:
        time: 0.0
        size: 0.0
      relay:
        height: 0.15
        hysteresis: 0.0
        bias: 0.0
        sign: -1
        delay: 0.0
        dead_time: 0.0
      settle_band: 0.005
      safe_min: -2.0
      safe_max: 3.0
      max_abs_output: 0.0
    loop3:
      kp: 2.6
      ki: 0.0
      kd: 0.0
      b: 1.0
      c: 0.0
      n: 10.0
      u_min: -.inf
      u_max: .inf
      u_bias: 0.0
      setpoint: 1.0
      setpoint_before_step: 0.0
      step_delay: 0.0
      probe_step:
        time: 0.0
        size: 0.0
      experiment_step:
        time: 0.0
        size: 0.0
      relay:
        height: 0.2
        hysteresis: 0.0
        bias: 0.0
        sign: 1
        delay: 0.0
        dead_time: 0.0
      settle_band: 0.005
      safe_min: -30.0
      safe_max: 30.0
      max_abs_output: 0.0
    settle:
      check: true
      mode: steady
      time: 20.0
    # a tuner's trial opens with a lease > 0 (wall s) and closes with 0; not set by hand
    trial:
      lease: 0.0
    safety:
      watchdog_timeout: 2.0
      safe_command: [0.0, 0.0, 0.0]
      max_duration: 600.0
    # the plant's output names (y1,y2,y3) read each state by name and drop another plant's;
    # '' reads the positions in order
    state_names: ''
