"""The simulated climbing wall (the embedded default when no camera is attached).

So far: rendering of planar calibration boards into cameras of known truth
(:mod:`vreelab.sim.boards`).
"""
