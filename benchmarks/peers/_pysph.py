"""What the PySPH runners share (imported by them, inside PySPH's environment):
initialise MPI before PySPH is imported (its serial runs need it), then run one of its
examples with its CLI and return the output folder's log and timings."""
import os
import re
import sys

import mpi4py

mpi4py.rc.initialize = True
from mpi4py import MPI  # noqa: E402,F401


def run_example(name: str, args: list, out: str) -> dict:
    """``pysph run NAME ARGS -d OUT``; returns ``{"log", "run_s", "setup_s", "dt"}`` (the
    printed "Run took" / "Setup took" and the example's own dt)."""
    from pysph.tools.cli import main as pysph_main

    sys.argv = ["pysph", "run", name, *args, "-d", out]
    stdout = sys.stdout
    with open(os.path.join(out, "stdout.txt"), "w") as f:
        sys.stdout = f
        try:
            pysph_main()
        finally:
            sys.stdout = stdout
    log = open(os.path.join(out, "stdout.txt")).read()
    logfile = os.path.join(out, f"{name}.log")
    if os.path.exists(logfile):
        log += open(logfile).read()
    return {"log": log,
            "run_s": float(re.findall(r"Run took: ([0-9.]+) secs", log)[-1]),
            "setup_s": float(re.findall(r"Setup took: ([0-9.]+) secs", log)[-1]),
            "dt": float(re.findall(r"dt = ([0-9.eE+-]+)", log)[0])}
