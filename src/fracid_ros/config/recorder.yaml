# recorder node parameters (fracid_ros recorder_node.py).  Write floats as floats: the parameter
# types are strict.
/**/recorder:
  ros__parameters:
    samples: 256            # M samples from t0 on: a power of two
    window: 0.0             # > 0: record this many seconds from t0 on instead of M samples
    pre_window: 300.0       # s of samples before t0 kept (the record starts at rest before the setpoint steps)
    bag_directory: bags     # bags go to <bag_directory>/<bag_prefix>_<YYYYmmdd_HHMMSS>[_n]
    bag_prefix: relay
    stop_when_done: true    # call relay_pid's stop_experiment once the dataset is out
    flush_period: 1.0       # wall s between pushes of the bag's open chunk to the file
    reorder_delay: 0.1      # wall s a message waits after it was taken, so that the three topics are handled in pairing order
    queue_depth: 5000       # depth of the state and command subscriptions (read-only): what may wait while the node is busy
    # output_units: [rad, rad]  # the units of [y1, y2] and [u1, u2], written into the bag for the
    # input_units: [V, V]       # reports' axes (the TRMS's; not stated by default)
    pairing_clock: publish  # pair commands with states by publish time (receive: by receive time; read-only)
