#!/usr/bin/env bash
# Set up .venv/ (idempotent) and run the whole test suite. Extra arguments go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 scripts/bootstrap.py
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
set +e
.venv/bin/python -m pytest "$@"
code=$?
set -e
if [ "$code" -eq 5 ]; then
  echo "run_tests: pytest collected no tests: that is a failure" >&2
  exit 1
fi
exit "$code"
