#!/usr/bin/env bash
# Set up (if needed) and render the default demo scene (the MRI head the
# setup installs, shaded, cut open by a clip plane) to demo.png.
# docs/images/demo.png is this command's output: bash scripts/demo.sh docs/images/demo.png
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
out="${1:-demo.png}"
time .venv/bin/glvol render examples/demo.toml -o "$out"
echo "wrote $(pwd)/$out"
