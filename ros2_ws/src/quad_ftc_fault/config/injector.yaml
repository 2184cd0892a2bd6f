# Default parameters of the fault injector node (ros2 run quad_ftc_fault injector_node
#   --ros-args --params-file <this file>).
injector:
  ros__parameters:
    schedule_file: ''     # '' = share/quad_ftc_fault/config/eq63_schedule.yaml (paper eq. 63)
    schedule_yaml: ''     # inline schedule text; wins when non-empty
    publish_rate: 50.0    # fault/lambda, fault/state rate [Hz] (node clock: sim time in lockstep)
