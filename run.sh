#!/usr/bin/env bash
# Command one: set up if needed (.venv + colcon build), then run the main job: the paper's
# experiment, every mode on both paths, recorded under bags/, report in report/.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")"
scripts/setup.sh
source scripts/env.sh
exec python scripts/experiment.py "$@"
