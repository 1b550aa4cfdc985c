#!/usr/bin/env bash
# Print the path of a working CPython X.Y interpreter (one that runs and has venv), or say on
# stderr where it looked and exit 1.
#
#   scripts/find_python.sh 3.12
#
# Looks, in this order, at: pythonX.Y on PATH (a pyenv shim of a version that is not selected
# does not run and is passed over), the pyenv versions X.Y.* (newest first) under
# $(pyenv root) or ${PYENV_ROOT:-~/.pyenv}, /usr/local/bin/pythonX.Y and /usr/bin/pythonX.Y.
set -euo pipefail

wanted="${1:?usage: find_python.sh X.Y}"
[[ "${wanted}" =~ ^3\.[0-9]+$ ]] || { echo "find_python: not a version X.Y: ${wanted}" >&2; exit 2; }
name="python${wanted}"

candidates=()
if on_path="$(command -v "${name}")"; then
  candidates+=("${on_path}")
fi
pyenv_roots=("${PYENV_ROOT:-${HOME}/.pyenv}")
if command -v pyenv > /dev/null; then
  pyenv_roots=("$(pyenv root 2> /dev/null || true)" "${pyenv_roots[@]}")
fi
seen_roots=()
for root in "${pyenv_roots[@]}"; do
  [[ -n "${root}" && -d "${root}/versions" && " ${seen_roots[*]} " != *" ${root} "* ]] \
    || continue
  seen_roots+=("${root}")
  mapfile -t found < <(find "${root}/versions" -mindepth 1 -maxdepth 1 -name "${wanted}.*" \
    -printf '%f\n' | grep -E "^${wanted//./\\.}\.[0-9]+$" | sort -r -V || true)
  for version in "${found[@]}"; do
    candidates+=("${root}/versions/${version}/bin/${name}")
  done
done
candidates+=("/usr/local/bin/${name}" "/usr/bin/${name}")

for candidate in "${candidates[@]}"; do
  [[ -x "${candidate}" ]] || continue
  if "${candidate}" -c "import sys, venv, ensurepip
sys.exit(sys.version_info[:2] != (${wanted/./, }))" > /dev/null 2>&1; then
    printf '%s\n' "${candidate}"
    exit 0
  fi
done
echo "no Python ${wanted} found (looked for ${name} on PATH, pyenv versions ${wanted}.* in \
${seen_roots[*]:-no pyenv root}, /usr/local/bin and /usr/bin)" >&2
exit 1
