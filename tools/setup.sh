#!/usr/bin/env bash
# Idempotent set-up: venv with pinned wheels, fixups the ROS wheels need, colcon build.
# --cfd: also OpenFOAM for the openfoam fluid model (tools/setup_cfd.sh; needs root or sudo).
# Each step is skipped when its inputs have not changed since it last succeeded.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
# one set-up at a time (parallel test runs, helpers): the venv and install/ are shared
exec 9>"$root/.bench-setup.lock"; flock 9
quiet=0; cfd=0
for arg in "$@"; do
  case "$arg" in
    --quiet) quiet=1 ;;
    --cfd) cfd=1 ;;     # also the OpenFOAM fluid model's tools (tools/setup_cfd.sh)
    *) echo "setup: unknown option $arg (known: --quiet, --cfd)" >&2; exit 2 ;;
  esac
done
say() { [ $quiet -eq 1 ] || echo "setup: $*"; }
venv="$root/.venv"
py="$venv/bin/python"

# 1. venv on Python 3.11 (the ROS wheels are cp311 only)
if [ ! -x "$py" ]; then
  interp=""
  for c in python3.11 python3; do
    if command -v "$c" >/dev/null && "$c" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then
      interp="$c"; break
    fi
  done
  [ -n "$interp" ] || { echo "setup: Python 3.11 is required (ROS 2 Jazzy wheels are cp311 only)" >&2; exit 1; }
  echo "setup: creating .venv with $interp"
  "$interp" -m venv "$venv"
  "$py" -m pip install -q --upgrade pip
fi

# 2. pinned packages (requirements/bench.in names them, constraints.txt pins everything)
req_hash=$(cat requirements/bench.in requirements/constraints.txt | sha256sum | cut -c1-16)
if [ "$(cat "$venv/.bench-requirements" 2>/dev/null)" != "$req_hash" ]; then
  echo "setup: installing pinned packages (first run takes a few minutes)"
  "$py" -m pip install -q -r requirements/bench.in -c requirements/constraints.txt
  echo "$req_hash" > "$venv/.bench-requirements"
fi

# 3. the wheels' CMake exports name the build machine's include dirs: point them here
inc=$("$py" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')
npinc=$("$py" -c 'import numpy; print(numpy.get_include())')
files=$(grep -rl "/opt/python/cp311-cp311" "$venv"/share/*/cmake/ 2>/dev/null || true)
if [ -n "$files" ]; then
  say "rewriting build-machine paths in $(echo "$files" | wc -l) CMake files"
  # numpy's path first: it is longer and shares the prefix
  echo "$files" | xargs sed -i \
    -e "s#/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include#$npinc#g" \
    -e "s#/opt/python/cp311-cp311/include/python3.11#$inc#g"
fi

# 4. colcon build, skipped when no file under src/ (nor colcon.meta) changed
src_hash=$( (find src colcon.meta -type f -not -name '*.pyc' -not -path '*/__pycache__/*' -print0 \
  | sort -z | xargs -0 sha256sum) | sha256sum | cut -c1-16)
if [ "$(cat install/.bench-src 2>/dev/null)" != "$src_hash" ] || [ ! -f install/setup.bash ]; then
  say "colcon build"
  export CMAKE_PREFIX_PATH="$venv" AMENT_PREFIX_PATH="$venv"
  export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
  log=$(mktemp)
  if ! "$venv/bin/colcon" --log-base build/log build --base-paths src --build-base build \
       --install-base install --metas colcon.meta \
       --cmake-args -DPython3_EXECUTABLE="$py" -DBUILD_TESTING=OFF >"$log" 2>&1; then
    cat "$log" >&2; rm -f "$log"; echo "setup: colcon build failed" >&2; exit 1
  fi
  [ $quiet -eq 1 ] || tail -n 3 "$log"
  rm -f "$log"
  echo "$src_hash" > install/.bench-src
fi
say "ready"
if [ $cfd -eq 1 ]; then
  exec 9>&-      # the CFD set-up has its own lock; release the venv's
  bash "$root/tools/setup_cfd.sh"
fi
