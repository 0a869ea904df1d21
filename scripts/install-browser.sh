#!/bin/sh
# Install Debian's chromium for the real-browser tests (tests/app/test_browser.py).
# Idempotent: does nothing when /usr/bin/chromium exists. Needs root (CI has it).
# Safe to run concurrently: one apt run at a time, under a lock shared with install-ros.sh.
set -eu
if [ -x /usr/bin/chromium ]; then
    echo "chromium: $(/usr/bin/chromium --version 2>/dev/null || echo present)"
    exit 0
fi
lock="${TMPDIR:-/tmp}/palpate-apt.lock"
(umask 0; : >>"$lock") 2>/dev/null || true   # readable by root and by a user's sudo run alike
exec 9<"$lock"
flock 9
if [ -x /usr/bin/chromium ]; then
    echo "chromium: $(/usr/bin/chromium --version 2>/dev/null || echo present)"
    exit 0
fi
if [ "$(id -u)" -ne 0 ]; then
    echo "install-browser.sh: needs root to apt-get install chromium (run with sudo)" >&2
    exit 1
fi
export DEBIAN_FRONTEND=noninteractive
apt-get -o DPkg::Lock::Timeout=600 update -q
apt-get -o DPkg::Lock::Timeout=600 install -y -q --no-install-recommends chromium fonts-dejavu-core
/usr/bin/chromium --version
