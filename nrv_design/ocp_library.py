"""The compiled library of the optimal-control NLP: its cache (key, path), the C compiler, the build.

IPOPT spends most of an OCP solve (:mod:`nrv_design.ocp`) in CasADi's virtual machine evaluating
the Hessian of the Lagrangian and the constraint Jacobian of the MX graph (measured: 65 and 32 ms
per call, ~45 calls a solve). CasADi generates C for exactly these functions
(``nlpsol.generate_dependencies``); compiled once with the system C compiler into a shared
library and loaded with ``nlpsol(name, "ipopt", library)``, the same NLP is evaluated 3-4x faster
and gives the same iterates (the code is the same expression graph).

One library per NLP: the cache key hashes the mission data (the tables are constants of the
graph), the entry state, the grid options, the interpolation, the model source files and the
CasADi version, so a changed table or model can never load a stale library. Cache directory:
``$NRV_OCP_CACHE`` or ``nrv_design/__pycache__/ocp`` beside this file. Written atomically
(``nrv_sim.outputs``: a temporary file committed by rename), so a killed build leaves nothing a
solver would load.

Without a compiler, or when the build fails, the solver stays on CasADi's virtual machine (the
same answers, slower) and this says so once. ``NRV_OCP_COMPILED=0`` disables loading.

This module knows the library, not the NLP: :class:`nrv_design.ocp.OcpNlp` looks its library
up here, and ``python -m nrv_design.ocp_build`` (:mod:`nrv_design.ocp_build`) builds the default
mission's.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import casadi as ca

from nrv_sim.errors import InputError
from nrv_sim.outputs import write_with

HERE = Path(__file__).resolve().parent
#: compiler flags: -O1 (-O0 compiles in ~45 s but evaluates 2x slower; -O2 compiles much longer)
CFLAGS = ("-fPIC", "-shared", "-O1")


def cache_dir() -> Path:
    return Path(os.environ.get("NRV_OCP_CACHE") or HERE / "__pycache__" / "ocp")


def nlp_key(mission, opt_key, interp: str) -> str:
    """Hash of everything the generated code depends on."""
    h = hashlib.sha256()
    for part in (mission.data_hash(), repr(mission.initial), repr(opt_key), interp, ca.__version__, " ".join(CFLAGS)):
        h.update(str(part).encode())
        h.update(b"\0")
    for f in ("ocp.py", "ocp_model.py"):      # the graph's sources (CFLAGS above: the build's)
        h.update((HERE / f).read_bytes())
    return h.hexdigest()[:20]


def library_path(key: str) -> Path:
    return cache_dir() / f"ocp_nlp_{key}.so"


def enabled() -> bool:
    return os.environ.get("NRV_OCP_COMPILED", "1") != "0"


_SAID = set()


def note_once(what: str) -> None:
    if what not in _SAID:
        _SAID.add(what)
        print(f"nrv_design: {what}", file=sys.stderr, flush=True)


def compiler() -> str | None:
    return os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc")


def build(solver, key: str) -> Path:
    """Generate the C of ``solver``'s NLP functions and compile it into the cache (atomically).
    Returns the library path; raises RuntimeError with one line when it cannot."""
    cc = compiler()
    if cc is None:
        raise RuntimeError("no C compiler (gcc/cc) on PATH")
    out = library_path(key)
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="nrv_ocp_") as tmp:
        old = os.getcwd()
        try:
            os.chdir(tmp)                       # generate_dependencies writes into the cwd
            solver.generate_dependencies("ocp_nlp.c")
        finally:
            os.chdir(old)
        def compile_to(part):
            r = subprocess.run([cc, *CFLAGS, str(Path(tmp) / "ocp_nlp.c"), "-o", str(part), "-lm"],
                               capture_output=True, text=True)
            if r.returncode != 0:
                raise RuntimeError(f"{cc} failed: {(r.stderr or r.stdout).strip().splitlines()[-1:]}")
        try:
            write_with(out, compile_to, "OCP NLP library")     # nrv_sim.outputs: atomically
        except InputError as e:
            raise RuntimeError(str(e)) from None
    return out
