#!/usr/bin/python3
"""Structural checker for surfstream's USD exports (tests/cli/test_cli_lod_usd.cpp).

check_usd.py FILE.usda|FILE.usdz  ->  prints one JSON object per line: {"time": T or null,
"points": V, "triangles": T, "normals": N, "velocities": N} for every sample, then a final
{"ok": true, "samples": S, ...}. Exits 1 with a message on any structural fault: a malformed
array, counts of one sample inconsistent (faceVertexCounts vs faceVertexIndices, normals /
velocities vs points), a face index out of range, attributes sampled at different times, or
(for .usdz) a zip that is not stored/uncompressed, whose first file is not .usda/.usdc or
whose data is not 64-byte aligned.
"""
import json
import re
import sys
import zipfile

ATTRS = {"points": "point3f[]", "faceVertexCounts": "int[]", "faceVertexIndices": "int[]",
         "normals": "normal3f[]", "velocities": "vector3f[]", "extent": "float3[]"}


def fail(msg):
    print("FAIL " + msg)
    sys.exit(1)


def parse_array(text, vec):
    text = text.strip()
    if not (text.startswith("[") and text.endswith("]")):
        fail("not an array: " + text[:40])
    body = text[1:-1].strip()
    if not body:
        return []
    if vec:
        tuples = re.findall(r"\(([^()]*)\)", body)
        out = []
        for t in tuples:
            parts = [float(x) for x in t.split(",")]
            if len(parts) != 3:
                fail("not a 3-vector: " + t)
            out.append(parts)
        return out
    return [int(x) for x in body.split(",")]


def parse_usda(text):
    if not text.startswith("#usda 1.0"):
        fail("no #usda 1.0 header")
    meta = dict(re.findall(r"^\s{4}(\w+) = (.+)$", text.split("\ndef ", 1)[0], re.M))
    samples = {}  # attr -> {time: array}
    lines = text.split("\n")
    i = 0
    while i < len(lines):
        line = lines[i].strip()
        for name, typ in ATTRS.items():
            vec = typ != "int[]"
            if line.startswith(typ + " " + name + ".timeSamples = {"):
                samples.setdefault(name, {})
                i += 1
                while lines[i].strip() != "}":
                    m = re.match(r"^\s*(-?[0-9.e+-]+): (\[.*\]),$", lines[i])
                    if not m:
                        fail("bad time sample line for " + name)
                    t = float(m.group(1))
                    if t in samples[name]:
                        fail("two samples at time %g for %s" % (t, name))
                    samples[name][t] = parse_array(m.group(2), vec)
                    i += 1
            elif line.startswith(typ + " " + name + " = "):
                rest = line[len(typ + " " + name + " = "):]
                arr = rest.rsplit(" (", 1)[0] if rest.endswith("(") else rest
                samples.setdefault(name, {})[None] = parse_array(arr, vec)
        i += 1
    return meta, samples


def check(meta, samples):
    for need in ("points", "faceVertexCounts", "faceVertexIndices"):
        if need not in samples:
            fail("no " + need)
    times = sorted(samples["points"].keys(), key=lambda t: -1e300 if t is None else t)
    for name, s in samples.items():
        if sorted(s.keys(), key=lambda t: -1e300 if t is None else t) != times:
            fail(name + " is not sampled at the same times as points")
    out = []
    for t in times:
        pts = samples["points"][t]
        cnt = samples["faceVertexCounts"][t]
        idx = samples["faceVertexIndices"][t]
        if sum(cnt) != len(idx) or any(c != 3 for c in cnt):
            fail("time %s: faceVertexCounts do not add up to faceVertexIndices" % t)
        if idx and (min(idx) < 0 or max(idx) >= len(pts)):
            fail("time %s: face index out of range" % t)
        for extra in ("normals", "velocities"):
            if extra in samples and len(samples[extra][t]) != len(pts):
                fail("time %s: %s count differs from points" % (t, extra))
        rec = {"time": t, "points": len(pts), "triangles": len(cnt),
               "normals": len(samples.get("normals", {}).get(t, [])),
               "velocities": len(samples.get("velocities", {}).get(t, []))}
        print(json.dumps(rec))
        out.append(rec)
    return out


def main():
    path = sys.argv[1]
    if path.endswith(".usdz"):
        with open(path, "rb") as f:
            raw = f.read()
        z = zipfile.ZipFile(path)
        if z.testzip() is not None:
            fail("bad CRC")
        infos = z.infolist()
        if not infos or not infos[0].filename.endswith((".usda", ".usdc")):
            fail("first file is not a .usda/.usdc")
        for info in infos:
            if info.compress_type != zipfile.ZIP_STORED:
                fail(info.filename + " is compressed")
            off = info.header_offset
            name_len = int.from_bytes(raw[off + 26:off + 28], "little")
            extra_len = int.from_bytes(raw[off + 28:off + 30], "little")
            data = off + 30 + name_len + extra_len
            if data % 64:
                fail("%s data at offset %d, not 64-byte aligned" % (info.filename, data))
        text = z.read(infos[0]).decode("utf-8")
    else:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    meta, samples = parse_usda(text)
    recs = check(meta, samples)
    print(json.dumps({"ok": True, "samples": len(recs), "upAxis": meta.get("upAxis"),
                      "timeCodesPerSecond": meta.get("timeCodesPerSecond"),
                      "metersPerUnit": meta.get("metersPerUnit")}))


main()
