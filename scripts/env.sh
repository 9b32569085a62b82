# Sourced by scripts/demo and scripts/test: makes (once) and activates the
# project venv with everything the package needs, and keeps DDS on loopback.
set -eu
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
venv=${INTARDER_VENV:-$root/.venv}
stamp=$venv/.intarder-installed
if [ ! -x "$venv/bin/python" ]; then
  echo "[setup] creating venv $venv" >&2
  python3 -m venv "$venv"
fi
# the stamp names the checkout the venv's editable install points at: a venv shared with another
# clone (INTARDER_VENV) is re-pointed here, or every node would run the other clone's code
if [ ! -f "$stamp" ] || [ "$root/setup.py" -nt "$stamp" ] || [ "$(cat "$stamp")" != "$root" ]; then
  echo "[setup] installing intarder_ros ($root) and its dependencies (about half a minute on a fresh machine)" >&2
  "$venv/bin/python" -m pip install -q --upgrade pip >&2
  # --no-compile: a module is compiled when it is first imported, and kept (below); compiling every
  # installed module up front took half of the install's minute (54 s with, 29 s without, measured here)
  "$venv/bin/python" -m pip install -q --no-compile -e "$root[ros,test,fmi]" >&2
  echo "$root" > "$stamp"
fi
# shellcheck disable=SC1091
. "$venv/bin/activate"
# keep the compiled modules in the venv (installed --no-compile): with PYTHONDONTWRITEBYTECODE set, as
# some machines have it, every process the tests start compiled numpy, rclpy and scipy again (1 s each)
unset PYTHONDONTWRITEBYTECODE
# DDS discovery must never leave the machine; every run gets its own domain.
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-$(( ($$ % 90) + 10 ))}
export MPLBACKEND=Agg
