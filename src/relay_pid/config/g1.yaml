# relay_pid on G1, the Wood-Berry column (trms_sim plant 'g1', sample time 0.25 s).
#
# From relay_pid.presets.PRESETS['G1'] (paper-method.md, fact 7): P-only loops Kp = (1, -0.1);
# the paper's Kp = 1 on both loops is unstable, since g22 < 0 and loop 2's ultimate gain is
# about 0.42.  Setpoints step from 0 to 1, loop 1 at t = 10 s and loop 2 100 s later: two
# staggered transients pin both static gains into each output (BENCHMARKS.md).
#
# Relay heights (0.3, 0.1), as in the preset: with equal
# heights the two loops lock to one frequency (both periods 12.25 s, measured with
# run_relay_experiment + oscillation_metrics), which limits how well the two paths into one output
# separate (paper-method.md, facts 7 and 11; on this noise-free plant the off-line fit still
# works).  With (0.3, 0.1) loop 1 oscillates with a period of about 4.25 s
# (per-cycle spread 7 %: y1 also carries loop 2's swing through g12) and loop 2 with 12.75 s, a
# 1:3 ratio; corr(u1, u2) = 0.19 over the 128 s window after t0 = 300 s, and an off-line fit of
# that record gives e_f <= 0.05 % on all four elements.
#
# P-only loops keep a steady offset (here e = (0.037, 0.256)), so the settle check uses
# settle.mode 'steady': each error varies by at most 2 x 0.005 (peak to peak) over 20 s (reached
# well before t0 = 300 s; the second step is at 110 s).  Write floats as floats: the parameter types
# are strict.
/**/relay_pid:
  ros__parameters:
    sample_time: 0.25
    pairing: [0, 0, 1, 1]
    anti_windup: back_calculation
    setpoint:
      kind: step
      step_time: 10.0
    loop1:
      kp: 1.0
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
      safe_min: -1.0
      safe_max: 3.0
      max_abs_output: 0.0
    loop2:
      kp: -0.1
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
      step_delay: 100.0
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
        sign: -1
        delay: 0.0
        dead_time: 0.0
      settle_band: 0.005
      safe_min: -2.0
      safe_max: 4.0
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
      safe_command: [0.0, 0.0]
      max_duration: 600.0
    # the plant's output names (y1,y2) read each state by name and drop another plant's;
    # '' reads the positions in order
    state_names: ''
