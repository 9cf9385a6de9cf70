#!/usr/bin/env bash
# Install what the browser/live-view tests need (tests/test_live.py, tests/test_report_html.py):
#   - Node.js >= 18 and npm (Debian packages `nodejs`, `npm`) for the real Foxglove protocol client,
#   - Chromium (Debian package `chromium`) to open the HTML report headless,
#   - the npm packages pinned in tests/js/package.json + package-lock.json (`npm ci`).
# Idempotent and fast when everything is there (no apt, no npm call). Called by .ci/run before
# `make test`; a developer without these tools still passes `make test` (those tests skip, saying why).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

node_ok() { command -v node >/dev/null 2>&1 && node -e 'process.exit(parseInt(process.versions.node, 10) >= 18 ? 0 : 1)'; }
have_chromium() { command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1; }

pkgs=()
node_ok || pkgs+=(nodejs)
command -v npm >/dev/null 2>&1 || pkgs+=(npm)
have_chromium || pkgs+=(chromium)
if [ ${#pkgs[@]} -gt 0 ]; then
  if [ "$(id -u)" -ne 0 ]; then
    echo "install_test_tools: need ${pkgs[*]} (Debian packages): run as root, or: sudo apt-get install ${pkgs[*]}" >&2
    exit 1
  fi
  echo "install_test_tools: apt-get install ${pkgs[*]}"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${pkgs[@]}" >/dev/null
fi
node_ok || { echo "install_test_tools: Node.js >= 18 needed, have $(node --version 2>/dev/null || echo none)" >&2; exit 1; }

# npm packages: `npm ci` when node_modules is missing or older than the lock file
stamp=tests/js/node_modules/.nrv-installed
if [ ! -f "$stamp" ] || [ tests/js/package-lock.json -nt "$stamp" ] || [ tests/js/package.json -nt "$stamp" ]; then
  echo "install_test_tools: npm ci (tests/js)"
  (cd tests/js && npm ci --no-audit --no-fund --loglevel=error)
  touch "$stamp"
fi
echo "install_test_tools: ok (node $(node --version), $(command -v chromium || command -v chromium-browser))"
