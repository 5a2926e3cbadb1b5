"""The fake ur_rtde interfaces: same methods and signatures as the real ones; kinematics; faults.

ur_rtde is a pybind11 module: ``inspect.signature`` cannot read its methods and
``create_autospec`` does not check their arguments. So the test uses ``create_autospec`` of
the real class for *which* attributes exist, and reads each real method's signature from
the first line of its pybind11 docstring (``name(self: C, arg0: list[float], ...) -> bool``)
to check that the fake binds exactly the same calls. pybind11 names unnamed arguments
``argN``; those cannot be passed by keyword, so they are positional-only.
"""

from __future__ import annotations

import inspect
import re
import time
from unittest import mock

import numpy as np
import pytest
import rtde_control  # ur_rtde is in the test extra: a missing install must fail, not skip
import rtde_io
import rtde_receive

from gocmpc.backends.ur5e.fake import (
    SAFETY_PROTECTIVE_STOP,
    FakeLab,
    FakeRTDEControlInterface,
    FakeRTDEFactory,
    FakeRTDEIOInterface,
    FakeRTDEReceiveInterface,
)

PAIRS = [
    (FakeRTDEReceiveInterface, rtde_receive.RTDEReceiveInterface),
    (FakeRTDEControlInterface, rtde_control.RTDEControlInterface),
    (FakeRTDEIOInterface, rtde_io.RTDEIOInterface),
]

_MISSING = object()


def _split_params(text: str) -> list[str]:
    """Split a parameter list at top-level commas (defaults may hold brackets or <...>)."""
    out, depth, cur = [], 0, ""
    for ch in text:
        if ch in "([{<":
            depth += 1
        elif ch in ")]}>":
            depth -= 1
        if ch == "," and depth == 0:
            out.append(cur.strip())
            cur = ""
        else:
            cur += ch
    if cur.strip():
        out.append(cur.strip())
    return out


def real_signature(cls: type, name: str) -> inspect.Signature:
    """The signature pybind11 documents for ``cls.name`` (without ``self``)."""
    doc = getattr(cls, name).__doc__ or ""
    first = doc.strip().splitlines()[0]
    m = re.match(rf"{re.escape(name)}\((.*)\)(\s*->.*)?$", first)
    assert m, f"cannot read the signature of {cls.__name__}.{name}: {first!r}"
    params = []
    for p in _split_params(m.group(1))[1:]:  # drop self
        pname, _, rest = p.partition(":")
        pname = pname.strip()
        default = _MISSING
        if "=" in rest:
            default = rest.split("=", 1)[1].strip()
        kind = (inspect.Parameter.POSITIONAL_ONLY if re.fullmatch(r"arg\d+", pname)
                else inspect.Parameter.POSITIONAL_OR_KEYWORD)
        params.append(inspect.Parameter(
            pname, kind, default=inspect.Parameter.empty if default is _MISSING else default))
    return inspect.Signature(params)


def fake_methods(fake: type) -> list[str]:
    return [n for n, v in vars(fake).items()
            if callable(v) and (not n.startswith("_") or n == "__init__")]


def _shape(sig: inspect.Signature) -> list[tuple[str | None, object, bool]]:
    """Names (None for positional-only), kinds and whether a default exists."""
    return [(None if p.kind is p.POSITIONAL_ONLY else p.name, p.kind,
             p.default is not p.empty) for p in sig.parameters.values()]


def _probe_calls(sig: inspect.Signature):
    """Argument patterns to try binding: all positional, required only, all by keyword,
    one too many, none."""
    params = list(sig.parameters.values())
    required = [p for p in params if p.default is p.empty]
    yield tuple(range(len(params))), {}
    yield tuple(range(len(required))), {}
    yield (), {p.name: 0 for p in params}
    yield tuple(range(len(params) + 1)), {}
    yield (), {}


@pytest.mark.parametrize("fake, real", PAIRS, ids=lambda c: getattr(c, "__name__", ""))
def test_fake_methods_exist_on_the_real_class(fake, real):
    spec = mock.create_autospec(real, instance=True)
    for name in fake_methods(fake):
        if name == "__init__":
            continue
        getattr(spec, name)  # create_autospec raises AttributeError for a name the real lacks


@pytest.mark.parametrize("fake, real", PAIRS, ids=lambda c: getattr(c, "__name__", ""))
def test_fake_signatures_bind_like_the_real_ones(fake, real):
    for name in fake_methods(fake):
        want = real_signature(real, name)
        got = inspect.signature(getattr(fake, name))
        got = got.replace(parameters=list(got.parameters.values())[1:])  # drop self
        assert _shape(got) == _shape(want), f"{fake.__name__}.{name}: {got} vs real {want}"
        for args, kwargs in _probe_calls(want):
            try:
                want.bind(*args, **kwargs)
                real_ok = True
            except TypeError:
                real_ok = False
            try:
                got.bind(*args, **kwargs)
                fake_ok = True
            except TypeError:
                fake_ok = False
            assert real_ok == fake_ok, f"{fake.__name__}.{name}{args}{kwargs}"


def test_servo_l_is_positional_only_and_the_docstring_reader_sees_it():
    sig = real_signature(rtde_control.RTDEControlInterface, "servoL")
    assert len(sig.parameters) == 6
    assert all(p.kind is p.POSITIONAL_ONLY for p in sig.parameters.values())
    servo_stop = real_signature(rtde_control.RTDEControlInterface, "servoStop")
    assert list(servo_stop.parameters) == ["a"]


def _lab():
    lab = FakeLab()
    lab.add("10.0.0.9", [0.4, 0.0, 0.3, np.pi, 0.0, 0.0])
    return lab


def test_unknown_address_raises_runtime_error_like_ur_rtde():
    with pytest.raises(RuntimeError):
        FakeRTDEFactory(_lab()).receive("10.0.0.10")


def test_servo_l_moves_kinematically_and_servo_stop_brakes():
    lab = _lab()
    f = FakeRTDEFactory(lab)
    rcv, ctl = f.receive("10.0.0.9"), f.control("10.0.0.9", 500.0)
    with pytest.raises(TypeError):
        ctl.servoL(pose=[0] * 6)  # positional only, like ur_rtde
    target = [0.45, 0.0, 0.3, np.pi, 0.0, 0.0]
    assert ctl.servoL(target, 0.25, 1.0, 0.05, 0.1, 300)
    mid = rcv.getActualTCPPose()
    assert 0.4 <= mid[0] <= 0.45
    time.sleep(0.06)
    np.testing.assert_allclose(rcv.getActualTCPPose(), target, atol=1e-9)
    ctl.servoL([0.55, 0.0, 0.3, np.pi, 0.0, 0.0], 0.25, 1.0, 0.05, 0.1, 300)
    time.sleep(0.01)
    ctl.servoStop(20.0)
    x0 = rcv.getActualTCPPose()[0]
    v0 = np.linalg.norm(rcv.getActualTCPSpeed()[:3])
    assert v0 == pytest.approx(2.0, rel=0.05)  # 0.1 m in 0.05 s
    time.sleep(v0 / 20.0 + 0.01)
    assert np.linalg.norm(rcv.getActualTCPSpeed()[:3]) == 0.0
    # braked at 20 m/s^2: v0^2 / 2a = 0.1 m further, not on to a new target
    assert rcv.getActualTCPPose()[0] == pytest.approx(x0 + v0**2 / 40.0, abs=0.01)


def test_faults_and_watchdog():
    lab = _lab()
    arm = lab.arms["10.0.0.9"]
    f = FakeRTDEFactory(lab)
    rcv, ctl = f.receive("10.0.0.9"), f.control("10.0.0.9", 500.0)
    ctl.setWatchdog(100.0)
    ctl.kickWatchdog()
    assert ctl.isProgramRunning()
    time.sleep(0.03)  # missed the 10 ms watchdog deadline: the script stops, as on the robot
    assert not ctl.isProgramRunning()
    assert ctl.servoL([0.45, 0, 0.3, np.pi, 0, 0], 0.25, 1.0, 0.002, 0.1, 300) is False
    arm.protective_stop()
    assert rcv.isProtectiveStopped() and rcv.getSafetyMode() == SAFETY_PROTECTIVE_STOP
    arm.disconnect()
    assert not rcv.isConnected() and not ctl.isConnected()
    with pytest.raises(RuntimeError, match="lost"):
        ctl.servoStop()
    assert arm.motion_calls().count("servoL") == 1
