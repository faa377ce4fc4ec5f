"""Plant models for exercising the learning law without the robot cell.

- :mod:`~vision_rc.plants.lagged`: a second-order position-controlled axis (the core demo);
- :mod:`~vision_rc.plants.servo`: the paper's section III-C DC servo drive.
"""
