"""Plant calibration: fit the plant's parameters to a recorded flight (``calibrate --bag``)."""
