# The ArUco marker on the flange (read by the tracker and by the simulated cell).
# side_m is the black square's side (what the detector's corners bound); the print has a
# white quiet zone of one cell (side_m / 8 = 18.75 mm) around it, so the plate is
# 187.5 mm.
# Why 150 mm: the workspace demo (issue 5) holds the marker facing the camera at about
# 1.26 m, where PnP knows little of the tilt (0.6 deg per axis) and the orientation comes
# from the depth plane, whose tilt noise falls with the plate's area times its extent
# (about side^-2). With 120 mm the tilt noise was 0.07-0.08 deg per axis and the
# orientation error after learning 0.29 deg max over the 60 via-points (asked: 0.2);
# with 150 mm 0.14 deg (benchmarks/RESULTS.md, issue 5). At 1.5 m the square spans 57 px,
# 7.1 px per cell of the 6x6 code. (120 mm met 1 mm / 0.3 deg RMS at 1.0-1.5 m, 100 mm
# did not at 1.5 m: benchmarks/bench_tracker.py --marker-side.)
dictionary: DICT_6X6_250
id: 42
side_m: 0.150
