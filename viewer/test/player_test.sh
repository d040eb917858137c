#!/bin/sh
# ctest player_browser: runs player_test.mjs with node; exit 77 (ctest SKIP) without node.
# Usage: viewer/test/player_test.sh SURFSTREAM_BINARY
command -v node >/dev/null 2>&1 || { echo "SKIP player_browser: node not installed"; exit 77; }
exec node "$(dirname "$0")/player_test.mjs" "$@"
