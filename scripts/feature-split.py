#!/usr/bin/env python3
"""Which crates the test build compiles with other features than the release
build of the program: each such crate, and everything above it, is built
twice. Needs a nightly toolchain for --unit-graph (it only plans, it builds
nothing). Prints one line per crate whose features differ, and exits 1 if
any does; hack/Cargo.toml is where the missing features go.

    python3 scripts/feature-split.py
"""
import json
import subprocess
import sys

NIGHTLY = ["cargo", "+nightly"]
RUN = ["build", "--release", "-p", "twinlayer"]
TEST = ["test", "--workspace", "--release", "--no-run"]


def units(args):
    out = subprocess.run(
        NIGHTLY + args + ["--unit-graph", "-Z", "unstable-options"], check=True, capture_output=True, text=True
    ).stdout
    found = {}
    for u in json.loads(out)["units"]:
        if u["mode"] != "build" or u["target"]["kind"] == ["custom-build"]:
            continue
        key = (u["pkg_id"].split("#")[-1], u["target"]["name"], u["profile"]["opt_level"])
        found.setdefault(key, set()).add(tuple(sorted(u["features"])))
    return found


def main():
    run, test = units(RUN), units(TEST)
    split = 0
    for key, features in sorted(run.items()):
        other = test.get(key)
        if other is not None and other != features:
            split += 1
            extra = sorted(set().union(*other) - set().union(*features))
            print(f"{key[0]} (opt-level {key[2]}): the tests add {', '.join(extra) or '(other sets)'}")
    print(f"{split} of {len(run)} units of the release build are built again for the tests")
    return 1 if split else 0


if __name__ == "__main__":
    sys.exit(main())
