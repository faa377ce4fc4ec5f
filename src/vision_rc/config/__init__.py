"""What the system believes, read from files: calibration, the cell, the launch file.

- :mod:`~vision_rc.config.calib`: transform, camera and marker files and the cell config
  (``calib/cell.toml``);
- :mod:`~vision_rc.config.launch`: a launch file (``services/*.toml``): the process set,
  the task, the rc's safety and the fault injection;
- :mod:`~vision_rc.config.learned`: learned control points saved at the end of a run;
- :mod:`~vision_rc.config.paths`: where a source checkout keeps these files.
"""
