"""Plain-Python helpers for the user entry points in ``scripts/`` (bootstrap, launcher, ...).

Nothing here imports rclpy at module level: the scripts start under the system ``python3`` and
only re-exec into the project's ``.venv`` after :func:`hils.env.bootstrap`.
"""
