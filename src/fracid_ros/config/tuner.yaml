# tuner (fracid_ros.tuner_node): the PID design on each identified model, and the autotune.
#
# The values are the node's defaults; write floats as floats (the parameter types are strict).
# A design on an arriving model is applied only with apply: true; the autotune measures the old
# and the new gains on the plant and keeps the better either way.  The same file serves n loops:
# a model of g11 .. gnn is designed on relay_pid's loop1 .. loopN (its loops must be n; e.g. the
# column of relay_pid's or3.yaml, loops: 3), steps then holds n values when given.
/**/tuner:
  ros__parameters:
    relay_pid: relay_pid        # the node whose loops are read and set
    model_source: identifier    # models are taken while only this node publishes `model`
    auto: true                  # design on each new model
    apply: false                # apply such a design when it meets every constraint
    ms_max: 1.6                 # maximum sensitivity of each loop, the others closed
    overshoot_max: 20.0         # % on each loop's own setpoint step
    saturation_max: 0.0         # s an input may sit at a limit; 0.0 = 5 % of a step segment
    structure: pid              # pid | pi
    setpoint_weights: false     # design b and c too
    robust: false               # hold the worst-case Ms over the model's 95 % bands under ms_max
    # steps: [1.0, 0.5]         # step size per loop in the criterion (n values); unset = relay_pid's setpoint steps
    segment: 0.0                # s per step of the criterion; 0.0 = from the model
    maxiter: 60                 # generations of the search
    seed: 0
    design_process: true        # each design in a child process
    service_timeout: 10.0       # s for relay_pid's services
    autotune:
      settle_time: 0.0          # sim s after the experiment and after new gains; 0.0 = one segment
      lead: 10.0                # sim s from a setpoint change to the first verification step
      improvement_min: 0.0      # relative IAE drop the new gains must show
      start_timeout: 600.0      # wall s of start_experiment retries
      retry_period: 1.0         # wall s between two of them
      model_timeout: 600.0      # wall s from the start to the model
      stall_timeout: 10.0       # wall s without a state
      rest_time: 0.0            # sim s since the last change of gains before an experiment
      prediction_tolerance: 0.5 # the model must predict the old gains' IAE within this
      abort_deviation: 1.0      # abort a verification this many loop steps off the prediction
      trial_lease: 10.0         # wall s: the autotune's changes go back when the tuner stops renewing
