# Step 5 of scripts/setup.sh (sourced by it, not run on its own): the interface packages.
#
# quadgrasp_interfaces (this repository) and the MoveIt set of scripts/moveit_interfaces.lock
# are built with CMake for Python only (scripts/cmake/ros_interfaces.cmake: no C++ generators,
# the same type hashes). Of the MoveIt set only the types of scripts/moveit_interfaces.types and
# the types they refer to are built (scripts/interface_subset.py; QUADGRASP_MOVEIT_FULL=1 builds
# the whole packages). Each package is built as soon as the packages it depends on are, into a
# staging prefix in $cache/interfaces/<key>/ that is then copied into the environment. <key> is
# a hash of everything the build reads (sources, ROS wheel pins, Python, compiler, the build
# functions here and the CMake files), so an unchanged tree is built once per machine. Uses: repo venv py version stamps
# site cache force say die since hash_of stamp_ok stamp_write run_logged (from setup.sh).

interfaces_include="${repo}/scripts/cmake/ros_interfaces.cmake"
moveit_lock="${repo}/scripts/moveit_interfaces.lock"
moveit_types="${repo}/scripts/moveit_interfaces.types"
subset_script="${repo}/scripts/interface_subset.py"

build_inputs_hash() {
  # What every interface build reads besides its sources.
  local compiler
  compiler="$(c++ -dumpfullversion 2> /dev/null || c++ --version 2> /dev/null | head -n 1)"
  hash_of "${interfaces_include}" "$(declare -f build_one build_tree)" \
    "${repo}/quadgrasp_interfaces/cmake/drop_missing_include_dirs.cmake" \
    "${repo}/scripts/idl_cache/sitecustomize.py" "${version}" "$(uname -m)" \
    "$(cmake --version | head -n 1)" "${compiler}" "$(grep -E '^ros-' "${repo}/requirements.txt")"
}

build_one() {
  # build_one SOURCE BUILD PREFIX: configure, build and install one package into PREFIX.
  local source="$1" build="$2" prefix="$3" generator=()
  command -v ninja > /dev/null && generator=(-G Ninja)
  mkdir -p "${build}"
  # Only the environment's and the staging prefix's packages; a sourced ROS install (another
  # Python) is kept out of the build. The generators share their IDL parse trees (idl_cache/).
  # The wheels' ros_wheels_bootstrapper.pth starts every Python of the environment twice (it sets
  # LD_LIBRARY_PATH and execs itself again) unless its guard is set: set here once for the
  # 50-odd Python starts of a package build (0.047 instead of 0.088 CPU s each).
  _ROS_WHEELS_BOOTSTRAP_COMPLETE=1 LD_LIBRARY_PATH="${build_library_path}" \
  PYTHONPATH="${repo}/scripts/idl_cache" QUADGRASP_IDL_CACHE="${prefix%/prefix}/idl-cache" \
    AMENT_PREFIX_PATH="${prefix}:${venv}" CMAKE_PREFIX_PATH="${prefix}:${venv}" \
    bash -c '
      set -e
      cmake "${@:4}" -S "$1" -B "$2" -DCMAKE_BUILD_TYPE=Release -DCMAKE_INSTALL_PREFIX="$3" \
        -DPython3_EXECUTABLE="'"${py}"'" -DBUILD_TESTING=OFF \
        -DCMAKE_PROJECT_INCLUDE="'"${interfaces_include}"'" -DQUADGRASP_PYTHON_ONLY=ON
      cmake --build "$2" --parallel "'"$(nproc)"'"
      cmake --install "$2"' build_one "${source}" "${build}" "${prefix}" "${generator[@]}" \
    > "${build}/build.log" 2>&1
}

build_tree() {
  # build_tree KEY NAME=SOURCE...: build the packages (in dependency order, independent ones at
  # the same time) into $cache/interfaces/KEY/prefix unless it is there already.
  local key="$1" entry name failed=0 tree="${cache}/interfaces/$1"
  shift
  [[ "${force}" != 1 && -f "${tree}/complete" ]] && return 0
  local work="${tree}.tmp-$$"
  rm -rf "${work}"
  mkdir -p "${work}/prefix"
  local -A source_of=() pid_of=() done_of=()
  local -a order=()
  for entry in "$@"; do
    source_of["${entry%%=*}"]="${entry#*=}"
    order+=("${entry%%=*}")
  done
  while (( ${#done_of[@]} < ${#order[@]} )); do
    for name in "${order[@]}"; do
      [[ -n "${pid_of[${name}]:-}" || -n "${done_of[${name}]:-}" ]] && continue
      local ready=1 other
      for other in "${order[@]}"; do
        if [[ "${other}" != "${name}" && -z "${done_of[${other}]:-}" ]] \
            && grep -qE "<(build_)?depend>${other}</" "${source_of[${name}]}/package.xml"; then
          ready=0
        fi
      done
      (( ready )) || continue
      say "interfaces: building ${name}"
      build_one "${source_of[${name}]}" "${work}/build/${name}" "${work}/prefix" &
      pid_of["${name}"]=$!
      eval "started_${name}=\${EPOCHREALTIME}"
    done
    local finished=''
    wait -n -p finished "${pid_of[@]}" || failed=1
    for name in "${order[@]}"; do
      if [[ "${pid_of[${name}]:-}" == "${finished}" ]]; then
        unset 'pid_of[${name}]'
        done_of["${name}"]=1
        if (( failed )); then
          tail -n 40 "${work}/build/${name}/build.log" >&2 || true
          wait || true
          die "building ${name} failed (full log: ${work}/build/${name}/build.log)"
        fi
        local started_var="started_${name}"
        say "interfaces: ${name} built ($(since "${!started_var}") s)"
      fi
    done
  done
  # Bytecode is compiled where the tree is installed; the text files that name the staging
  # prefix or this environment (CMake exports, shell hooks, the ament index) are recorded to be
  # rewritten there.
  find "${work}/prefix" -name __pycache__ -prune -exec rm -rf {} +
  printf '%s\n%s\n' "${work}/prefix" "${venv}" > "${work}/built-at"
  (cd "${work}/prefix" && grep -rlIF -e "${work}/prefix" -e "${venv}" . || true) > "${work}/paths"
  [[ -n "${QUADGRASP_KEEP_BUILD:-}" ]] || rm -rf "${work}/build" "${work}/idl-cache"
  touch "${work}/complete"
  if [[ -d "${tree}" ]]; then
    rm -rf "${tree}.old-$$" && mv "${tree}" "${tree}.old-$$" && rm -rf "${tree}.old-$$"
  fi
  mv -T "${work}" "${tree}" 2> /dev/null || rm -rf "${work}"  # another set-up was first
}

install_tree() {
  # install_tree KEY: copy a built tree into the environment, its paths made the environment's,
  # and compile its Python modules.
  local tree="${cache}/interfaces/$1" file staged built_venv
  { IFS= read -r staged && IFS= read -r built_venv; } < "${tree}/built-at"
  cp -a "${tree}/prefix/." "${venv}/"
  while IFS= read -r file; do
    [[ -n "${file}" ]] && sed -i -e "s|${staged}|${venv}|g" -e "s|${built_venv}|${venv}|g" \
      "${venv}/${file}"
  done < "${tree}/paths"
  local packages=()
  mapfile -t packages < <(cd "${tree}/prefix" && find "lib/python${version}/site-packages" \
    -mindepth 1 -maxdepth 1 -type d)
  (( ${#packages[@]} )) && "${py}" -m compileall -q -j 0 "${packages[@]/#/${venv}/}" > /dev/null
  return 0
}

ros_install_with_moveit() {
  # Print the prefix of AMENT_PREFIX_PATH (not this environment) whose moveit_msgs and
  # grasping_msgs this environment's Python imports; status 1 when there is none.
  local prefix
  local -a prefixes
  IFS=: read -ra prefixes <<< "${AMENT_PREFIX_PATH:-}"
  for prefix in "${prefixes[@]}"; do
    [[ -n "${prefix}" && "${prefix}" != "${venv}" && -f "${prefix}/share/moveit_msgs/package.xml" \
      && -f "${prefix}/share/grasping_msgs/package.xml" ]] || continue
    if (cd / && "${py}" -c 'import sys, grasping_msgs.action, moveit_msgs.msg
sys.exit(not moveit_msgs.__file__.startswith(sys.argv[1]))' "${prefix}") > /dev/null 2>&1; then
      printf '%s\n' "${prefix}"
      return 0
    fi
    say "interfaces: ${prefix} has moveit_msgs and grasping_msgs, but Python ${version} of the \
environment does not import them (a ROS install of another Python?): building them" >&2
  done
  return 1
}

sources_signature() {
  # A hash of the paths, sizes and modification times of the files under the given folders,
  # and of the lock (a new pin is fetched and verified again).
  { find "$@" -type f -printf '%p %s %T@\n' | LC_ALL=C sort; cat "${moveit_lock}"; } \
    | sha256sum | cut -d' ' -f1
}

content_hashes() {
  # Print the content hash of each package folder (fetch_interfaces.py --hash: it reads every
  # file, 0.7 s for the four), the last answer again while no file changed path, size or time.
  local signature answer
  signature="$(sources_signature "$@")"
  if [[ "${force}" != 1 && -f "${stamps}/sources.hashes" \
        && "$(head -n 1 "${stamps}/sources.hashes")" == "${signature}" ]]; then
    tail -n +2 "${stamps}/sources.hashes"
    return 0
  fi
  answer="$("${py}" -I -S "${repo}/scripts/fetch_interfaces.py" --hash "$@")" || return 1
  printf '%s\n%s\n' "${signature}" "${answer}" > "${stamps}/sources.hashes"
  printf '%s\n' "${answer}"
}

moveit_sources() {
  # Print the folder with the four upstream packages: the given or shared one, else the pinned
  # archives downloaded into the cache; status 1 with the reason on stderr when neither works.
  local folder="${QUADGRASP_ROS_INTERFACES:-${repo}/../shared/ros-interfaces}" name
  if [[ -d "${folder}" ]]; then
    for name in "${moveit_packages[@]}"; do
      [[ -f "${folder}/${name}/package.xml" ]] || die "${folder}/${name} is missing"
    done
    (cd "${folder}" && pwd)
    return 0
  fi
  [[ -z "${QUADGRASP_ROS_INTERFACES:-}" ]] || die "QUADGRASP_ROS_INTERFACES: no ${folder}"
  # Downloaded and verified by an earlier run, and unchanged since (content_hashes' record).
  if [[ "${force}" != 1 && -f "${stamps}/sources.hashes" && -d "${cache}/sources" ]] \
      && [[ "$(head -n 1 "${stamps}/sources.hashes")" \
            == "$(sources_signature "${moveit_packages[@]/#/${cache}/sources/}" 2> /dev/null)" ]]
  then
    printf '%s\n' "${cache}/sources"
    return 0
  fi
  "${py}" -I -S "${repo}/scripts/fetch_interfaces.py" "${cache}/sources" > "${stamps}/fetch.log" 2>&1 \
    || { sed -n 's/^fetch_interfaces: error: //p' "${stamps}/fetch.log" | tail -n 1 >&2; return 1; }
  printf '%s\n' "${cache}/sources"
}

interfaces_step() {
  local step_time="${EPOCHREALTIME}" inputs entries=() moveit_key='' status_line source name
  local full="${QUADGRASP_MOVEIT_FULL:-0}" subset_dir='' built
  site="${venv}/lib/python${version}/site-packages"
  mapfile -t moveit_packages < <(awk '!/^#/ && NF { print $1 }' "${moveit_lock}")
  command -v cmake > /dev/null || die 'cmake not found (apt-get install cmake g++)'
  command -v c++ > /dev/null || die 'no C++ compiler found (apt-get install g++)'
  inputs="$(build_inputs_hash)"

  # quadgrasp_interfaces
  local own_files=("${repo}/quadgrasp_interfaces/CMakeLists.txt"
                   "${repo}/quadgrasp_interfaces/package.xml"
                   "${repo}"/quadgrasp_interfaces/srv/*.srv)
  local own_key
  own_key="quadgrasp_interfaces-$(hash_of "${own_files[@]}" "${inputs}" | cut -c1-16)"
  local own_needed=0
  if ! stamp_ok interfaces "${own_key}" || [[ ! -f "${site}/quadgrasp_interfaces/__init__.py" ]]
  then
    own_needed=1
  fi

  # the MoveIt set: a ROS install's, else built from sources
  local moveit_needed=0 prefix
  if [[ "${QUADGRASP_MOVEIT:-1}" == 0 ]]; then
    status_line='not installed: QUADGRASP_MOVEIT=0'
  elif prefix="$(ros_install_with_moveit)"; then
    status_line="from the ROS 2 install at ${prefix}"
  elif source="$(moveit_sources 2> "${stamps}/fetch.err")"; then
    local hashes listing
    listing="$(content_hashes "${moveit_packages[@]/#/${source}/}")" \
      || die "hashing the MoveIt interface sources in ${source} failed"
    mapfile -t hashes <<< "${listing}"
    # The subset's inputs: the types file and the script that writes it (not when full).
    local subset_inputs=(full)
    [[ "${full}" == 1 ]] || subset_inputs=("${moveit_types}" "${subset_script}")
    moveit_key="moveit-$(hash_of "${moveit_packages[*]}" "${hashes[*]}" "${inputs}" \
      "${subset_inputs[@]}" | cut -c1-16)"
    status_line="built from ${source}"
    if [[ "${source}" == "${cache}/sources" ]]; then
      status_line="built from the pinned upstream releases (verified; fetched from \
${QUADGRASP_INTERFACES_URL:-https://github.com} into ${source})"
    fi
    if [[ "${full}" == 1 ]]; then
      status_line="${status_line}, whole packages"
    else
      status_line="${status_line}, the types quadgrasp uses (scripts/moveit_interfaces.types; \
QUADGRASP_MOVEIT_FULL=1 for the whole packages)"
    fi
    if ! stamp_ok moveit_interfaces "${moveit_key}" \
        || [[ ! -f "${site}/moveit_msgs/__init__.py" || ! -f "${site}/grasping_msgs/__init__.py" ]]
    then
      moveit_needed=1
      built=("${moveit_packages[@]}")
      if [[ "${full}" != 1 ]]; then
        # Packages of the used types only, written beside the tree they are built into.
        subset_dir="${cache}/interfaces/${moveit_key}.subset-$$"
        rm -rf "${subset_dir}"
        local listing
        listing="$("${py}" -I -S "${subset_script}" "${source}" "${subset_dir}" \
          "${moveit_packages[@]}" 2> "${stamps}/subset.log")" \
          || die "selecting the MoveIt types failed: $(tail -n 1 "${stamps}/subset.log")"
        mapfile -t built <<< "${listing}"
        source="${subset_dir}"
      fi
      for name in "${built[@]}"; do
        entries+=("${name}=${source}/${name}")
      done
    fi
  elif [[ -f "${site}/moveit_msgs/__init__.py" && -f "${stamps}/moveit_interfaces.status" ]]
  then
    # Installed by an earlier run: kept, with the reason the sources are not at hand now.
    local previous
    previous="$(cat "${stamps}/moveit_interfaces.status")"
    status_line="${previous%% (kept; no sources now:*} (kept; no sources now: \
$(tail -n 1 "${stamps}/fetch.err"))"
  else
    status_line="not installed: $(tail -n 1 "${stamps}/fetch.err"). To get them: put \
${moveit_packages[*]} in \$QUADGRASP_ROS_INTERFACES, point \$QUADGRASP_INTERFACES_URL at a \
mirror, or source a ROS 2 Jazzy that has them (docs/setup.md); the node serves plan_grasps only"
  fi

  if (( ! own_needed && ! moveit_needed )); then
    say "interfaces: up to date (MoveIt interfaces ${status_line})"
    printf '%s\n' "${status_line}" > "${stamps}/moveit_interfaces.status"
    return 0
  fi
  # The library path the environment's Python sets for itself (see build_one).
  build_library_path="$(cd / && "${py}" -c \
    'import os; print(os.environ.get("LD_LIBRARY_PATH", ""))')"
  # Both trees at once: quadgrasp_interfaces builds beside the first MoveIt packages.
  local own_pid=''
  if (( own_needed )); then
    build_tree "${own_key}" "quadgrasp_interfaces=${repo}/quadgrasp_interfaces" &
    own_pid=$!
  fi
  if (( moveit_needed )); then
    build_tree "${moveit_key}" "${entries[@]}"
    [[ -z "${subset_dir}" ]] || rm -rf "${subset_dir}"
  fi
  if [[ -n "${own_pid}" ]]; then
    wait "${own_pid}" || die 'building quadgrasp_interfaces failed'
    install_tree "${own_key}"
    (cd / && run_logged "${stamps}/check.log" "${py}" -c \
      'from quadgrasp_interfaces.srv import PlanGrasps; PlanGrasps.Request(); PlanGrasps.Response()')
    stamp_write interfaces "${own_key}"
  fi
  if (( moveit_needed )); then
    # An earlier installation of these packages (whole or a subset) goes first.
    for name in "${moveit_packages[@]}"; do
      rm -rf "${site}/${name}" "${site}/${name}"-*.egg-info "${venv}/share/${name}" \
        "${venv}/include/${name}" "${venv}/lib/lib${name}__"*.so \
        "${venv}/share/ament_index/resource_index/"*/"${name}"
    done
    install_tree "${moveit_key}"
    (cd / && run_logged "${stamps}/check.log" "${py}" -c \
      'from moveit_msgs.msg import Grasp; from moveit_msgs.srv import GraspPlanning
from grasping_msgs.action import GraspPlanning as A; Grasp(); GraspPlanning.Request(); A.Goal()')
    stamp_write moveit_interfaces "${moveit_key}"
  fi
  printf '%s\n' "${status_line}" > "${stamps}/moveit_interfaces.status"
  say "interfaces: installed ($(since "${step_time}") s; MoveIt interfaces ${status_line})"
}
