"""The programs a user runs: one module per ``vision-rc`` command, each with ``main(argv)``.

- :mod:`~vision_rc.apps.cli`: the console script's dispatcher;
- :mod:`~vision_rc.apps.demo` (the main job), :mod:`~vision_rc.apps.launch` (a process
  set from a launch file), :mod:`~vision_rc.apps.run` (one in-process run),
  :mod:`~vision_rc.apps.lagdemo` (the core on a lagged plant);
- :mod:`~vision_rc.apps.play`, :mod:`~vision_rc.apps.report`,
  :mod:`~vision_rc.apps.logtools`: MCAP logs replayed, scored, recovered;
- :mod:`~vision_rc.apps.preflight`, :mod:`~vision_rc.apps.detect`,
  :mod:`~vision_rc.apps.bench`, :mod:`~vision_rc.apps.service`: checks, marker
  detection, the servo comparison, one service in this process.

Nothing here is imported by the library; each command imports what it needs when it runs.
"""
