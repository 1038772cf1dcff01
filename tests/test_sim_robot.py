"""The simulated robot speaks the frames of docs/can_bus.md at their rates and maps wheels to ESC ids 1..4."""

from __future__ import annotations

import can
import numpy as np
import pytest

from deploy import protocol as P
from simrobot import SimRobot, constant_command

pytest.importorskip("mujoco")


def _collect(robot, bus, until):
    got = []
    robot.advance_to(until)
    while (m := bus.recv(0)) is not None:
        got.append(m)
    return got


def test_frame_rates_and_slots():
    a = can.Bus(interface="virtual", channel="simrobot-rates", receive_own_messages=False)
    b = can.Bus(interface="virtual", channel="simrobot-rates", receive_own_messages=False)
    try:
        robot = SimRobot(a)
        msgs = _collect(robot, b, 0.1 + 1e-3)
        ids = [m.arbitration_id for m in msgs]
        counts = {fid: ids.count(fid) for fid in set(ids)}
        for fid in (0x201, 0x202, 0x203, 0x204):
            assert counts[fid] == 100  # 1 kHz
        for fid, n in [(P.IMU_RATES_ID, 20), (P.IMU_ATTITUDE_ID, 20), (P.IMU_ACCEL_ID, 20), (P.DRAW_WIRE_ID, 10),
                       (P.COMMAND_INPUT_ID, 5), (P.HEARTBEAT_ID, 2)]:  # 200, 100, 50, 20 Hz (slot phase: +-1)
            assert abs(counts[fid] - n) <= 1, (hex(fid), counts[fid])
        for m in msgs:  # every frame decodes with the codec, with the DBC's length
            assert len(m.data) == P.FRAMES[m.arbitration_id].dlc
            P.decode_message(m)
    finally:
        a.shutdown()
        b.shutdown()


def test_positive_current_rolls_each_wheel_forward_on_its_esc():
    a = can.Bus(interface="virtual", channel="simrobot-sign", receive_own_messages=False)
    b = can.Bus(interface="virtual", channel="simrobot-sign", receive_own_messages=False)
    try:
        for i in range(4):
            robot = SimRobot(a, script=constant_command())
            robot.held = True
            robot.release_t = 0.0
            cur = [0.0] * 4
            cur[i] = 2.0
            b.send(can.Message(arbitration_id=P.C620_COMMAND_ID, data=P.encode_currents(cur), is_extended_id=False))
            robot.advance_to(0.02)
            robot.held = True
            msgs = _collect(robot, b, 0.04)
            rpm = {m.arbitration_id: P.decode_feedback(bytes(m.data)).speed_rpm for m in msgs
                   if 0x201 <= m.arbitration_id <= 0x204}
            assert rpm[0x201 + i] > 0, (i, rpm)
            assert np.asarray(robot.data.qvel[robot.index.wheel_qvel])[i] > 0
    finally:
        a.shutdown()
        b.shutdown()
