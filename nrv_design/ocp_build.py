"""``python -m nrv_design.ocp_build`` (run by ``make``): compile the default mission's OCP NLP.

The library's cache, key and build are :mod:`nrv_design.ocp_library`; the NLP is
:class:`nrv_design.ocp.OcpNlp`. Without a C compiler, or when the build fails, this says so and
exits 0: the optimal-control solves then run on CasADi's virtual machine (the same answers,
3-4x slower).
"""
from __future__ import annotations

import sys
import time

from nrv_sim.config import load_mission

from . import ocp
from .ocp_library import build, library_path, nlp_key


def main(argv=None) -> int:
    """Build the library of the default mission's NLP (the one every command uses)."""
    t0 = time.perf_counter()
    m = load_mission()
    opt = ocp.OcpOptions()
    key = nlp_key(m, opt.key(), "linear")
    lib = library_path(key)
    if lib.is_file():
        print(f"setup: OCP NLP library present ({lib})")
        return 0
    try:
        nl = ocp.OcpNlp(m, opt, "linear", compiled=False)
        lib = build(nl.solver, key)
    except (RuntimeError, OSError) as e:
        # not fatal: the OCP runs on CasADi's virtual machine, 3-4x slower
        print(f"setup: OCP NLP not compiled ({e}); the optimal-control solves use CasADi's virtual machine")
        return 0
    print(f"setup: OCP NLP compiled in {time.perf_counter() - t0:.0f} s ({lib})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
