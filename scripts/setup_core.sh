#!/usr/bin/env bash
# Set up the ROS-free core under Python 3.12 (ROS 2 Jazzy on Ubuntu 24.04 runs 3.12; the ROS 2
# wheels on PyPI are cp311 only): one idempotent step, for running the core suite under 3.12.
#
#   scripts/setup_core.sh                                # environment at <repo>/.venv-core312
#   QUADGRASP_CORE_VENV=/tmp/qc scripts/setup_core.sh    # or anywhere else
#   .venv-core312/bin/python -m pytest --core            # the core suite (see test/conftest.py)
#
# 1. creates the virtual environment with Python 3.12 (no ROS package is ever installed in it),
# 2. checks that requirements-core.txt pins the versions of requirements.txt (but the overrides
#    of requirements-core.in; scripts/lock_requirements.sh writes both) and installs it, wheels
#    only,
# 3. installs this repository in editable mode without dependencies,
# 4. plans on two built-in shapes (which compiles the numba kernels once) and imports the CLI,
#    and checks that nothing of ROS was loaded or is installed.
#
# Each step leaves a stamp (a hash of its inputs) in <venv>/.quadgrasp/ and is skipped when the
# stamp matches. Environment:
#   QUADGRASP_CORE_VENV    virtual environment directory (default <repo>/.venv-core312)
#   QUADGRASP_CORE_PYTHON  Python 3.12 that creates it (default: scripts/find_python.sh 3.12)
#   QUADGRASP_FORCE=1      redo every step
set -euo pipefail

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="${QUADGRASP_CORE_VENV:-${repo}/.venv-core312}"
force="${QUADGRASP_FORCE:-0}"
start_seconds="${SECONDS}"
wanted=3.12
lock="${repo}/requirements-core.txt"

say() { printf 'setup-core: %s\n' "$*"; }
die() { printf 'setup-core: error: %s\n' "$*" >&2; exit 1; }
stamp_ok() { [[ "${force}" != 1 && -f "${stamps}/$1" && "$(cat "${stamps}/$1")" == "$2" ]]; }
stamp_write() { printf '%s\n' "$2" > "${stamps}/$1"; }
hash_of() {
  # sha256 over the given strings and file contents, in order.
  local item
  for item in "$@"; do
    if [[ -f "${item}" ]]; then printf '%s\n' "${item#"${repo}"/}"; sha256sum < "${item}"
    else printf '%s\n' "${item}"; fi
  done | sha256sum | cut -d' ' -f1
}
logged() {
  # Run a command with its output in a log file; show the log's end when it fails.
  local log="$1"
  shift
  "$@" > "${log}" 2>&1 && return 0
  grep -v '^WARNING: Location ' "${log}" | tail -n 40 >&2 || true
  die "command failed: $* (full log: ${log})"
}

# ---- 1. virtual environment --------------------------------------------------------------
if [[ ! -x "${venv}/bin/python" ]]; then
  python="${QUADGRASP_CORE_PYTHON:-}"
  if [[ -z "${python}" ]]; then
    python="$("${repo}/scripts/find_python.sh" "${wanted}")" \
      || die "set QUADGRASP_CORE_PYTHON to a Python ${wanted}"
  fi
  say "creating ${venv} with ${python}"
  "${python}" -m venv "${venv}"
  # Keep the environment out of git, colcon and ament_flake8 when it is inside the repository.
  printf '*\n' > "${venv}/.gitignore"
  touch "${venv}/COLCON_IGNORE" "${venv}/AMENT_IGNORE"
fi
venv="$(cd "${venv}" && pwd)"
py="${venv}/bin/python"
version="$("${py}" -c 'import sys; print("%d.%d" % sys.version_info[:2])')"
[[ "${version}" == "${wanted}" ]] || die "${venv} runs Python ${version}; it must be ${wanted}"
stamps="${venv}/.quadgrasp"
mkdir -p "${stamps}"

# ---- 2. requirements -------------------------------------------------------------------
# Every package both locks pin has the same version in both, but those requirements-core.in
# pins itself (each with its reason).
drift="$(awk '
  function key(name) { name = tolower(name); gsub(/[-_.]+/, "-", name); return name }
  FNR == 1 { file++ }
  /^[A-Za-z0-9][^ #]*==/ {
    split($1, pin, "==")
    if (file == 1) main[key(pin[1])] = pin[2]
    else if (file == 2) overridden[key(pin[1])] = 1
    else if (key(pin[1]) in main && main[key(pin[1])] != pin[2] && !(key(pin[1]) in overridden))
      printf "%s==%s (requirements.txt: %s) ", pin[1], pin[2], main[key(pin[1])]
  }' "${repo}/requirements.txt" "${repo}/requirements-core.in" "${lock}")"
[[ -z "${drift}" ]] || die "requirements-core.txt differs from requirements.txt: ${drift}\
(run scripts/lock_requirements.sh --core)"
requirements_hash="$(hash_of "${lock}" "${version}")"
if stamp_ok requirements "${requirements_hash}"; then
  say 'requirements: up to date'
else
  say "requirements: installing ${lock#"${repo}"/}"
  pip_pin="$(grep -E '^pip==' "${lock}" | cut -d' ' -f1 || true)"
  pip=("${py}" -m pip install --disable-pip-version-check --no-input)
  [[ -z "${pip_pin}" ]] || logged "${stamps}/pip.log" "${pip[@]}" "${pip_pin}"
  logged "${stamps}/pip.log" "${pip[@]}" --only-binary :all: -r "${lock}"
  stamp_write requirements "${requirements_hash}"
fi

# ---- 3. this repository, editable, without ROS -------------------------------------------
project_hash="$(hash_of "${repo}/setup.py" "${repo}/setup.cfg" "${repo}/package.xml" \
  "${requirements_hash}" "${repo}")"
if stamp_ok project "${project_hash}"; then
  say 'quadgrasp (editable, no ROS): up to date'
else
  say 'quadgrasp: installing the source tree in editable mode, without dependencies'
  (cd "${repo}" && logged "${stamps}/project.log" "${py}" -m pip install \
    --disable-pip-version-check --no-input --no-deps --no-build-isolation -e "${repo}")
  stamp_write project "${project_hash}"
fi

# ---- 4. the core runs without ROS (and its numba kernels are compiled) -------------------
# Plans on built-in shapes (quadgrasp_core.warmup, every numba kernel; numba keeps the 3.12
# cache files beside those of 3.11), imports the CLI, and fails if anything of ROS was loaded
# or is installed.
mapfile -t sources < <(cd "${repo}" && find quadgrasp_core quadgrasp_ros -name '*.py' \
  | LC_ALL=C sort)
run_hash="$(hash_of "${sources[@]/#/${repo}/}" "${project_hash}")"
if stamp_ok core_run "${run_hash}"; then
  say 'core without ROS: checked'
else
  say 'core without ROS: planning on built-in shapes (compiles the numba kernels)'
  (cd / && logged "${stamps}/core_run.log" "${py}" -c '
import importlib.util
import sys

from quadgrasp_core.warmup import compile_kernels
import quadgrasp_ros.cli  # noqa: F401

print("planned in %.1f s" % compile_kernels())
ros = [name for name in ("rclpy", "msg_adapters.services", "quadgrasp_interfaces")
       if name in sys.modules]
if ros or importlib.util.find_spec("rclpy") is not None:
    sys.exit("the core environment must run without ROS: %s" % (ros or "rclpy is installed"))')
  stamp_write core_run "${run_hash}"
fi

say "done in $((SECONDS - start_seconds)) s; core suite: ${py} -m pytest --core"
