"""Test configuration shared by the unit tests and the notebooks (nbmake)."""

import os

import matplotlib

# Notebooks and evaluation scripts run their short versions under test (design: "Quick mode").
os.environ.setdefault("VREELAB_QUICK", "1")
os.environ.setdefault("MPLBACKEND", "Agg")
matplotlib.use("Agg")
