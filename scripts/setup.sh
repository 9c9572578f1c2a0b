#!/usr/bin/env bash
# Idempotent set-up: .venv with the pinned requirements, then a colcon build of src/ into install/.
# Fast the second time: each step is skipped when its inputs have not changed (stamps in .venv/).
# Usage: scripts/setup.sh            (then: source scripts/env.sh)
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
PY="${UMM_PYTHON:-python3.11}"
if [ ! -x .venv/bin/python ]; then
  command -v "$PY" >/dev/null || { echo "setup: $PY not found (need Python 3.11 with venv)" >&2; exit 1; }
  echo "[setup] creating .venv with $PY"
  "$PY" -m venv .venv
fi
req_hash=$(sha256sum requirements.txt | cut -c1-16)
if [ "$(cat .venv/.umm-req 2>/dev/null)" != "$req_hash" ]; then
  echo "[setup] installing requirements.txt into .venv (first time ~1 min)"
  .venv/bin/python -m pip install -q --disable-pip-version-check --upgrade pip
  .venv/bin/python -m pip install -q --disable-pip-version-check -r requirements.txt
  echo "$req_hash" > .venv/.umm-req
fi
# colcon build when any package file changed (or install/ is missing)
src_hash=$(find src -type f \( -name '*.py' -o -name '*.xml' -o -name '*.cfg' -o -path '*/resource/*' \) \
            -not -path '*/__pycache__/*' -not -path 'src/*/test/*' -print0 | sort -z | xargs -0 sha256sum | sha256sum | cut -c1-16)
if [ ! -f install/setup.bash ] || [ "$(cat install/.umm-src 2>/dev/null)" != "$src_hash" ]; then
  echo "[setup] colcon build"
  mkdir -p build
  ( source .venv/bin/activate && colcon --log-base build/log build --base-paths src \
        --build-base build --install-base install --event-handlers console_cohesion- summary- >build/colcon.out 2>&1 ) \
    || { tail -40 build/colcon.out >&2; echo "setup: colcon build failed (full log: build/colcon.out)" >&2; exit 1; }
  # compile the numba kernels once for the installed copy and once for src/ (tests), in parallel
  echo "[setup] compiling numba kernels (first time ~30 s)"
  ( source scripts/env.sh && python scripts/warmup.py ) > build/warmup-install.log 2>&1 &
  wpid=$!
  ( source scripts/env.sh && PYTHONPATH="$root/src/umm_dynamics:$root/src/umm_sim:$root/src/umm_observer:$root/src/umm_controller:$PYTHONPATH" \
      python scripts/warmup.py ) > build/warmup-src.log 2>&1 \
    || { cat build/warmup-src.log >&2; echo "setup: kernel warm-up failed (build/warmup-src.log)" >&2; exit 1; }
  wait "$wpid" || { cat build/warmup-install.log >&2; echo "setup: kernel warm-up failed" >&2; exit 1; }
  echo "$src_hash" > install/.umm-src
fi
