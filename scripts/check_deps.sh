#!/usr/bin/env bash
# Check the system tools the project needs before it can create its venv and build ros2_ws:
#   CPython 3.11 with venv/ensurepip and its C headers, cmake >= 3.8, a C and a C++ compiler, make.
# When something is missing and we run as root on Debian/Ubuntu (apt-get), the missing Debian
# packages are installed (apt-get update first); otherwise a clear message says what to do.
# Usage: scripts/check_deps.sh [python-executable]      (default: python3.11)
set -euo pipefail

PY="${1:-python3.11}"
missing_pkgs=()   # Debian packages that would provide what is missing
problems=()       # human-readable problems

have() { command -v "$1" >/dev/null 2>&1; }

check() {
  missing_pkgs=(); problems=()
  local py_ok=1 py_system=0
  if ! "$PY" -c 'pass' >/dev/null 2>&1; then
    problems+=("$PY not found or not runnable (the ROS 2 Jazzy wheels need CPython 3.11)")
    py_ok=0
    [ "$PY" = python3.11 ] && missing_pkgs+=(python3.11 python3.11-venv python3.11-dev)
  elif ! "$PY" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' >/dev/null 2>&1; then
    problems+=("$PY is $("$PY" -V 2>&1 || true), CPython 3.11 is needed")
    py_ok=0
  fi
  if [ $py_ok = 1 ]; then
    # Debian's own python3.11 splits venv and headers into packages; others (pyenv) have both.
    case "$("$PY" -c 'import sys; print(sys.base_prefix)' 2>/dev/null || true)" in
      /usr) py_system=1 ;;
    esac
    if ! "$PY" -c 'import venv, ensurepip' >/dev/null 2>&1; then
      problems+=("$PY cannot create venvs (module venv/ensurepip missing)")
      [ $py_system = 1 ] && missing_pkgs+=(python3.11-venv)
    fi
    if ! "$PY" -c 'import os, sys, sysconfig; sys.exit(not os.path.exists(os.path.join(sysconfig.get_paths()["include"], "Python.h")))' >/dev/null 2>&1; then
      problems+=("Python.h for $PY not found (needed to build the nrv_msgs Python bindings)")
      [ $py_system = 1 ] && missing_pkgs+=(python3.11-dev)
    fi
  fi
  if ! have cmake; then
    problems+=("cmake not found (colcon needs it to build nrv_msgs)")
    missing_pkgs+=(cmake)
  fi
  if ! have g++ && ! have c++; then
    problems+=("no C++ compiler (g++) found (needed to build nrv_msgs)")
    missing_pkgs+=(g++)
  fi
  if ! have gcc && ! have cc; then
    problems+=("no C compiler (gcc) found (needed to build nrv_msgs)")
    missing_pkgs+=(gcc)
  fi
  if ! have make; then
    problems+=("make not found")
    missing_pkgs+=(make)
  fi
  return 0
}

report() {
  printf '%s\n' "$1" >&2
  printf '  - %s\n' "${problems[@]}" >&2
}

check
[ ${#problems[@]} -eq 0 ] && exit 0
report 'setup: missing system dependencies:'

if [ ${#missing_pkgs[@]} -gt 0 ] && [ "$(id -u)" = 0 ] && have apt-get; then
  mapfile -t pkgs < <(printf '%s\n' "${missing_pkgs[@]}" | sort -u)
  printf 'setup: running as root: apt-get update && apt-get install %s\n' "${pkgs[*]}" >&2
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -q >&2
  installable=()
  for p in "${pkgs[@]}"; do
    policy="$(apt-cache policy "$p" 2>/dev/null || true)"
    if [[ "$policy" =~ Candidate:\ [^\(] ]]; then
      installable+=("$p")
    else
      printf 'setup: apt has no package %s on this system\n' "$p" >&2
    fi
  done
  if [ ${#installable[@]} -gt 0 ]; then
    apt-get install -y -q --no-install-recommends "${installable[@]}" >&2
  fi
  check
  if [ ${#problems[@]} -eq 0 ]; then
    printf 'setup: system dependencies installed\n' >&2
    exit 0
  fi
  report 'setup: still missing:'
fi

cat >&2 <<'MSG'
setup: install them and re-run. On Debian 12 (as root):
    apt-get update && apt-get install -y cmake g++ make python3.11 python3.11-venv python3.11-dev
  Debian 13 ships Python 3.13 only: install a CPython 3.11 (e.g. pyenv, or `uv python install 3.11`)
  and point the Makefile at it:  make PYTHON=/path/to/python3.11 setup
MSG
exit 1
