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
# the notebooks' named kernel, inside .venv (so Jupyter started from .venv lists it)
if [ ! -f .venv/share/jupyter/kernels/racecar-il/kernel.json ]; then
  .venv/bin/python -m ipykernel install --sys-prefix --name racecar-il \
    --display-name "racecar-il (Python $(.venv/bin/python -c 'import sys; print("%d.%d" % sys.version_info[:2])'))" >/dev/null
fi
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-2}
export MPLBACKEND=Agg
