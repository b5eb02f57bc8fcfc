#!/usr/bin/env bash
# Installs Debian's headless-capable Chromium for the replay browser test
# (scripts/test-replay-browser.sh, tests/replay_browser.rs). Idempotent: does nothing when
# /usr/bin/chromium already exists. Needs root (or sudo) and apt.
set -euo pipefail
if [[ -x /usr/bin/chromium ]]; then
    echo "chromium already installed: $(/usr/bin/chromium --version 2>/dev/null || echo /usr/bin/chromium)"
    exit 0
fi
SUDO=""
if [[ $(id -u) -ne 0 ]]; then
    command -v sudo >/dev/null || { echo "install-chromium.sh: needs root or sudo" >&2; exit 1; }
    SUDO="sudo"
fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update
$SUDO apt-get install -y chromium
/usr/bin/chromium --version
