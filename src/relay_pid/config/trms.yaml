# relay_pid on the nonlinear TRMS (trms_sim plant 'trms', sample time 0.01 s), as
# relay_pid.presets.PRESETS['TRMS'].  Loop 1: pitch (y1, rad) <- main motor u1 (V); loop 2: yaw
# (y2, rad) <- tail motor u2 (V); both inputs limited to +-2.5 V as on the rig.
#
# Started from the paper: PID1 Kp 3, Ki 8, Kd 10; PID2 Kp 2, Ki 0.5, Kd 5; setpoints pitch 0.4,
# yaw 0.5 rad.  Changed, and why (numbers measured on trms_sim with
# relay_pid.experiment.run_relay_experiment; periods and amplitudes with
# relay_pid.tuning.oscillation_metrics of e = r - y from t0 + 8 s to the end of the window):
#
# 1. Derivative filter N = 100 on both loops (the node's default is 10).  With N = 10 the paper's
#    PIDs are unstable on this model: the loop linearised at pitch 0.4 / yaw 0.5 rad has poles
#    at +0.93 +- 4.2j 1/s (+0.73 +- 3.9j at the setpoints below); simulated, the pitch swings
#    2.7 rad peak to peak before t0, u1 at a limit in 92 % and u2 in 64 % of the samples from
#    30 to 45 s.  The reduced PID1 of item 3 is unstable with N = 10 too (+0.22 +- 2.9j).  With
#    N = 10 on the yaw loop alone the loops are stable, but the yaw relay swing triples
#    (amplitude 0.12 rad) and its period (3.2 s) comes close to the pitch loop's (3.0 s).
# 2. Pitch setpoint -0.137 rad, i.e. 0.4 rad above the rest (-0.537 rad), instead of 0.4 rad.
#    Holding pitch 0.4 rad at yaw 0.5 rad takes u1 = 2.495 V of the 2.5 V, so a relay cannot
#    swing u1 around it: with the relays in, u1 sits at +2.5 V in 54 % (these gains) to 71 %
#    (the paper's, N = 100) of the window and the pitch stays below its setpoint (the highest
#    pitch 2.5 V holds is 0.43 rad, tail motor off).  At -0.137 rad the loop holds u1 = 1.362 V
#    (u2 = 0.720 V at yaw 0.5 rad).  Pitch 0.0 rad works too (u1 = 1.70 V, relay swing of u1
#    1.12..2.32 V, periods 1.85 s and 2.32 s) but leaves only 0.18 V to the limit.
# 3. PID1 Kp 1, Ki 1, Kd 3 (PID2 keeps the paper's gains).  With the paper's PID1 (and N = 100)
#    a 0.1 V relay saturates u1 (588 of 5000 window samples at 2.5 V: with Kd = 10 the pitch
#    swing drives u1 from -0.28 V up to the limit); a relay small enough not to (0.03 V) swings
#    the pitch by only 0.011 rad, and the identifier then finds the two paths into each output
#    nearly collinear (corr 0.977 on y1, 0.983 on y2).
# 4. Setpoints step from the rest (pitch -0.536907 rad = atan(Gy/Gz) of the model, yaw 0) to the
#    operating point, staggered: pitch at 5 s, yaw 10 s later (15 s); on a rig, set
#    loop1.setpoint_before_step to its measured rest pitch.  Both outputs are within 1e-5 rad of
#    their setpoints from 60 s on (u1 = 1.362 V, u2 = 0.720 V); no input reaches a limit.  Then
#    small probe steps, +0.05 rad pitch at the start of the experiment and +0.1 rad yaw 35 s
#    later, excite the static gains at the operating point; 35 s after each the lightly damped
#    yaw has settled again, so the record holds two steady levels that pin the four static gains.
#    They are the experiment's own (experiment_step): each start_experiment takes them, and they
#    end with the experiment, so a second experiment (a second autotune) has them too.  The
#    relays join 70 s after the start (relay.delay).  Started at 60 s, the experiment has its
#    steps at 60 s and 95 s and t0 = 130 s.  The identified record starts just before the steps
#    (the recorder's pre_window is 73 s): the swing from the rest is far from linear (the exact
#    linearisation at the operating point, driven by the measured inputs, misses the yaw of the
#    record by 160 % when the record includes it).
# 5. Relays 0.02 V on u1 and 0.04 V on u2, in at t0 = start + 70 s (the paper gives none for the TRMS).
#    The TRMS is lightly damped at the operating point (linearised: pitch mode zeta = 0.03 at
#    2.07 rad/s, yaw mode zeta = 0.005 at 0.31 rad/s) and has Coulomb friction, so it responds
#    close to linearly only to small swings: the linearisation misses the yaw of the record by
#    42 % with 0.1/0.2 V relays and by 10 % with 0.02/0.04 V (pitch 2.8 % and 1.9 %).  With
#    0.02/0.04 V loop 1 oscillates with a period of 2.0 s (beating: amplitudes 0.001 to 0.009 rad),
#    loop 2 with 2.34 s and 0.007 rad; corr(u1, u2) = 0.09 over the 50 s window; u1 swings 0.22 V
#    and u2 0.34 V peak to peak, no sample at a limit.  Equal heights lock both loops to one
#    period.
#
# Safety (a real rig can be damaged; these bands are chosen, not datasheet values): pitch
# [-0.7, 0.25] rad holds the rest and the swing with margin and stays below the pitch where u1
# nears its limit; yaw [-1.0, 1.2] rad limits the cable wind-up.  Both lie inside the ranges used
# as constraints with this rig in the literature (pitch -0.5..+1.0 rad about its rest, yaw
# [-1.7, 1.2] rad: shared/reference/trms-model.md, Model B).  No state for 1 s (100 samples)
# aborts and switches both motors off (safe_command [0, 0]: the beam swings back to its rest);
# holding any command of the relay window for that 1 s keeps the beam in the bands (simulated:
# pitch <= 0.17 rad, yaw >= 0.25 rad).  An experiment ends after 60 s at the latest.  A state
# beyond max_abs_output (0: ten times the farther end of the band, 7 rad pitch and 12 rad yaw) is
# no reading of the rig but a corrupted sample: it is dropped before it reaches the PIDs, and it
# aborts an experiment.
#
# Settle check 'error': |e| <= 0.01 rad on both loops for 5 s (met from 34.6 s on).  Write floats
# as floats: the parameter types are strict.
/**/relay_pid:
  ros__parameters:
    sample_time: 0.01
    pairing: [0, 0, 1, 1]
    anti_windup: back_calculation
    setpoint:
      kind: step
      step_time: 5.0
    loop1:
      kp: 1.0
      ki: 1.0
      kd: 3.0
      b: 1.0
      c: 0.0
      n: 100.0
      u_min: -2.5
      u_max: 2.5
      u_bias: 0.0
      setpoint: -0.137
      setpoint_before_step: -0.536907
      step_delay: 0.0
      probe_step:
        time: 0.0
        size: 0.0
      experiment_step:
        time: 0.0
        size: 0.05
      relay:
        height: 0.02
        hysteresis: 0.0
        bias: 0.0
        sign: 1
        delay: 70.0
        dead_time: 0.0
      settle_band: 0.01
      safe_min: -0.7
      safe_max: 0.25
      max_abs_output: 0.0
    loop2:
      kp: 2.0
      ki: 0.5
      kd: 5.0
      b: 1.0
      c: 0.0
      n: 100.0
      u_min: -2.5
      u_max: 2.5
      u_bias: 0.0
      setpoint: 0.5
      setpoint_before_step: 0.0
      step_delay: 10.0
      probe_step:
        time: 0.0
        size: 0.0
      experiment_step:
        time: 35.0
        size: 0.1
      relay:
        height: 0.04
        hysteresis: 0.0
        bias: 0.0
        sign: 1
        delay: 70.0
        dead_time: 0.0
      settle_band: 0.01
      safe_min: -1.0
      safe_max: 1.2
      max_abs_output: 0.0
    settle:
      check: true
      mode: error
      time: 5.0
    # a tuner's trial opens with a lease > 0 (wall s) and closes with 0; not set by hand
    trial:
      lease: 0.0
    safety:
      watchdog_timeout: 1.0
      safe_command: [0.0, 0.0]
      max_duration: 60.0
    # the plant's output names (pitch,yaw) read each state by name and drop another plant's;
    # '' reads the positions in order
    state_names: ''
