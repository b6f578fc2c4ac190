"""Loading the evaluation scripts (they are files, not a package) for the tests that run them."""

import importlib.util
import sys
from pathlib import Path

EVALUATION = Path(__file__).resolve().parent.parent / "evaluation"


def load_script(name):
    # As when run as a script: the scripts' folder on the path (they share helpers, e.g. best_time).
    if str(EVALUATION) not in sys.path:
        sys.path.insert(0, str(EVALUATION))
    spec = importlib.util.spec_from_file_location(name, EVALUATION / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
