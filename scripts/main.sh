#!/usr/bin/env bash
# The main job: install, then execute every notebook in order (profile: RACECAR_PROFILE,
# default "default"), saving each in place and writing figures and tables to reports/.
source "$(dirname "$0")/setup.sh"
export RACECAR_PROFILE=${RACECAR_PROFILE:-default}
exec python -m lib.study.run_notebooks "$@"
