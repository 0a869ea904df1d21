#!/usr/bin/env bash
# Install the ROS 1 core from Debian's own packages (bookworm: ros-core 1.16, rospy 1.15),
# for the dVRK CRTK transport (hw_interfaces/transports/dvrk_ros.py) and its loopback tests.
# Idempotent: exits at once when roscore and rospy are already there. Needs root (or sudo).
# The project venv (Python 3.11) imports rospy from /usr/lib/python3/dist-packages; the
# transport adds that path itself only when rospy is asked for.
# Safe to run concurrently (parallel test workers): one apt run at a time, under a lock
# shared with install-browser.sh, and the check is repeated once the lock is held.
set -euo pipefail

PKGS=(ros-core python3-rospy python3-sensor-msgs python3-geometry-msgs python3-std-msgs)

have_all() {
  command -v roscore >/dev/null 2>&1 || return 1
  for p in "${PKGS[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || return 1
  done
}

if have_all; then
  echo "install-ros: ROS 1 core already installed"
  exit 0
fi

lock="${TMPDIR:-/tmp}/palpate-apt.lock"
(umask 0; : >>"$lock") 2>/dev/null || true   # readable by root and by a user's sudo run alike
exec 9<"$lock"
flock 9
if have_all; then
  echo "install-ros: ROS 1 core installed by a concurrent run"
  exit 0
fi

SUDO=""
if [ "$(id -u)" -ne 0 ]; then
  if command -v sudo >/dev/null 2>&1; then SUDO="sudo"; else
    echo "install-ros: needs root (or sudo) to apt-get install ${PKGS[*]}" >&2; exit 1
  fi
fi

export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get -o DPkg::Lock::Timeout=600 update -qq
$SUDO apt-get -o DPkg::Lock::Timeout=600 install -y -qq --no-install-recommends "${PKGS[@]}"
have_all || { echo "install-ros: packages installed but roscore/rospy still missing" >&2; exit 1; }
echo "install-ros: ROS 1 core installed"
