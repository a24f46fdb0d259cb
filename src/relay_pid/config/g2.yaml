# relay_pid on G2 (trms_sim plant 'g2', sample time 1/32 s), as relay_pid.presets.PRESETS['G2'].
#
# PI loops Kp = (1, 0.5), Ki = (0.5, 0.5).  The reference's P-only loops (Kp = 1, 1) leave an
# offset that a 0.1 relay cannot cross at setpoint 1 (paper-method.md, fact 7), and Kp = 1 puts
# loop 2 close to its ultimate gain (about 1.07): it rings and its relay oscillation grows.  With
# integral action the offset is gone, so the setpoint steps can be 1 (0 -> 1 at t = 5 s for loop 1,
# 55 s later for loop 2); the two staggered transients carry both static gains into each output,
# which the relay oscillation lacks (20 dB SNR: median e_f <= 2.1 %
# on all four elements, BENCHMARKS.md).  Unequal relay heights (0.1, 0.05) keep the loops off one
# frequency: periods about 5.1 s and 2.5 s, corr(u1, u2) = 0.16 over the 32 s window after
# t0 = 96 s (36 s after loop 2's step).
#
# Settle check 'steady': each error varies by at most 2 x 0.005 (peak to peak) over 5 s.
/**/relay_pid:
  ros__parameters:
    sample_time: 0.03125
    pairing: [0, 0, 1, 1]
    anti_windup: back_calculation
    setpoint:
      kind: step
      step_time: 5.0
    loop1:
      kp: 1.0
      ki: 0.5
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
        height: 0.1
        hysteresis: 0.0
        bias: 0.0
        sign: 1
        delay: 0.0
        dead_time: 0.0
      settle_band: 0.005
      safe_min: -1.0
      safe_max: 3.0
      max_abs_output: 0.0
    loop2:
      kp: 0.5
      ki: 0.5
      kd: 0.0
      b: 1.0
      c: 0.0
      n: 10.0
      u_min: -.inf
      u_max: .inf
      u_bias: 0.0
      setpoint: 1.0
      setpoint_before_step: 0.0
      step_delay: 55.0
      probe_step:
        time: 0.0
        size: 0.0
      experiment_step:
        time: 0.0
        size: 0.0
      relay:
        height: 0.05
        hysteresis: 0.0
        bias: 0.0
        sign: 1
        delay: 0.0
        dead_time: 0.0
      settle_band: 0.005
      safe_min: -1.0
      safe_max: 3.0
      max_abs_output: 0.0
    settle:
      check: true
      mode: steady
      time: 5.0
    # a tuner's trial opens with a lease > 0 (wall s) and closes with 0; not set by hand
    trial:
      lease: 0.0
    safety:
      watchdog_timeout: 1.0
      safe_command: [0.0, 0.0]
      max_duration: 120.0
    # the plant's output names (y1,y2) read each state by name and drop another plant's;
    # '' reads the positions in order
    state_names: ''
