"""What a member process of this package loads: the Python plant of
``--python-plant FILE[:FUNCTION]`` (the native module splits the spec as the
CLI does and calls :func:`load_plant`)."""

import os
import runpy


def load_plant(file: str, function: str = "plant"):
    """The function ``function`` of the Python file ``file``, checked to be
    callable; it is called as ``f(y, u, k)`` and returns y(k+1)."""
    if not os.path.isfile(file):
        raise FileNotFoundError(f"{file}: no such file (a Python plant is FILE[:FUNCTION])")
    namespace = runpy.run_path(file, run_name="twinlayer_plant")
    f = namespace.get(function)
    if not callable(f):
        found = sorted(n for n, v in namespace.items() if callable(v) and not n.startswith("_"))
        raise LookupError(f"{file} has no function `{function}` (its functions: {', '.join(found) or 'none'})")
    return f
