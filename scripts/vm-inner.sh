#!/bin/sh
# Runs inside the virtme-ng guest: bring up vcan0 and run the vcan tests. The guest sees
# the host's files read-only; $2 is the one writable directory.
ROOT=$1
RES=$2
FILTER=$3   # optional pytest -k expression
modprobe vcan
modprobe can-raw 2>/dev/null
modprobe can-bcm 2>/dev/null
ip link add dev vcan0 type vcan
ip link set up vcan0
export ABS_EMULATED_GUEST=1 HOME=$RES/tmp TMPDIR=$RES/tmp PYTHONDONTWRITEBYTECODE=1 NUMBA_CACHE_DIR=$RES/numba MPLCONFIGDIR=$RES/tmp
cd "$ROOT"
# compile the emulator's numba kernels once into the shared cache (about a minute in this
# emulated guest), so that the nodes the tests start load them instead of compiling
"$ROOT/.venv/bin/python" -c "from plant_node import core; core.warm_up()" > "$RES/warmup.out" 2>&1
FILES=$(grep -rl --include="test_*.py" "mark.vcan" tests)
"$ROOT/.venv/bin/python" -m pytest $FILES -m vcan ${FILTER:+-k "$FILTER"} -p no:cacheprovider --basetemp="$RES/tmp/pytest" \
  --junitxml="$RES/junit.xml" -q > "$RES/pytest.out" 2>&1
echo $? > "$RES/rc"
