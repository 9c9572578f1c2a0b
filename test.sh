#!/usr/bin/env bash
# Command two: set up if needed (.venv + colcon build), then run every test.
# Extra arguments go to pytest, e.g. ./test.sh -k hydro -x
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")"
scripts/setup.sh
source scripts/env.sh
set +e
python -m pytest "$@"
rc=$?
set -e
if [ "$rc" -eq 5 ]; then echo "test.sh: pytest collected no tests: that is a failure" >&2; exit 1; fi
exit "$rc"
