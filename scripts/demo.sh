#!/usr/bin/env bash
# Set up (if needed) and render the default demo scene to demo.png.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/glvol render examples/demo.toml -o demo.png
echo "wrote $(pwd)/demo.png"
