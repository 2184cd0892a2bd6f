"""Quaternion attitude controllers (standard SMC, I&I observer based FTC) and the controller node."""
