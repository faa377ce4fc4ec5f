# The simulated cell's truth. Read by vision_rc.sim (and by scoring code) only: the
# tracker and the rc never read this file.
# base_T_camera: the true camera pose (the robot base is the PyBullet world origin).
# flange_T_marker: the true marker mounting (nominal in calib/flange_T_marker.yaml).
# joint_placement: every revolute joint origin of the true URDF moves by position_m in a
#   random direction and turns by rotation_rad about a random axis (drawn from seed).
# payload: a rigid body on the flange of the true robot only (a 3 kg hand), flange frame.
# drive: the robot's own controller and drive train (vision_rc.sim.truth.DriveConfig):
#   PID on the motor-side position, bandwidth_hz closed-loop bandwidth, no gravity
#   compensation, integral_time_s 0 = PD; reflected motor inertia; elastic transmission
#   at transmission_hz that the motor-side encoders do not see; URDF torque limits.
# repeatability: what makes the robot not perfectly repeatable (ISO 9283 pose
#   repeatability; vision_rc.sim.truth.RepeatabilityConfig), drawn from the run's seed:
#   motor-side Coulomb friction of level Kp x friction_rad (the position error it leaves
#   the drive's position loop of gain Kp), its level
#   random-walking by friction_variation (relative std, correlation time friction_time_s);
#   a backlash dead band of backlash_rad (total, rad) in each transmission, the gear
#   backlash_stiffness_ratio as stiff inside it; the longest link growing by
#   thermal_drift_m (m) with a first-order warm-up of time constant thermal_time_s.
#   These sizes give a measured RP of about 0.03 mm (benchmarks/bench_repeatability.py),
#   the ISO 9283 pose repeatability a 6 kg payload industrial arm's data sheet gives
#   (KUKA KR 6 R900 sixx, KR AGILUS: +-0.03 mm; the paper's Comau Smart5 Six: 0.05 mm).
#   repeatability: null turns it off (the robot repeats each cycle exactly).
base_T_camera:
  parent: base
  child: camera
  translation_m:
  - 2.2
  - 0.0
  - 1.0
  quaternion_xyzw:
  - -0.5
  - -0.5
  - 0.5
  - 0.5
flange_T_marker:
  parent: flange
  child: marker
  translation_m:
  - 0.030596410161513776
  - 0.0006
  - -0.00023301270189221937
  quaternion_xyzw:
  - 0.35525456990324356
  - 0.3537736106155812
  - 0.6130975257619535
  - 0.6105324290317814
joint_placement:
  position_m: 0.001
  rotation_rad: 0.0017453292519943296
  seed: 7
payload:
  mass_kg: 3.0
  com_m:
  - 0.08
  - 0.0
  - 0.0
  inertia_kg_m2:
  - 0.006
  - 0.01
  - 0.01
drive:
  bandwidth_hz: 8.0
  damping_ratio: 0.9
  integral_time_s: 0.0
  motor_inertia_ratio: 1.0
  motor_inertia_min_kg_m2: 0.05
  transmission_hz: 25.0
  transmission_damping_ratio: 0.05
  torque_limit_scale: 1.0
gravity: 9.81
repeatability:
  friction_rad: 7.0e-05
  friction_variation: 0.15
  friction_time_s: 2.0
  backlash_rad: 2.0e-05
  backlash_stiffness_ratio: 0.3
  thermal_drift_m: 5.0e-05
  thermal_time_s: 600.0
