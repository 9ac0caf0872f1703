#!/usr/bin/env bash
# Checks launch-scripts/ for real: the shell scripts parse (and pass shellcheck where it is
# installed); wormd.service passes `systemd-analyze verify` and keeps its hardening
# (`systemd-analyze security --offline`), where systemd-analyze exists; wormd.launch.py
# parses, and evaluates where ROS 2's `launch` package is installed (it is not on the
# package registry); run-wormd-sim starts wormd on the simulated worm and SIGINT stops it
# with exit 0 after venting; run-wormd-hil refuses a config the virtual board cannot serve,
# and otherwise starts the rig and wormd, passes SIGTERM on to wormd, and leaves neither
# process nor link behind.
#
# Usage: tests/launch-scripts.sh   WORMD=... WORMCTL=... use those binaries (default: a
# debug build of both). Ends with "launch-scripts: N passed, N failed, N skipped"; exits 1
# if anything failed.
set -uo pipefail
cd "$(dirname "$0")/.." || exit 1
root="$PWD"
passed=0 failed=0 skipped=0
pass() { echo "ok: $1"; passed=$((passed + 1)); }
fail() { echo "FAILED: $1" >&2; failed=$((failed + 1)); }
skip() { echo "skipped: $1"; skipped=$((skipped + 1)); }
tmp="$(mktemp -d)"
trap '[ -n "${KEEP_TMP:-}" ] || rm -rf "$tmp"' EXIT
# The daemons under test stay off the network and off other tests' DDS domains.
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ROS_DOMAIN_ID=211

# Process $1 runs (an exited child that is not yet reaped does not count).
alive() {
  local state
  state="$(ps -o stat= -p "$1" 2>/dev/null)" && [[ "$state" != Z* ]]
}

# Waits up to $3 s for a line matching $2 in file $1 while process $4 runs.
wait_for() {
  local i
  for ((i = 0; i < $3 * 20; i++)); do
    grep -q -- "$2" "$1" 2>/dev/null && return 0
    alive "$4" || { grep -q -- "$2" "$1" 2>/dev/null; return; }
    sleep 0.05
  done
  return 1
}

# Waits up to $2 s for our child $1 to exit and sets rc to its exit code. One that does not
# exit in time is killed (rc 137), and so is anything it left running: every process whose
# command line names this test's scratch folder.
wait_exit() {
  local i p
  for ((i = 0; i < $2 * 20; i++)); do
    alive "$1" || break
    sleep 0.05
  done
  alive "$1" && kill -KILL "$1" 2>/dev/null
  wait "$1"
  rc=$?
  for p in $(pgrep -f -- "$tmp"); do
    kill -KILL "$p" 2>/dev/null
  done
}

# 1. The shell scripts.
for s in launch-scripts/run-*; do
  if bash -n "$s"; then pass "$s parses"; else fail "$s does not parse"; fi
done
if command -v shellcheck >/dev/null; then
  if shellcheck launch-scripts/run-*; then pass "shellcheck launch-scripts/run-*"; else fail "shellcheck launch-scripts/run-*"; fi
else
  skip "no shellcheck (apt-get install shellcheck)"
fi

# 2. The systemd unit, in a scratch root: systemd's own units, and an executable where the
# unit expects wormd (verify checks only that it can be executed).
if command -v systemd-analyze >/dev/null; then
  sysroot="$tmp/sysroot"
  mkdir -p "$sysroot/usr/local/bin" "$sysroot/usr/lib/systemd" "$sysroot/etc/systemd/system"
  cp -a /usr/lib/systemd/system "$sysroot/usr/lib/systemd/"
  printf '#!/bin/sh\n' >"$sysroot/usr/local/bin/wormd"
  chmod +x "$sysroot/usr/local/bin/wormd"
  cp launch-scripts/wormd.service "$sysroot/etc/systemd/system/"
  # verify exits 0 on unknown keys and bad values (it only warns): any output is a failure.
  out="$(systemd-analyze verify --root="$sysroot" --man=no /etc/systemd/system/wormd.service 2>&1)"
  rc=$?
  if [ "$rc" -eq 0 ] && [ -z "$out" ]; then
    pass "systemd-analyze verify wormd.service"
  else
    fail "systemd-analyze verify wormd.service (exit $rc): $out"
  fi
  exposure="$(systemd-analyze security --offline=true --root="$sysroot" /etc/systemd/system/wormd.service 2>/dev/null |
    sed -n 's/.*Overall exposure level for wormd.service: \([0-9.]*\).*/\1/p')"
  # 2.5 when written; a value above 3 means some hardening was dropped.
  if [ -n "$exposure" ] && awk -v e="$exposure" 'BEGIN { exit !(e <= 3.0) }'; then
    pass "wormd.service exposure $exposure (systemd-analyze security, at most 3.0)"
  else
    fail "wormd.service exposure '${exposure}' is above 3.0 or unreadable"
  fi
else
  skip "no systemd-analyze"
fi

# 3. The launch file.
py="${SOFTWORM_PYTHON:-python3}"
if "$py" -c 'import ast, sys; ast.parse(open(sys.argv[1]).read(), sys.argv[1])' launch-scripts/wormd.launch.py; then
  pass "wormd.launch.py parses"
else
  fail "wormd.launch.py does not parse"
fi
if "$py" -c 'from launch import LaunchDescription; from launch.actions import OpaqueFunction' 2>/dev/null; then
  if "$py" - launch-scripts/wormd.launch.py <<'EOF'; then
import importlib.util, sys
from launch import LaunchDescription
spec = importlib.util.spec_from_file_location("wormd_launch", sys.argv[1])
module = importlib.util.module_from_spec(spec)
spec.loader.exec_module(module)
ld = module.generate_launch_description()
assert isinstance(ld, LaunchDescription), ld
names = [a.name for a in ld.get_launch_arguments()]
assert names == ["wormd", "config", "speed", "namespace", "ros_domain_id", "autostart", "record_dir", "name", "parameters"], names
EOF
    pass "wormd.launch.py evaluates with ROS 2 launch"
  else
    fail "wormd.launch.py does not evaluate with ROS 2 launch"
  fi
else
  skip "no ROS 2 launch package for $py (not on the package registry): wormd.launch.py only parsed"
fi

# The binaries for the run-* scripts.
if [ -z "${WORMD:-}" ] || [ -z "${WORMCTL:-}" ]; then
  if cargo build --locked -q -p wormd -p wormctl; then
    WORMD="${WORMD:-${CARGO_TARGET_DIR:-target}/debug/wormd}"
    WORMCTL="${WORMCTL:-${CARGO_TARGET_DIR:-target}/debug/wormctl}"
  else
    fail "cannot build wormd and wormctl"
  fi
fi
WORMD="$(realpath "${WORMD:-/nonexistent}")"
WORMCTL="$(realpath "${WORMCTL:-/nonexistent}")"
export WORMD WORMCTL

# 4. run-wormd-sim: ready, then SIGINT (as Ctrl-C): vented, recorded, exit 0.
launch-scripts/run-wormd-sim --speed 4 --autostart --record-dir "$tmp/sim-rec" >"$tmp/sim.out" 2>"$tmp/sim.err" &
pid=$!
if wait_for "$tmp/sim.out" "wormd: ready" 60 "$pid"; then
  sleep 1
  kill -INT "$pid"
  wait_exit "$pid" 20
  if [ "$rc" -eq 0 ] && grep -q "everything vented" "$tmp/sim.out" && compgen -G "$tmp/sim-rec/*.mcap" >/dev/null; then
    pass "run-wormd-sim: ready on the simulated worm, SIGINT vents and exits 0, a recording is written"
  else
    fail "run-wormd-sim: exit $rc after SIGINT: $(cat "$tmp/sim.out" "$tmp/sim.err"; ls "$tmp/sim-rec" 2>&1)"
  fi
else
  wait_exit "$pid" 0
  fail "run-wormd-sim: not ready within 60 s: $(cat "$tmp/sim.out" "$tmp/sim.err")"
fi

# 5. run-wormd-hil refuses a config the virtual board cannot serve, before starting anything.
sed 's/^kind = "serial"/kind = "sim"/' config/wormd-hil.toml >"$tmp/wormd-sim-kind.toml"
out="$(WORMD_CONFIG="$tmp/wormd-sim-kind.toml" launch-scripts/run-wormd-hil 2>&1)"
rc=$?
if [ "$rc" -eq 2 ] && [[ "$out" == *"backend.kind must be serial or slcan"* ]]; then
  pass "run-wormd-hil refuses backend.kind = sim (exit 2)"
else
  fail "run-wormd-hil with backend.kind = sim: exit $rc: $out"
fi

# 6. run-wormd-hil: the rig at the config's device, wormd on it; SIGTERM to the script
# reaches wormd, which vents and exits 0; then the rig is stopped and its link removed.
link="$tmp/rig-link"
sed -e "s|^device = \"/tmp/softworm-rig\"|device = \"$link\"|" \
  -e "s|^worm = \"worm.toml\"|worm = \"$root/config/worm.toml\"|" \
  config/wormd-hil.toml >"$tmp/wormd-hil.toml"
if ! grep -q "device = \"$link\"" "$tmp/wormd-hil.toml" || ! grep -q "worm = \"$root" "$tmp/wormd-hil.toml"; then
  fail "run-wormd-hil: config/wormd-hil.toml no longer has the device and robot lines this test rewrites"
else
  WORMD_CONFIG="$tmp/wormd-hil.toml" launch-scripts/run-wormd-hil -- --autostart --record-dir "$tmp/hil-rec" \
    >"$tmp/hil.out" 2>"$tmp/hil.err" &
  pid=$!
  if wait_for "$tmp/hil.out" "wormd: ready" 60 "$pid"; then
    sleep 1
    kill -TERM "$pid"
    # The script returns once the rig is stopped; anything still running is a leak.
    for ((i = 0; i < 20; i++)); do alive "$pid" || break; sleep 0.05; done
    left="$(pgrep -af -- "$tmp" || true)"
    wait_exit "$pid" 20
    # wormd's vent must reach a live rig: a link lost on the way out means the rig went first.
    lost="$(grep -E "(WARN|ERROR) softworm_drivers" "$tmp/hil.err")"
    if [ "$rc" -eq 0 ] && grep -q "virtual rig: serial on /dev/" "$tmp/hil.out" &&
      grep -q "everything vented" "$tmp/hil.out" && [ -z "$lost" ] &&
      [ ! -e "$link" ] && [ ! -L "$link" ] && [ -z "$left" ]; then
      pass "run-wormd-hil: rig and wormd start, SIGTERM vents on the live rig and exits 0, rig stopped, link removed"
    else
      fail "run-wormd-hil: exit $rc; driver warnings: '$lost'; left running: '$left'; link left: $([ -L "$link" ] && echo yes || echo no): $(cat "$tmp/hil.out" "$tmp/hil.err")"
    fi
  else
    kill -TERM "$pid" 2>/dev/null
    wait_exit "$pid" 20
    fail "run-wormd-hil: not ready within 60 s: $(cat "$tmp/hil.out" "$tmp/hil.err")"
  fi
fi

[ -n "${KEEP_TMP:-}" ] && echo "kept $tmp"
echo "launch-scripts: ${passed} passed, ${failed} failed, ${skipped} skipped"
[ "$failed" -eq 0 ]
