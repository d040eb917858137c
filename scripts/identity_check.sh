#!/usr/bin/env bash
# identity_check.sh — runs two surfstream binaries on the same jobs (every field method, every
# smoothing option, every normals mode, attributes, out of core) with every output-affecting
# option pinned, and compares chunk files, manifests (byte for byte) and stats keys.
# Usage: [CASES=regex] scripts/identity_check.sh BEFORE_BINARY AFTER_BINARY [WORKDIR]
# Needs ../shared/data/sph/dambreak (skips those cases visibly without it). Exit 0 = identical.
set -euo pipefail
before=$(readlink -f "$1"); after=$(readlink -f "$2")
work=${3:-/tmp/surfstream-identity-$$}
here=$(cd "$(dirname "$0")/.." && pwd)
data=${SURFSTREAM_DATA:-$here/../shared/data}/sph/dambreak
py=/usr/bin/python3; [ -x $py ] || py=python3
rm -rf "$work"; mkdir -p "$work"
seq="$data/frame_{:03}.bgeo --frames 32:34 -r 0.009"
one="$data/frame_{:03}.bgeo --frames 32:32 -r 0.009"
pin="--iso 0 --grid-smoothing 0 --pde-smoothing 0 --mesh-smoothing 0 --normals none --threads 2"
cases=(
  "demo|scene:dambreak:200000 -r 0.01 --method zb05 $pin"
  "seq-zb05|$seq --method zb05 $pin"
  "seq-ssp07|$seq --method ssp07 $pin"
  "seq-sph|$seq --method sph ${pin/--iso 0/--iso 0.6}"
  "seq-anisotropic|$seq --method anisotropic ${pin/--iso 0/--iso 0.6}"
  "seq-apkg07-carry|$seq --method apkg07 $pin"
  "seq-apkg07-nocarry|$seq --method apkg07 --apkg-no-carry $pin"
  "mesh-laplacian|$one --method zb05 ${pin/--mesh-smoothing 0/--mesh-smoothing 10 --mesh-smoothing-method laplacian}"
  "mesh-taubin|$one --method zb05 ${pin/--mesh-smoothing 0/--mesh-smoothing 10 --mesh-smoothing-method taubin}"
  "mesh-weighted|$one --method zb05 ${pin/--mesh-smoothing 0/--mesh-smoothing 10 --mesh-smoothing-method weighted}"
  "mesh-constrained|$one --method zb05 ${pin/--mesh-smoothing 0/--mesh-smoothing 0 --constrained-smoothing 10 --mesh-smoothing-method laplacian --envelope-inner 0.5 --envelope-outer 2}"
  "seq-anisotropic-yt|$seq --method anisotropic --aniso-no-compensation ${pin/--iso 0/--iso 0.6}"
  "grid-gaussian|$one --method zb05 ${pin/--grid-smoothing 0/--grid-smoothing 2 --grid-smoothing-mode gaussian}"
  "grid-min|$one --method sph ${pin/--iso 0 --grid-smoothing 0/--iso 0.6 --grid-smoothing 1 --grid-smoothing-mode min}"
  "pde-peng|$one --method zb05 ${pin/--pde-smoothing 0/--pde-smoothing 4 --pde-sign peng}"
  "pde-classic|$one --method zb05 ${pin/--pde-smoothing 0/--pde-smoothing 3 --pde-sign classic}"
  "normals-field|$one --method zb05 ${pin/--normals none/--normals field}"
  "normals-area|$one --method zb05 ${pin/--normals none/--normals area}"
  "normals-grid|$one --method zb05 ${pin/--normals none/--normals grid}"
  "normals-sph|$one --method apkg07 ${pin/--normals none/--normals sph}"
  "normals-smoothing|$one --method zb05 ${pin/--normals none/--normals area --normal-smoothing 3}"
  "normals-field-smooth|$one --method zb05 ${pin/--iso 0 --grid-smoothing 0 --pde-smoothing 0 --mesh-smoothing 0 --normals none/--iso 0 --grid-smoothing 0 --pde-smoothing 0 --mesh-smoothing 5 --mesh-smoothing-method taubin --normals field --normal-smoothing 2}"
  "attributes|$one --method zb05 --attributes velocity,density $pin"
  "attributes-smoothed|$one --method ssp07 --attributes velocity,density ${pin/--mesh-smoothing 0/--mesh-smoothing 5 --mesh-smoothing-method weighted}"
  "out-of-core|$one --method zb05 --memory-limit 200M --brick-cells 32 $pin"
  "out-of-core-apkg07|$seq --method apkg07 --memory-limit 200M --brick-cells 32 ${pin/--mesh-smoothing 0/--mesh-smoothing 4 --mesh-smoothing-method laplacian}"
  "field-vdb|$one --method sph --field-vdb WORK/field.vdb ${pin/--iso 0/--iso 0.6}"
)
fail=0
stats_keys() {  # the key structure of a stats JSON (values dropped; frames' keys merged)
  $py - "$1" <<'PY'
import json, sys
def keys(v, p=""):
    out = set()
    if isinstance(v, dict):
        for k, x in v.items(): out.add(p + "/" + k); out |= keys(x, p + "/" + k)
    elif isinstance(v, list):
        for x in v: out |= keys(x, p + "[]")
    return out
print("\n".join(sorted(keys(json.load(open(sys.argv[1]))))))
PY
}
for c in "${cases[@]}"; do
  name=${c%%|*}; args=${c#*|}
  if [[ -n "${CASES:-}" && ! "$name" =~ $CASES ]]; then continue; fi  # CASES: a name regex
  if [[ "$args" == *"$data"* && ! -d "$data" ]]; then echo "SKIP $name (no $data)"; continue; fi
  for side in before after; do
    bin=$before; [ $side = after ] && bin=$after
    d="$work/$name/$side"; mkdir -p "$d"
    a=${args//WORK/$d}
    # shellcheck disable=SC2086
    if ! "$bin" reconstruct $a -o "$d/out" --overwrite --quiet --stats-json "$d/stats.json" \
         >"$d/log" 2>&1; then
      echo "FAIL $name: $side run failed: $(tail -1 "$d/log")"; fail=1; continue 2
    fi
    (cd "$d/out" && find . -type f | sort | xargs sha256sum) >"$d/hashes"
    # An OpenVDB file holds a fresh UUID per write: hash it with the UUID masked.
    [ -f "$d/field.vdb" ] && $py -c 'import hashlib, re, sys
b = re.sub(rb"[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}", b"0" * 36,
           open(sys.argv[1], "rb").read())
print(hashlib.sha256(b).hexdigest() + "  field.vdb (uuid masked)")' "$d/field.vdb" >>"$d/hashes"
    stats_keys "$d/stats.json" >"$d/stats_keys"
  done
  b="$work/$name/before"; a="$work/$name/after"
  if cmp -s "$b/hashes" "$a/hashes" && cmp -s "$b/stats_keys" "$a/stats_keys"; then
    printf 'SAME %-22s %s (%d files)\n' "$name" "$(sha256sum <"$a/hashes" | cut -c1-16)" \
      "$(wc -l <"$a/hashes")"
  else
    echo "DIFF $name"; diff "$b/hashes" "$a/hashes" | head -5 || true
    diff "$b/stats_keys" "$a/stats_keys" | head -10 || true
    fail=1
  fi
  rm -rf "$b/out" "$a/out"
done
[ $fail = 0 ] && echo "identity: all cases identical" || echo "identity: DIFFERENCES"
exit $fail
