"""What the system believes, read from files: calibration, the cell, the launch file.

- :mod:`~vision_rc.config.calib`: one rigid transform per YAML file, URDF paths;
- :mod:`~vision_rc.config.cell`: the cell configuration (``calib/cell.toml``);
- :mod:`~vision_rc.config.launch`: a launch file (``services/*.toml``): the process set,
  the task, the rc's safety and the fault injection;
- :mod:`~vision_rc.config.stability`: a robot's recorded stability report and the gain check;
- :mod:`~vision_rc.config.learned`: learned control points saved at the end of a run;
- :mod:`~vision_rc.config.validate`: the one validation kit these loaders share;
- :mod:`~vision_rc.config.paths`: where a source checkout keeps these files.

The simulator's truth is not here: it is the sim's alone (:mod:`vision_rc.sim.truth`).
"""
