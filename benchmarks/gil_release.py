"""Do CasADi/IPOPT and proxsuite release the GIL while they solve?

    python benchmarks/gil_release.py

A Python busy loop counts in a thread, first alone (the baseline rate), then while the main
thread runs a CasADi/IPOPT solve of a dense NLP and a proxsuite dense QP in a loop. A solver
that releases the GIL leaves the counter near its baseline rate (on a machine with a free
core); one that holds it stops the counter for the whole solve. Prints counts per second of
wall time; the answer is the ratio, not the absolute numbers (run it under load and the
baseline drops too).
"""

from __future__ import annotations

import threading
import time

import casadi as ca
import numpy as np
import proxsuite


def _counter(stop: threading.Event, out: list[int]) -> None:
    n = 0
    while not stop.is_set():
        n += 1
    out.append(n)


def _rate(work, seconds: float = 1.0) -> tuple[float, int]:
    """Counter increments per second while ``work()`` runs repeatedly for ``seconds``."""
    stop, out = threading.Event(), []
    t = threading.Thread(target=_counter, args=(stop, out))
    t0 = time.perf_counter()
    t.start()
    calls = 0
    while time.perf_counter() - t0 < seconds:
        work()
        calls += 1
    stop.set()
    t.join()
    return out[0] / (time.perf_counter() - t0), calls


def _idle() -> None:
    time.sleep(0.01)


def _ipopt_solver():
    n = 60
    x = ca.SX.sym("x", n)
    f = ca.sumsqr(x - 1) + ca.sum1(ca.sin(x) ** 2 * x ** 4)
    g = ca.vertcat(*[x[i] ** 2 + x[(i + 1) % n] ** 2 for i in range(n)])
    solver = ca.nlpsol("s", "ipopt", {"x": x, "f": f, "g": g},
                       {"ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes"})
    return lambda: solver(x0=np.full(n, 3.0), lbg=0.5, ubg=4.0)


def _qp_solver():
    n, m = 300, 200
    rng = np.random.default_rng(0)
    a = rng.normal(size=(n, n))
    h = a @ a.T + np.eye(n)
    g = rng.normal(size=n)
    c = rng.normal(size=(m, n))

    def solve():
        qp = proxsuite.proxqp.dense.QP(n, 0, m)
        qp.init(h, g, None, None, c, -np.ones(m), np.ones(m))
        qp.solve()
    return solve


def main() -> None:
    base, _ = _rate(_idle)
    print(f"counter alone (main thread sleeping): {base:,.0f} /s")
    for name, work in (("casadi/ipopt", _ipopt_solver()), ("proxsuite dense QP", _qp_solver())):
        rate, calls = _rate(work)
        print(f"counter during {name} solves ({calls} solves): {rate:,.0f} /s "
              f"= {rate / base:.0%} of the baseline")


if __name__ == "__main__":
    main()
