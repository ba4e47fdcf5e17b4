#!/usr/bin/env bash
# The whole test suite: the host tests, then the vcan0 tests over a real SocketCAN
# vcan0 (inside the small virtual machine of tools/vcan_vm.sh where the kernel lacks
# CAN). Exits non-zero on any failure; prints one combined summary line at the end.
set -uo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
bash tools/bootstrap.sh || exit 1
. tools/env.sh
mkdir -p build/test-results
status=0

echo "[test] host suite"
.venv/bin/python -m pytest -m "not vcan" -p no:cacheprovider \
  --junitxml=build/test-results/host.xml "$@" || status=1

if [ -x tools/vcan_vm.sh ] && grep -rqs "pytest.mark.vcan\|pytestmark = pytest.mark.vcan" test; then
  echo "[test] vcan0 suite"
  bash tools/vcan_vm.sh pytest -m vcan -p no:cacheprovider \
    --junitxml=build/test-results/vcan.xml "$@" || status=1
fi

.venv/bin/python tools/summarize_junit.py build/test-results/*.xml || status=1
exit $status
