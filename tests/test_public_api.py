"""Every public name of every stage has a numpydoc docstring; importing gaitopt runs nothing heavy."""

import importlib
import inspect
import subprocess
import sys

import pytest

MODULES = ["gaitopt.io", "gaitopt.model", "gaitopt.kinematics", "gaitopt.grf", "gaitopt.dynamics", "gaitopt.baseline",
           "gaitopt.baseline.thesis", "gaitopt.signal", "gaitopt.frames", "gaitopt.pipeline", "gaitopt.synthetic", "gaitopt.plots",
           "gaitopt.report", "gaitopt.replay", "gaitopt.datasets", "gaitopt.errors", "gaitopt.reconstruct", "gaitopt.gait",
           "gaitopt.batch", "gaitopt.numfmt"]


@pytest.mark.parametrize("name", MODULES)
def test_public_names_have_numpydoc(name):
    mod = importlib.import_module(name)
    assert hasattr(mod, "__all__"), f"{name} has no explicit __all__"
    missing = []
    for n in mod.__all__:
        obj = getattr(mod, n)
        if inspect.isfunction(obj):
            doc = inspect.getdoc(obj) or ""
            params = [p for p in inspect.signature(obj).parameters if p not in ("self", "cls")]
            if not doc or (params and "Parameters" not in doc):
                missing.append(n)
        elif inspect.isclass(obj) and not inspect.getdoc(obj):
            missing.append(n)
    assert not missing, f"{name}: public names without a numpydoc docstring: {missing}"


def test_import_gaitopt_is_light():
    code = "import sys, gaitopt; print(int('pydrake' in sys.modules), int('matplotlib' in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["0", "0"]
