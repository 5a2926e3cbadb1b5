"""Trials, sweep files and the executors that run them (serial in-process, or Ray tasks).

A :class:`~gocmpc.sweep.trial.Trial` is one closed-loop episode described by plain data (the
spec's text or a family and its parameters, planner, world, seed, settings overrides), so it
can be shipped to another process or machine. :func:`~gocmpc.sweep.executor.run_trials` runs
a list of them and returns one record per trial in the list's order, whichever executor ran
them and in whatever order they finished; a trial that raises or whose worker dies is a
failed record with its reason. :mod:`gocmpc.sweep.grid` expands a sweep file into trials.
"""
