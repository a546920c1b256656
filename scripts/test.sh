#!/usr/bin/env bash
# The tests: install, then run the unit tests and execute every notebook with nbval
# (profile: RACECAR_PROFILE, default "smoke").
source "$(dirname "$0")/setup.sh"
export RACECAR_PROFILE=${RACECAR_PROFILE:-smoke}
export RACECAR_PROGRESS=${RACECAR_PROGRESS:-0}   # executed notebooks keep no progress bars
set +e
# the notebooks first: the papermill test (tests/test_papermill.py) then reads back the smoke
# sets and runs they recorded instead of recording them a second time
python -m pytest notebooks tests --nbval-lax --nbval-current-env -p no:cacheprovider -rs --durations=8 "$@"
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
  echo "pytest collected no tests (exit 5): the set-up itself worked"
  rc=0
fi
exit "$rc"
