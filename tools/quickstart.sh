#!/usr/bin/env bash
# First command of the README: set everything up on a fresh machine, then run the
# main job on the embedded default and leave its results in runs/:
#   runs/synth/  the linkage synthesis (linkage.png, the geometry it found)
#   runs/demo/   the whole chain on the built-in drive: can.log, CSVs, plot.png,
#                evaluation.json, animation.mp4/.gif (docs/run_folder.md)
# Arguments go to `spheroplat demo`, e.g. tools/quickstart.sh --duration 20.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
bash tools/bootstrap.sh
. tools/env.sh
.venv/bin/spheroplat synth --plot runs/synth/linkage.png --write-params runs/synth/platform.yaml
.venv/bin/spheroplat demo --out runs/demo "$@"
echo "[quickstart] run folder: $root/runs/demo (animation.mp4, plot.png, evaluation.json)"
