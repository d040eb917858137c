#!/bin/sh
# ctest wrapper of the player's node tests: runs viewer/test/SCRIPT.mjs with node; exit 77 (ctest
# SKIP) without node. Usage: viewer/test/node_test.sh SCRIPT [ARGS...]
name=$1; shift
command -v node >/dev/null 2>&1 || { echo "SKIP $name: node not installed"; exit 77; }
exec node "$(dirname "$0")/$name.mjs" "$@"
