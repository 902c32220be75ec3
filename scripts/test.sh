#!/usr/bin/env bash
# Quick start, the tests: set up, lint (ruff), type-check (mypy) and run the test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh dev
.venv/bin/ruff check pug_agent pug_sim tests bench examples
.venv/bin/mypy
set +e
.venv/bin/python -m pytest "$@"
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
  # pytest's "no tests collected" (e.g. a -k that selects nothing) is not a failure of the code
  echo "pytest collected no tests; treating as success" >&2
  exit 0
fi
exit "$rc"
