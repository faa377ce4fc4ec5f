"""The run's task: the path through the via-points and the clock that times it.

Shared by the in-process runner, the lag demo, the services and the report, so that every
part computes a via-point's place and its instant the same way.
"""
