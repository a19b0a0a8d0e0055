#!/bin/sh
# Debian's Chromium and ChromeDriver for the HMI's browser test (tests/test_hmi.py), which
# drives the system browser headless through selenium; nothing is downloaded by the test tools.
# As root with apt-get: installs them if missing. Otherwise says why and exits 0, so CI goes
# on and the browser tests skip with that reason.
set -eu
if command -v chromium >/dev/null 2>&1 && command -v chromedriver >/dev/null 2>&1; then
    echo "provision-browser: $(chromium --version 2>/dev/null || echo chromium) and chromedriver present"
    exit 0
fi
if [ "$(id -u)" -ne 0 ] || ! command -v apt-get >/dev/null 2>&1; then
    echo "provision-browser: not root or no apt-get: chromium not installed (browser tests will skip)" >&2
    exit 0
fi
export DEBIAN_FRONTEND=noninteractive
if ! apt-get install -y --no-install-recommends chromium chromium-driver >/dev/null 2>&1; then
    apt-get update >/dev/null 2>&1 || true
    apt-get install -y --no-install-recommends chromium chromium-driver >/dev/null 2>&1 ||
        echo "provision-browser: apt-get could not install chromium (browser tests will skip)" >&2
fi
command -v chromium >/dev/null 2>&1 && echo "provision-browser: $(chromium --version)" || true
