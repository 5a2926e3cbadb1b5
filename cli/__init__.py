"""The gocmpc command line (installed as package ``gocmpc_cli``; entry point ``gocmpc``).

BLAS runs single-threaded unless the user says otherwise: the controller's matrices are small
(threads only add overhead on them), and multi-threaded reductions sum in a varying order,
which made two runs of the same seed differ by 1e-11 and then, through the closed loop, in
outcome. This must happen before NumPy is first imported.
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
