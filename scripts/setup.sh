# Sourced by main.sh and test.sh: make .venv and install environment.txt into it (idempotent).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
stamp=.venv/.environment.txt
if ! cmp -s environment.txt "$stamp"; then
  .venv/bin/python -m pip install -q --disable-pip-version-check -r environment.txt
  cp environment.txt "$stamp"
fi
export PATH="$PWD/.venv/bin:$PATH"
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-2}
export MPLBACKEND=Agg
