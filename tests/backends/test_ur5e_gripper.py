"""Gripper drivers: the Robotiq socket client against a loopback stand-in, digital outputs."""

from __future__ import annotations

import socket
import threading

import pytest

from gocmpc.backends.ur5e.fake import FakeLab, FakeRTDEFactory
from gocmpc.backends.ur5e.gripper import DigitalOutputDriver, RobotiqClient, RobotiqDriver
from gocmpc.backends.ur5e.robots import DigitalOutputGripper, RobotiqGripper
from gocmpc.errors import BackendError


class StandIn:
    """Answers the Robotiq URCap text protocol on 127.0.0.1: SET -> ack, GET VAR -> VAR n."""

    def __init__(self, refuse: str | None = None):
        self.values = {"STA": 0, "POS": 0}
        self.lines: list[str] = []
        self.refuse = refuse
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self):
        conn, _ = self.server.accept()
        buf = b""
        with conn:
            while True:
                data = conn.recv(1024)
                if not data:
                    return
                buf += data
                while b"\n" in buf:
                    line, buf = buf.split(b"\n", 1)
                    conn.sendall(self._answer(line.decode()).encode() + b"\n")

    def _answer(self, line: str) -> str:
        self.lines.append(line)
        verb, var, *value = line.split()
        if verb == "GET":
            return f"{var} {self.values.get(var, 0)}"
        if var == self.refuse:
            return "?"
        self.values[var] = int(value[0])
        if var == "ACT":
            self.values["STA"] = 3
        return "ack"

    def close(self):
        self.server.close()


def test_robotiq_client_activates_and_moves():
    s = StandIn()
    client = RobotiqClient("127.0.0.1", s.port)
    client.activate()
    driver = RobotiqDriver("right", client, RobotiqGripper(kind="robotiq", speed=100, force=50))
    driver.set_closed(True)
    assert s.values["POS"] == 255 and s.values["GTO"] == 1 and s.values["SPE"] == 100
    driver.set_closed(False)
    assert s.values["POS"] == 0
    assert s.lines[:2] == ["GET STA", "SET ACT 1"]
    driver.close()
    s.close()


def test_robotiq_holding_reads_the_object_status_of_the_close_it_took_up():
    s = StandIn()
    client = RobotiqClient("127.0.0.1", s.port)
    driver = RobotiqDriver("right", client, RobotiqGripper(kind="robotiq"))
    assert driver.holding() is False and driver.status == "not told to close"
    s.values.update(PRE=0, OBJ=3)  # the previous (open) move's status
    driver.set_closed(True)
    assert driver.holding() is False and driver.status == "close request not taken up yet"
    s.values.update(PRE=255, OBJ=0)
    assert driver.holding() is False and driver.status == "fingers still moving"
    s.values["OBJ"] = 2
    assert driver.holding() is True and driver.status == "fingers stopped on an object"
    s.values["OBJ"] = 3
    assert driver.holding() is False
    assert driver.status == "fingers at the requested position: no object"
    assert s.lines[-2:] == ["GET PRE", "GET OBJ"]
    driver.close()
    s.close()


def test_robotiq_opened_reads_the_object_status_of_the_open_it_took_up():
    s = StandIn()
    client = RobotiqClient("127.0.0.1", s.port)
    driver = RobotiqDriver("right", client, RobotiqGripper(kind="robotiq"))
    assert driver.opened() is False and driver.status == "not told to open"
    driver.set_closed(True)
    s.values.update(PRE=255, OBJ=2)
    assert driver.opened() is False and driver.status == "not told to open"
    driver.set_closed(False)
    assert driver.opened() is False and driver.status == "open request not taken up yet"
    s.values.update(PRE=0, OBJ=0)
    assert driver.opened() is False and driver.status == "fingers still moving"
    s.values["OBJ"] = 1  # stopped on something while opening: it has let go all the same
    assert driver.opened() is True
    s.values["OBJ"] = 3
    assert driver.opened() is True
    assert driver.status == "fingers at the requested position: no object"
    driver.close()
    s.close()


def test_digital_output_gripper_cannot_tell_whether_it_holds():
    lab = FakeLab()
    lab.add("10.0.0.3", [0.4, 0, 0.3, 3.14159, 0, 0])
    io = FakeRTDEFactory(lab).io("10.0.0.3")
    driver = DigitalOutputDriver("left", io, DigitalOutputGripper(kind="digital_output",
                                                                  close_pins=(0,)))
    driver.set_closed(True)
    assert driver.holding() is None
    driver.set_closed(False)
    assert driver.opened() is None
    assert driver.config.close_time == 1.0  # the default the backend then waits (s)


def test_robotiq_refusal_is_a_backend_error_naming_the_arm():
    s = StandIn(refuse="POS")
    client = RobotiqClient("127.0.0.1", s.port)
    driver = RobotiqDriver("right", client, RobotiqGripper(kind="robotiq"))
    with pytest.raises(BackendError, match="arm 'right': robotiq gripper refused SET POS"):
        driver.set_closed(True)
    driver.close()
    s.close()


def test_robotiq_unreachable_raises_runtime_error():
    probe = socket.create_server(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    with pytest.raises(RuntimeError, match="robotiq gripper at 127.0.0.1"):
        RobotiqClient("127.0.0.1", port, timeout=0.5)


def test_digital_output_active_low_on_tool_outputs():
    lab = FakeLab()
    arm = lab.add("10.0.0.3", [0.4, 0, 0.3, 3.14159, 0, 0])
    io = FakeRTDEFactory(lab).io("10.0.0.3")
    cfg = DigitalOutputGripper(kind="digital_output", bank="tool", close_pins=(0,),
                               open_pins=(1,), active="low")
    DigitalOutputDriver("left", io, cfg).set_closed(True)
    assert arm.digital_out == {("tool", 0): False, ("tool", 1): True}
    arm.disconnect()
    with pytest.raises(BackendError, match="arm 'left': gripper output 0"):
        DigitalOutputDriver("left", io, cfg).set_closed(False)
