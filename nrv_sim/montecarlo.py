"""``python -m nrv_sim.montecarlo`` (the user-facing command path): the tool is
:mod:`nrv_sim.tools.montecarlo`. A shim so the folders show the floors; imports nothing else."""
import sys

from nrv_sim.tools.montecarlo import main

if __name__ == "__main__":
    sys.exit(main())
