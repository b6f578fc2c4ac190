"""Loading the evaluation scripts (they are files, not a package) for the tests that run them."""

import importlib.util
from pathlib import Path

EVALUATION = Path(__file__).resolve().parent.parent / "evaluation"


def load_script(name):
    spec = importlib.util.spec_from_file_location(name, EVALUATION / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
