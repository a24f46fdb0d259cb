# identifier (fracid_ros.identifier_node): settings of the single-step TITO identification.
#
# Each dataset is fitted with these settings; they can be changed at run time (standard
# parameter services) and apply to the next fit (e.g. change structure, then call `identify`).
# 0 for samples, window and candidates, and an empty list for a bound, mean the core's default.
# Write floats as floats: the parameter types are strict.
/**/identifier:
  ros__parameters:
    structure: auto        # fo1 | fo2 | auto (the better of fo1/fo2 by BIC) | foptd
    samples: 0             # blocks M of the criterion (a power of two); 0 = one per sample
    window: 0.0            # s after t0; 0.0 = to the end of the dataset
    criterion: ise         # ise | iste (eq. 34) | itse
    transient: auto        # also fit the setpoint transient: auto | on | off
    bounds:
      order: []            # [low, high] of the fractional orders; [] = [0.3, 1.6]
      delay: []            # [low, high] s; [] = [0, window / 4]
      tau: []              # [low, high] s; [] = block width .. 5 windows
    candidates: 0          # Sobol candidates per path (a power of two); 0 = 512
    local_starts: 8        # candidate pairs refined by local least squares
    seed: 0                # seed of the global search
    restarts: 0            # independent searches again for an output left unexplained (each about one search)
    lag_pairs: []          # elements fitted as two fractional lags in parallel (a zero), e.g. [g33]
    mode_pairs: []         # elements fitted as two poles in parallel (under fo2: two modes), e.g. [g11]
    noise_model: auto      # auto: refit through an AR model of coloured residuals where that explains as well; off
    fit_process: true      # each fit in a child process (its own interpreter and core); false: in the worker thread
