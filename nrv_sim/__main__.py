"""``python -m nrv_sim fly`` (the user-facing command path): the tool is nrv_sim.tools.cli."""
import sys

from nrv_sim.tools.cli import main

sys.exit(main())
