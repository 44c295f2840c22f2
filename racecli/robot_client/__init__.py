"""`race robot-client`: race's executors driving a lerobot ``Robot`` against lerobot's unchanged
``PolicyServer`` (``lerobot.async_inference``), every chunk certified against the profile before
it runs, the run logged to race's MCAP format (docs/lerobot.md).

- ``server``: the gRPC side (the protocol of lerobot's own ``RobotClient``);
- ``loop``: the control loop (executors, calibration, hold on stop or loss, the log);
- ``config``: ``RobotClientConfig``, the command's options.
"""
