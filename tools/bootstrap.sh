#!/usr/bin/env bash
# Create .venv with every pinned dependency (requirements.txt) and the package
# itself installed in editable mode. Idempotent: re-running only reinstalls when
# requirements.txt changed. Needs nothing but python3 (3.11) with venv.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
py="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
  echo "[bootstrap] creating .venv with $($py --version)"
  "$py" -m venv .venv
fi
stamp=.venv/.requirements.sha256
want="$(sha256sum requirements.txt setup.py | sha256sum | cut -d' ' -f1)"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  echo "[bootstrap] installing pinned dependencies (requirements.txt)"
  .venv/bin/python -m pip install --quiet --disable-pip-version-check -r requirements.txt
  .venv/bin/python -m pip install --quiet --disable-pip-version-check --no-deps -e .
  echo "$want" > "$stamp"
fi
.venv/bin/python - <<'PY'
import rclpy, can, numpy  # noqa: F401  fail early if the environment is broken
PY
echo "[bootstrap] .venv ready"
