"""Presentation: everything that draws or exports, kept out of the core layers.

- :mod:`.graph` draws a compiled Graph of Constraints (Graphviz DOT, Mermaid, SVG/PNG);
- :mod:`.report` plots a run from its log (paths, timeline, cycle times) and saves frames;
- :mod:`.rerun_log` records a run for the rerun viewer, :mod:`.mcap_export` writes MCAP
  files, and :mod:`.rundir` reads the run directory both use.

rerun-sdk and the mcap packages are optional extras (``gocmpc[viz]``, ``gocmpc[mcap]``);
importing this package needs neither, and each module says which extra it needs when used.
"""
