#!/usr/bin/env bash
# First command of the README: set everything up on a fresh machine, then run the
# main job on the embedded default and leave its results in runs/.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
bash tools/bootstrap.sh
. tools/env.sh
exec .venv/bin/spheroplat synth --plot runs/synth/linkage.png --write-params runs/synth/platform.yaml "$@"
