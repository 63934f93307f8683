#!/usr/bin/env bash
# Install Debian's headless-capable Chromium (for tests/test_viz.py) if it is missing.
# Idempotent and non-interactive; needs root (or sudo) and access to the Debian mirrors.
# Usage: .ci/install_chromium.sh   (the binary ends up at /usr/bin/chromium)
set -euo pipefail

CHROMIUM=/usr/bin/chromium
if [ -x "$CHROMIUM" ]; then
    echo "install_chromium: $("$CHROMIUM" --version 2>/dev/null || echo chromium) already installed"
    exit 0
fi

SUDO=""
if [ "$(id -u)" -ne 0 ]; then
    if command -v sudo >/dev/null 2>&1; then
        SUDO="sudo -n"
    else
        echo "install_chromium: not root and no sudo; install the Debian package 'chromium'" >&2
        exit 1
    fi
fi
if ! command -v apt-get >/dev/null 2>&1; then
    echo "install_chromium: apt-get not found (not Debian/Ubuntu); install chromium yourself" >&2
    exit 1
fi

export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -q
$SUDO apt-get install -y -q --no-install-recommends chromium fonts-liberation
"$CHROMIUM" --version
