"""Seeing and exporting runs: rerun recordings (:mod:`.rerun_log`), MCAP files
(:mod:`.mcap_export`) and the run directory both read (:mod:`.rundir`).

rerun-sdk and the mcap packages are optional extras (``gocmpc[viz]``, ``gocmpc[mcap]``);
importing this package needs neither, and each module says which extra it needs when used.
"""
