#!/usr/bin/env bash
# Quick start, the main job: set up and run the live demo with its embedded defaults.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/pug run "$@"
