"""A short identification flight of a plant with known non-default parameters, flown headless
(the nodes' lockstep flight, tests/test_equivalence.py) and written as the recorder writes a bag:
the topics the calibration reads and the run configuration (run_info) in the metadata.

The excitation: scenarios/sysid.yaml's doublets, 5 deg on each axis one after the other, shortened
to fit a few seconds."""

from __future__ import annotations

import copy
import math

from quad_ftc_experiment.config import paths
from quad_ftc_experiment.config import scenario as sc

# the plant to recover: the rig profile's kind of non-ideality, at values of its own
TRUE_PLANT = {
    'motor_time_constant': 0.015,  # [s]
    'motor_time_constant_down': 0.03,  # [s]
    'command_delay_steps': 2,
    'thrust_scale': [1.03, 0.96, 1.0, 1.02],
    'gyro_noise_density': 2.0e-4,  # [rad/s/sqrt(Hz)]
    'gyro_bias': [0.002, -0.001, 0.0005],  # [rad/s]
    'attitude_noise_std': 8.7e-4,  # [rad]
    'seed': 3,
}
DOUBLETS = {
    'reference_kind': 'doublet',
    'reference_amplitude': [0.0873, 0.0873, 0.0873],  # 5 deg [rad]
    'reference_start': [0.2, 1.6, 3.0],  # [s]
    'reference_duration': [1.2, 1.2, 1.2],  # [s]
    'reference_transition': 0.2,  # [s]
}


def flight_parameters(duration: float, plant: dict | None = None) -> tuple[dict, dict]:
    """(scenario, effective parameters) of the flight: sysid's doublets variant, no fault."""
    variant = copy.deepcopy(dict(sc.scenario_variants(sc.load_scenario('sysid')))['doublets'])
    variant['duration'] = duration
    variant['seed'] = int((plant or TRUE_PLANT).get('seed', 0))
    variant['fault_schedule'] = {'faults': []}
    # the rig profile's controller (its actuator model: the paper's gains limit-cycle on a plant
    # with a lag and a delay)
    variant['params_files'] = {
        'controller': [str(paths.share('quad_ftc_control') / 'config' / 'controller_rig.yaml')]
    }
    plant_values = plant or TRUE_PLANT
    variant['nodes']['plant'] = {**variant['nodes']['plant'], **plant_values}
    actuator = {  # the observer's actuator model: the plant's lag and delay, as a tuned rig has
        'actuator_time_constant': plant_values['motor_time_constant'],
        'actuator_time_constant_down': plant_values['motor_time_constant_down'],
        'actuator_delay_steps': plant_values['command_delay_steps'],
    }
    variant['nodes']['controller'] = {**variant['nodes']['controller'], **DOUBLETS, **actuator}
    return variant, sc.effective_parameters(variant, 'iifc')


def write_flight_bag(path, duration: float = 4.5, plant: dict | None = None) -> dict:
    """Fly and write the bag at ``path``; returns the effective parameters."""
    from quad_ftc_common import conversions as conv
    from quad_ftc_common.topics import TOPIC_TYPES
    from quad_ftc_experiment.bags.run_info import (
        NAMESPACE_KEY,
        encode_namespace,
        run_info_entries,
    )
    from quad_ftc_experiment.bags.writer import BagWriter
    from quad_ftc_sim.closed_loop import run_closed_loop
    from quad_ftc_sim.plant import Plant

    scenario, params = flight_parameters(duration, plant)
    plant_params, _, schedule = sc.core_parameters(params)
    rate = float(params['plant']['control_rate'])
    out = run_closed_loop(
        Plant(plant_params, schedule), sc.controller_core(params), duration, rate
    )
    writer = BagWriter(path)
    writer.set_custom_data(NAMESPACE_KEY, encode_namespace(''))
    info = {
        'scenario': 'sysid', 'variant': 'doublets', 'controller': 'iifc', 'control_law': 'iifc',
        'mode': 'lockstep', 'seed': scenario['seed'], 'duration_s': duration,
        'parameters': params, 'code_version': 'test',
    }  # fmt: skip
    for key, value in run_info_entries(info).items():
        writer.set_custom_data(key, value)
    names = ('fault/schedule', 'imu', 'rotors/thrust_cmd', 'rotors/state', 'ground_truth/odometry')
    channels = {n: writer.add_connection('/' + n, TOPIC_TYPES[n]) for n in names}
    imu = conv.imu_cdr(conv.make_imu('base_link', [0.0] * 3, [0.0] * 3))
    cmd = conv.effort_cdr(conv.make_joint_state())
    state = conv.joint_state_cdr(conv.make_joint_state())
    truth = conv.odometry_cdr(conv.make_odometry('world', 'base_link'))
    _write_schedule(writer, channels, schedule)
    for k, t in enumerate(out['t']):
        ns = round(t * 1e9)
        q, w = out['imu_q_wxyz'][k].tolist(), out['imu_omega'][k].tolist()
        writer.write(channels['imu'], ns, imu.pack(ns, q, w))
        writer.write(
            channels['rotors/thrust_cmd'], ns, cmd.pack(ns, out['thrust_cmd'][k].tolist())
        )
        thrust = out['rotor_thrust'][k].tolist()
        # (this speed is from the actual thrust, not the plant's motor state: the fit reads none)
        speed = [math.sqrt(max(f, 0.0) / plant_params.thrust_coefficient) for f in thrust]
        writer.write(channels['rotors/state'], ns, state.pack(ns, speed, thrust))
        q, w = out['q_wxyz'][k].tolist(), out['omega'][k].tolist()
        writer.write(channels['ground_truth/odometry'], ns, truth.pack(ns, q, w))
    writer.close()
    return params


def _write_schedule(writer, channels, schedule) -> None:
    from std_msgs.msg import String

    from quad_ftc_common import conversions as conv

    writer.write(channels['fault/schedule'], 0, conv.cdr_bytes(String(data=schedule.to_json())))
