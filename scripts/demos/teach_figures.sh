#!/usr/bin/env bash
# Regenerate every figure of docs/teaching.md with the command named there;
# prints each figure's numbers (the ones docs/teaching.md quotes).
set -euo pipefail
cd "$(dirname "$0")/../.."
GLVOL=${GLVOL:-.venv/bin/glvol}
for name in $("$GLVOL" teach --list | awk '$2 == "(default" {print $1}'); do
    echo "== glvol teach $name -o docs/images/teach_${name//-/_}.png"
    "$GLVOL" teach "$name" -o "docs/images/teach_${name//-/_}.png"
done
