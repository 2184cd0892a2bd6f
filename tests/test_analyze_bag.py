"""analyze_bag.py on small synthetic bags of both controllers, and the loader's decode paths."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from helpers import ROOT
from numpy.testing import assert_allclose

from quad_ftc_experiment import analysis, bag_io, metrics

pytestmark = pytest.mark.unit

FAULTS = [{'rotor': 3, 'pattern': 'loe', 'start': 5.0, 'lambda': 0.9},
          {'rotor': 2, 'pattern': 'loe', 'start': 12.0, 'lambda': 0.8}]


def _stamp(t):
    from builtin_interfaces.msg import Time
    sec = int(math.floor(t))
    return Time(sec=sec, nanosec=int(round((t - sec) * 1e9)) % 1_000_000_000)


def synthetic_flight(controller, duration=20.0, rate=50.0, truth=True):
    """Error pitch = a exp(-k (t - tf)) after each fault, with controller-dependent a, k, in what the
    controller measured (control/attitude_error, and the IMU); the ground truth (q_d = identity) has
    half of it, as if the sensor doubled the error (``truth``: record it)."""
    from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu, JointState
    from std_msgs.msg import String
    a, k = (2.0, 1.5) if controller == 'iifc' else (6.0, 0.3)
    t = np.arange(0.0, duration + 1e-9, 1.0 / rate)
    pitch = np.zeros_like(t)
    for f in FAULTS:
        m = t >= f['start']
        pitch[m] = a * np.exp(-k * (t[m] - f['start']))
    q = metrics.quat_from_euler_zyx_deg(0.5 * pitch, pitch, np.zeros_like(t))
    q_true = metrics.quat_from_euler_zyx_deg(0.25 * pitch, 0.5 * pitch, np.zeros_like(t))
    msgs = [('fault/schedule', 0, String(data=json.dumps({'faults': FAULTS})))]
    names = [f'rotor_{i}' for i in range(1, 5)]
    for i, ti in enumerate(t):
        ns, st = round(ti * 1e9), _stamp(ti)
        lam = [1.0, 0.8 if ti >= 12 else 1.0, 0.9 if ti >= 5 else 1.0, 1.0]
        msgs.append(('/clock', ns, Clock(clock=st)))
        imu = Imu()
        imu.header.stamp = st
        w, x, y, z = q[i]
        imu.orientation.x, imu.orientation.y, imu.orientation.z, imu.orientation.w = x, y, z, w
        msgs.append(('imu', ns, imu))
        if truth:
            from nav_msgs.msg import Odometry
            odo = Odometry()
            odo.header.stamp = st
            o = odo.pose.pose.orientation
            o.w, o.x, o.y, o.z = q_true[i]
            msgs.append(('ground_truth/odometry', ns, odo))
        e = QuaternionStamped()
        e.header.stamp = st
        e.quaternion.x, e.quaternion.y, e.quaternion.z, e.quaternion.w = x, y, z, w
        msgs.append(('control/attitude_error', ns, e))

        def js(**kw):
            j = JointState()
            j.header.stamp, j.name = st, list(names)
            for key, val in kw.items():
                setattr(j, key, [float(v) for v in val])
            return j
        msgs.append(('rotors/thrust_cmd', ns, js(effort=[3.7 / l for l in lam])))
        msgs.append(('rotors/state', ns, js(effort=[3.7] * 4, velocity=[550.0 / l for l in lam])))
        msgs.append(('fault/lambda', ns, js(position=lam)))
        v = Vector3Stamped()
        v.header.stamp = st
        v.vector.y = float(pitch[i]) * 0.01
        msgs.append(('control/omega_error', ns, v))
        if controller == 'iifc':
            lh = [l + 0.01 * math.exp(-ti) for l in lam]
            msgs.append(('observer/lambda_hat', ns, js(position=lh)))
            sc = JointState()
            sc.header.stamp, sc.name, sc.position = st, ['r'], [2.0]
            msgs.append(('observer/scaling', ns, sc))
            msgs.append(('observer/omega_error', ns, v))
    return t, pitch, msgs


def test_analyze_two_controllers_report_metrics_and_figures(tmp_path):
    run_dir = tmp_path / 'paperlike_run'
    truth = {}
    for c in ('iifc', 'smc'):
        t, pitch, msgs = synthetic_flight(c)
        bag_io.write_bag(run_dir / c / 'bag', msgs, custom_data={'quad_ftc.controller': c})
        truth[c] = (t, pitch)
    proc = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'analyze_bag.py'), str(run_dir)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    report = (run_dir / 'report.md').read_text()
    doc = json.loads((run_dir / 'metrics.json').read_text())
    assert set(doc['runs']) == {'iifc', 'smc'}
    for c, (t, pitch) in truth.items():
        r = doc['runs'][c]
        assert r['fault_times'] == [5.0, 12.0]  # read from fault/schedule
        assert r['attitude_error_source'].startswith('ground truth')
        true_rows = {row['name']: row for row in r['table1']}
        a, k = (2.0, 1.5) if c == 'iifc' else (6.0, 0.3)
        assert_allclose(true_rows['1st MAX offset']['value'], a / 2, rtol=1e-6)     # from the truth
        rows = {row['name']: row for row in r['table1_measured']}                  # from the measurement
        assert list(rows) == list(metrics.ROW_NAMES)
        # pitch is the largest axis (roll is half of it): MAX = a (the onset sample)
        assert_allclose(rows['1st MAX offset']['value'], a, rtol=1e-6)
        # error angle ~ sqrt(1.25) * pitch (roll = pitch / 2): enters the 1 deg band at
        # ln(sqrt(1.25) a) / k after the fault (small-angle closed form)
        rt = rows['1st Regulating time']['value']
        assert abs(rt - math.log(a * math.sqrt(1.25)) / k) < 0.05, (c, rt)
        assert rows['1st RMS errors']['window'] == [10.0, 12.0]
        assert rows['2nd RMS errors']['window'] == [17.0, 20.0]
        m = (t >= 10.0) & (t <= 12.0)
        assert_allclose(rows['1st RMS errors']['value'], np.sqrt(np.mean(pitch[m] ** 2)), rtol=1e-6)
    for c in ('iifc', 'smc'):
        assert f"{metrics.PAPER_TABLE1[c]['1st RMS errors'][2]}" in report
    assert report.index('## Table 1, from the ground truth') < report.index('## Table 1, from the measured attitude')
    truth_part, measured_part = report.split('## Table 1, from the measured attitude')
    assert '| 1st MAX offset | 1.00° | 7° | 3.00° | 15° |' in truth_part
    assert '| 1st MAX offset | 2.00° | 7° | 6.00° | 15° |' in measured_part
    for d in metrics.definitions():
        assert d in report
    assert 'faults at 5 s, 12 s (from `fault/schedule`)' in report
    pngs = sorted(p.name for p in run_dir.glob('*.png'))
    for name in ('fig_iifc_attitude_euler.png', 'fig_iifc_attitude_quaternion.png',
                 'fig_iifc_omega_tilde.png', 'fig_iifc_rotor_thrusts.png',
                 'fig_iifc_rotor_speeds.png', 'fig_iifc_e_omega.png', 'fig_iifc_lambda_hat.png',
                 'fig_iifc_z.png', 'fig_smc_attitude_euler.png', 'fig_smc_rotor_speeds.png',
                 'fig_overlay_attitude_euler.png', 'fig_overlay_error_angle.png'):
        assert name in pngs, pngs
        data = (run_dir / name).read_bytes()
        assert data[:8] == b'\x89PNG\r\n\x1a\n' and len(data) > 10_000
        assert f']({name})' in report
    assert 'fig_smc_lambda_hat.png' not in pngs  # no observer in SMC runs


def test_a_bag_without_ground_truth_gets_the_measured_table_and_says_so(tmp_path):
    _, _, msgs = synthetic_flight('smc', truth=False)
    bag_io.write_bag(tmp_path / 'smc' / 'bag', msgs, custom_data={'quad_ftc.controller': 'smc'})
    res = analysis.analyze([tmp_path / 'smc' / 'bag'], tmp_path / 'out', figures=False)
    r = res['runs']['smc']
    assert r['attitude_error_source'].startswith('measured') and r['table1_measured'] == []
    assert_allclose(r['table1'][0]['value'], 6.0, rtol=1e-6)
    assert any('no ground_truth/odometry' in w for w in r['warnings'])


def test_z_and_lambda_lookup_helpers():
    ab = analysis
    t_src = np.array([0.0, 1.0, 2.0])
    v = np.array([[1.0], [0.9], [0.8]])
    got = ab.previous_value(t_src, v, np.array([-0.5, 0.0, 0.5, 1.0, 2.5]))
    assert np.isnan(got[0, 0])
    assert_allclose(got[1:, 0], [1.0, 1.0, 0.9, 0.8])


def test_loader_fast_path_falls_back_for_varying_layouts(tmp_path):
    from geometry_msgs.msg import Vector3Stamped
    from sensor_msgs.msg import JointState
    msgs = []
    for i in range(6):
        v = Vector3Stamped()
        v.header.stamp = _stamp(0.1 * i)
        v.header.frame_id = 'base_link' if i % 2 else 'b'  # varying frame_id: other layout
        v.vector.x = float(i)
        j = JointState()
        j.header.stamp = _stamp(0.1 * i)
        j.name = ['rotor_1', 'rotor_2', 'rotor_3', 'rotor_4'][: 4 - (i == 3)]
        j.effort = [float(i)] * len(j.name)  # one message with 3 rotors
        msgs += [('control/omega_error', round(0.1 * i * 1e9), v),
                 ('rotors/thrust_cmd', round(0.1 * i * 1e9), j)]
    bag = tmp_path / 'bag'
    bag_io.write_bag(bag, msgs)
    fast, slow = bag_io.load_run(bag), bag_io.load_run(bag, fast=False)
    assert_allclose(fast.omega_tilde.omega_tilde[:, 0], np.arange(6))
    assert_allclose(fast.thrust_cmd.t, 0.1 * np.arange(6), atol=1e-12)
    th = fast.thrust_cmd.thrust
    assert th.shape == (6, 4) and np.isnan(th[3, 3]) and th[3, 0] == 3.0 and th[4, 3] == 4.0
    for name in fast.series:
        for key, val in fast.series[name].fields.items():
            assert np.array_equal(val, slow.series[name].fields[key], equal_nan=True)
    # the layout reader on one message
    from rclpy.serialization import serialize_message
    raw = bytes(bag_io._canonical_cdr(serialize_message(msgs[1][2]), 'sensor_msgs/msg/JointState',
                                      bag_io._typestore()))
    fields, structure = bag_io.cdr_layout('sensor_msgs/msg/JointState', raw)
    off, n = fields['effort']
    assert n == 4 and np.frombuffer(raw[off:off + 32], '<f8').tolist() == [0.0] * 4
    assert fields['position'][1] == 0 and fields['velocity'][1] == 0
