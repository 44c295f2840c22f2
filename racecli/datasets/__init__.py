"""Dataset adapters: robomimic HDF5 and LeRobot."""
