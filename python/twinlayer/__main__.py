"""``python -m twinlayer`` (and the ``twinlayer`` script this package installs):
the command line, with the engine of this package — and the members a run
starts are processes of this package too (``python -m twinlayer ROLE …``),
so that agents with Python plants (``run --python-plant``) run beside them."""

import os
import sys


def main() -> int:
    from . import _native

    # Members are started as this interpreter running this package, unless
    # the caller chose the executable (tests, or a `twinlayer` binary).
    if "TWINLAYER_ROLE_EXE" not in os.environ:
        os.environ["TWINLAYER_ROLE_EXE"] = sys.executable
        os.environ["TWINLAYER_ROLE_ARGS"] = "-m twinlayer"
    os.environ.setdefault("TWINLAYER_PYTHON", sys.executable)
    return _native.main(["twinlayer", *sys.argv[1:]])


if __name__ == "__main__":
    sys.exit(main())
