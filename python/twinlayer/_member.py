"""What a member process of this package loads: the Python plant of
``--python-plant FILE[:FUNCTION]`` (the native module calls :func:`load_plant`)."""

import os
import runpy


def load_plant(spec: str):
    """The function FUNCTION (default ``plant``) of the Python file FILE, checked
    to be callable; it is called as ``f(y, u, k)`` and returns y(k+1)."""
    file, function = spec, "plant"
    head, sep, tail = spec.rpartition(":")
    if sep and tail.isidentifier():
        file, function = head, tail
    if not os.path.isfile(file):
        raise FileNotFoundError(f"{file}: no such file (a Python plant is FILE[:FUNCTION])")
    namespace = runpy.run_path(file, run_name="twinlayer_plant")
    f = namespace.get(function)
    if not callable(f):
        found = sorted(n for n, v in namespace.items() if callable(v) and not n.startswith("_"))
        raise LookupError(f"{file} has no function `{function}` (its functions: {', '.join(found) or 'none'})")
    return f
